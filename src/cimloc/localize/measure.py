"""Eq. 5 compiled: the frame's depth-pixel draw and, for a backend with a compiled entry point,
the projection of the pixels by every particle and their likelihood in one pass.

- :func:`valid_pixel_offsets` counts the non-zero, finite depth pixels in blocks of
  :data:`BLOCK` (one pass over the image, no mask or index array), and
  :func:`select_valid_pixels` finds the ``r``-th valid pixel of each draw from those counts:
  together they are ``np.flatnonzero(valid)[r]`` without building the mask and the index of
  every valid pixel;
- :func:`project_log_likelihood` moves the camera-frame points into the world frame for each
  particle (eq. 5b, the arithmetic of :func:`cimloc.geometry.transform_points` on the
  rotation matrices of :func:`cimloc.geometry.rotations.quat_to_rotmat`, bit for bit) and
  hands each particle's points to the backend's compiled per-particle log-likelihood
  (:class:`cimloc.localize.backends.CompiledBackend`), so the ``(K, N, 3)`` world points are
  never written out.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

from cimloc.compiled import build_as
from cimloc.geometry.rotations import quat_to_rotmat_nb
from cimloc.threads import threads_for

#: Pixels per block of the valid-pixel counts.
BLOCK = 64

#: Points per call of the backend's compiled likelihood (a group of particles, at least one).
GROUP_POINTS = 4096

#: Points (particles x pixels) below which the fused projection and likelihood run on one
#: thread; from there the thread count is the one measured fastest.
PARALLEL_POINTS = 1 << 15


@njit(cache=True, inline="always")
def _valid_nb(v):  # pragma: no cover - compiled
    """A usable depth: ``isfinite(v) and v > 0`` as two comparisons (``0 < v < inf``)."""
    return (v > np.float32(0.0)) & (v < np.float32(np.inf))


@njit(cache=True)
def _valid_offsets_kernel(flat, offsets):  # pragma: no cover - compiled
    """``offsets[b]``: valid pixels (:func:`_valid_nb`) before block ``b``; ``offsets[-1]`` the total.

    The full blocks are counted first into an int32 row by a loop of fixed trip count,
    which vectorizes (counting into the running total does not), then summed up.
    """
    n = flat.shape[0]
    full = n // BLOCK
    counts = np.empty(offsets.shape[0] - 1, dtype=np.int32)
    for b in range(full):
        c = np.int32(0)
        base = b * BLOCK
        for i in range(BLOCK):
            c += np.int32(_valid_nb(flat[base + i]))
        counts[b] = c
    if full < counts.shape[0]:
        c = np.int32(0)
        for i in range(full * BLOCK, n):
            c += np.int32(_valid_nb(flat[i]))
        counts[full] = c
    total = 0
    for b in range(counts.shape[0]):
        offsets[b] = total
        total += counts[b]
    offsets[counts.shape[0]] = total
    return total


@njit(cache=True)
def _select_kernel(flat, offsets, r, out):  # pragma: no cover - compiled
    """``out[j]``: flat index of the ``r[j]``-th valid pixel (0-based, in image order)."""
    nb = offsets.shape[0] - 1
    for j in range(r.shape[0]):
        rj = r[j]
        lo, hi = 0, nb - 1  # last block b with offsets[b] <= rj
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if offsets[mid] <= rj:
                lo = mid
            else:
                hi = mid - 1
        left = rj - offsets[lo]
        i = lo * BLOCK
        while True:
            if _valid_nb(flat[i]):
                if left == 0:
                    break
                left -= 1
            i += 1
        out[j] = i


def _flat_depth(depth: np.ndarray) -> np.ndarray:
    d = np.ascontiguousarray(depth)
    if d.dtype != np.float64 and d.dtype != np.float32:
        d = d.astype(np.float32)  # the same pixels are valid (positive and finite) after the cast
    return d.reshape(-1)


def valid_pixel_offsets(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The flat depth image and the valid-pixel count before each block of :data:`BLOCK` (last: the total)."""
    flat = _flat_depth(depth)
    offsets = np.empty(-(-flat.size // BLOCK) + 1, dtype=np.int64)
    _valid_offsets_kernel(flat, offsets)
    return flat, offsets


def select_valid_pixels(flat: np.ndarray, offsets: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Flat indices of the ``r``-th valid pixels, ``r`` in ``[0, offsets[-1])``: ``flatnonzero(valid)[r]``."""
    r = np.ascontiguousarray(r, dtype=np.int64)
    out = np.empty(r.size, dtype=np.int64)
    _select_kernel(flat, offsets, r, out)
    return out


def _project_loglik(quats, pos, pts, n_chunks, like, params, loglik, nonfinite):  # pragma: no cover
    """Per particle: its rotation matrix (``quat_to_rotmat``), eq. 5b in float32 as
    ``transform_points`` computes it; per group of particles (about :data:`GROUP_POINTS`
    points), ``like(rows (G, 3N), scratch (N,), loglik (G,), nonfinite (G,), *params)``."""
    K = quats.shape[0]
    N = pts.shape[0]
    G = max(1, GROUP_POINTS // max(N, 1))
    for ch in prange(n_chunks):
        buf = np.empty((G, 3 * N), dtype=np.float32)
        scratch = np.empty(N, dtype=np.int64)
        k1 = (ch + 1) * K // n_chunks
        for k0 in range(ch * K // n_chunks, k1, G):
            g1 = min(G, k1 - k0)
            for g in range(g1):
                k = k0 + g
                R = quat_to_rotmat_nb(quats[k, 0], quats[k, 1], quats[k, 2], quats[k, 3])
                r00, r01, r02 = np.float32(R[0]), np.float32(R[1]), np.float32(R[2])
                r10, r11, r12 = np.float32(R[3]), np.float32(R[4]), np.float32(R[5])
                r20, r21, r22 = np.float32(R[6]), np.float32(R[7]), np.float32(R[8])
                t0 = np.float32(pos[k, 0])
                t1 = np.float32(pos[k, 1])
                t2 = np.float32(pos[k, 2])
                row = buf[g]
                for i in range(N):
                    px = pts[i, 0]
                    py = pts[i, 1]
                    pz = pts[i, 2]
                    row[3 * i] = r00 * px + r01 * py + r02 * pz + t0
                    row[3 * i + 1] = r10 * px + r11 * py + r12 * pz + t1
                    row[3 * i + 2] = r20 * px + r21 * py + r22 * pz + t2
            like(buf[:g1], scratch, loglik[k0 : k0 + g1], nonfinite[k0 : k0 + g1], *params)


_project_loglik_parallel = build_as(_project_loglik, "_project_loglik_parallel", parallel=True)
_project_loglik_serial = build_as(_project_loglik, "_project_loglik_serial")


def project_log_likelihood(
    quaternions: np.ndarray, positions: np.ndarray, pts_cam: np.ndarray, like, params: tuple
) -> tuple[np.ndarray, int]:
    """Eq. 5b and the backend's compiled likelihood of every particle: ``(loglik (K,), non-finite points)``.

    ``like`` and ``params`` are a :class:`~cimloc.localize.backends.CompiledBackend`'s entry
    point; the result equals ``backend.log_likelihood(transform_points(poses, pts_cam))``.
    """
    K = quaternions.shape[0]
    N = pts_cam.shape[0]
    loglik = np.empty(K)
    nonfinite = np.empty(K, dtype=np.int64)
    if K * N < PARALLEL_POINTS:  # one thread: the serial build, no thread pool to wake or set
        _project_loglik_serial(quaternions, positions, pts_cam, 1, like, params, loglik, nonfinite)
    else:
        with threads_for(K * N, PARALLEL_POINTS):
            n_chunks = max(1, min(K, 4 * numba.get_num_threads()))
            _project_loglik_parallel(quaternions, positions, pts_cam, n_chunks, like, params, loglik, nonfinite)
    return loglik, int(nonfinite.sum())
