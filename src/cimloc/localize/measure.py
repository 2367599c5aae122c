"""Eq. 5 compiled: the frame's depth-pixel draw and, for a backend with a compiled entry point,
the projection of the pixels by every particle and their likelihood in one pass.

- :func:`valid_pixel_offsets` counts the non-zero, finite depth pixels in blocks of
  :data:`BLOCK` (one pass over the image, no mask or index array), and
  :func:`select_valid_pixels` finds the ``r``-th valid pixel of each draw from those counts:
  together they are ``np.flatnonzero(valid)[r]`` without building the mask and the index of
  every valid pixel;
- :func:`project_log_likelihood` moves the camera-frame points into the world frame for each
  particle (eq. 5b in float32, ``R p + t`` summed left to right with IEEE rounding, on the
  rotation matrices of :func:`cimloc.geometry.rotations.quat_to_rotmat`) and hands each
  particle's points to the backend's compiled per-particle log-likelihood
  (:class:`cimloc.localize.backends.CompiledBackend`), so the ``(K, N, 3)`` world points are
  never written out.

:func:`cimloc.geometry.transform_points`, which the general path uses, computes the same
IEEE float32 sums (no ``fastmath``), so the fused and the general path give the same DAC
codes and the same log-likelihoods bit for bit.
"""

from __future__ import annotations

import functools
import types

import numba
import numpy as np
from numba import njit, prange

from cimloc.geometry import PinholeCamera, backproject
from cimloc.geometry.rotations import quat_to_rotmat_nb
from cimloc.localize.config import FilterError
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


@njit(cache=True, inline="always")
def _valid_bits_nb(bits, zero, limit):  # pragma: no cover - compiled
    """:func:`_valid_nb` on the float's bits as an unsigned integer: ``0 < v < inf`` holds
    exactly for the bit patterns ``1 .. bits(inf) - 1`` (zero, negatives, ``inf`` and NaN
    lie outside), two comparisons of the bits in their own width (``limit = bits(inf) - 1``;
    a subtraction would be widened to 64 bits, halving the lanes of the counting loop:
    scene 03's 640x480 frame counted in 21 us so, 16 us with the comparisons, load 14)."""
    return (bits != zero) & (bits <= limit)


@njit(cache=True)
def _valid_offsets_kernel(bits, zero, limit, offsets):  # pragma: no cover - compiled
    """``offsets[b]``: valid pixels (:func:`_valid_bits_nb`) before block ``b``; ``offsets[-1]`` the total.

    The full blocks are counted first into an int32 row by a loop of fixed trip count,
    which vectorizes (counting into the running total does not), then summed up.
    """
    n = bits.shape[0]
    full = n // BLOCK
    counts = np.empty(offsets.shape[0] - 1, dtype=np.int32)
    for b in range(full):
        c = np.int32(0)
        base = b * BLOCK
        for i in range(BLOCK):
            c += np.int32(_valid_bits_nb(bits[base + i], zero, limit))
        counts[b] = c
    if full < counts.shape[0]:
        c = np.int32(0)
        for i in range(full * BLOCK, n):
            c += np.int32(_valid_bits_nb(bits[i], zero, limit))
        counts[full] = c
    total = 0
    for b in range(counts.shape[0]):
        offsets[b] = total
        total += counts[b]
    offsets[counts.shape[0]] = total
    return total


@njit(cache=True)
def _select_kernel(flat, offsets, r, out):  # pragma: no cover - compiled
    """``out[j]``: flat index of the ``r[j]``-th valid pixel (0-based, in image order).

    The pixel's block is the one ``b`` with ``offsets[b] <= r[j] < offsets[b + 1]``, searched
    from the block a uniform density would put it in, by doubling steps then halving them
    (a few loads of ``offsets`` where the density is near uniform, at most twice the
    binary search's elsewhere); in a block of only valid pixels the pixel is the block's
    ``left``-th, else the block is scanned.  3072 draws on scene 03's first 640x480 frame
    (85 % of its blocks full): 0.30 ms with a binary search over all blocks and a scan of
    every block, 0.056 ms so (load 12, 2 cores).
    """
    nb = offsets.shape[0] - 1
    total = offsets[nb]
    for j in range(r.shape[0]):
        rj = r[j]
        g = min(rj * nb // total, nb - 1)  # offsets[0] = 0 <= rj < total = offsets[nb]
        if offsets[g] <= rj:  # offsets[lo] <= rj < offsets[hi]
            lo, step = g, 1
            while lo + step < nb and offsets[lo + step] <= rj:
                lo += step
                step *= 2
            hi = min(lo + step, nb)
        else:
            hi, step = g, 1
            while hi - step > 0 and offsets[hi - step] > rj:
                hi -= step
                step *= 2
            lo = max(hi - step, 0)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if offsets[mid] <= rj:
                lo = mid
            else:
                hi = mid
        left = rj - offsets[lo]
        i = lo * BLOCK
        if offsets[lo + 1] - offsets[lo] == BLOCK:  # every pixel of the block is valid
            out[j] = i + left
            continue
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
    if flat.dtype == np.float32:
        _valid_offsets_kernel(flat.view(np.uint32), np.uint32(0), np.uint32(0x7F7FFFFF), offsets)
    else:
        _valid_offsets_kernel(flat.view(np.uint64), np.uint64(0), np.uint64(0x7FEFFFFFFFFFFFFF), offsets)
    return flat, offsets


def select_valid_pixels(flat: np.ndarray, offsets: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Flat indices of the ``r``-th valid pixels, ``r`` in ``[0, offsets[-1])``: ``flatnonzero(valid)[r]``."""
    r = np.ascontiguousarray(r, dtype=np.int64)
    out = np.empty(r.size, dtype=np.int64)
    _select_kernel(flat, offsets, r, out)
    return out


#: The backend's compiled per-particle likelihood inside the kernels below; each backend's
#: ``like`` gets builds of its own with this name bound to it (:func:`kernels_for`), since
#: a numba function handed in as an argument is typed again on every call (13 us).
_like = None
#: The serial projection build of the same ``like`` inside :func:`_measure_loglik`.
_project_serial = None


def _project_loglik(quats, pos, pts, n_chunks, params, loglik, nonfinite):  # pragma: no cover
    """Per particle: its rotation matrix (``quat_to_rotmat``), eq. 5b in float32 as
    ``transform_points`` computes it; per group of particles (about :data:`GROUP_POINTS`
    points), ``_like(rows (G, 3N), scratch (N,), loglik (G,), nonfinite (G,), *params)``.

    The camera-frame points are read from a planar copy (x, y, z rows): the loop over a
    particle's points then loads contiguous lanes and vectorizes (4x faster at 185 points
    than reading the interleaved ``(N, 3)`` rows; same arithmetic).
    """
    K = quats.shape[0]
    N = pts.shape[0]
    G = max(1, GROUP_POINTS // max(N, 1))
    for ch in prange(n_chunks):
        buf = np.empty((G, 3 * N), dtype=np.float32)
        scratch = np.empty(N, dtype=np.int64)
        planar = np.empty((3, N), dtype=np.float32)
        for i in range(N):
            planar[0, i] = pts[i, 0]
            planar[1, i] = pts[i, 1]
            planar[2, i] = pts[i, 2]
        xs = planar[0]
        ys = planar[1]
        zs = planar[2]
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
                    px = xs[i]
                    py = ys[i]
                    pz = zs[i]
                    row[3 * i] = r00 * px + r01 * py + r02 * pz + t0
                    row[3 * i + 1] = r10 * px + r11 * py + r12 * pz + t1
                    row[3 * i + 2] = r20 * px + r21 * py + r22 * pz + t2
            _like(buf[:g1], scratch, loglik[k0 : k0 + g1], nonfinite[k0 : k0 + g1], *params)


def _measure_loglik(
    flat, offsets, r, width, cx, cy, fx, fy, quats, pos, params, pts, loglik, nonfinite
):  # pragma: no cover - compiled
    """Pixels, back-projection and the likelihood in one call, on one thread.

    The ``r``-th valid pixels of the flat depth (:func:`select_valid_pixels`), back-projected
    as :func:`cimloc.geometry.backproject` computes them (float64 arithmetic, float32 points)
    into ``pts (N, 3)``, then the serial projection and likelihood of every particle.
    """
    idx = np.empty(r.shape[0], dtype=np.int64)
    _select_kernel(flat, offsets, r, idx)
    for j in range(r.shape[0]):
        i = idx[j]
        v = i // width
        u = i - v * width
        z = np.float64(flat[i])
        pts[j, 0] = np.float32((np.float64(u) - cx) * z / fx)
        pts[j, 1] = np.float32((np.float64(v) - cy) * z / fy)
        pts[j, 2] = np.float32(z)
    # np.int64, not the literal 1: the serial build the Python path calls, not a second compile for Literal[int](1)
    _project_serial(quats, pos, pts, np.int64(1), params, loglik, nonfinite)


def _bind(func, name: str, bound: dict, **options):
    """``njit(cache=True)`` of a copy of ``func`` named ``name`` whose globals ``bound`` replaces."""
    glob = dict(func.__globals__)
    glob.update(bound)
    g = types.FunctionType(func.__code__, glob, name, func.__defaults__, func.__closure__)
    g.__qualname__ = name
    g.__doc__ = func.__doc__
    g.__module__ = func.__module__
    return njit(cache=True, **options)(g)


@functools.cache
def kernels_for(like) -> tuple:
    """``(parallel projection, serial projection, fused measure)`` builds bound to the backend's ``like``.

    Each build is named for ``like`` (its module and name), so numba's disk cache keeps one
    entry per likelihood and per build.
    """
    py = getattr(like, "py_func", like)
    tag = f"{py.__module__}_{py.__name__}".replace(".", "_")
    parallel = _bind(_project_loglik, f"_project_loglik_parallel__{tag}", {"_like": like}, parallel=True)
    serial = _bind(_project_loglik, f"_project_loglik_serial__{tag}", {"_like": like})
    fused = _bind(_measure_loglik, f"_measure_loglik__{tag}", {"_project_serial": serial})
    return parallel, serial, fused


def project_log_likelihood(
    quaternions: np.ndarray, positions: np.ndarray, pts_cam: np.ndarray, like, params: tuple
) -> tuple[np.ndarray, int]:
    """Eq. 5b and the backend's compiled likelihood of every particle: ``(loglik (K,), non-finite points)``.

    ``like`` and ``params`` are a :class:`~cimloc.localize.backends.CompiledBackend`'s entry
    point; the result equals ``backend.log_likelihood(world points)`` for the world points
    computed in IEEE float32, as :func:`cimloc.geometry.transform_points` computes them.
    """
    K = quaternions.shape[0]
    N = pts_cam.shape[0]
    loglik = np.empty(K)
    nonfinite = np.empty(K, dtype=np.int64)
    parallel, serial, _ = kernels_for(like)
    if K * N < PARALLEL_POINTS:  # one thread: the serial build, no thread pool to wake or set
        serial(quaternions, positions, pts_cam, 1, params, loglik, nonfinite)
    else:
        with threads_for(K * N, PARALLEL_POINTS):
            n_chunks = max(1, min(K, 4 * numba.get_num_threads()))
            parallel(quaternions, positions, pts_cam, n_chunks, params, loglik, nonfinite)
    return loglik, int(nonfinite.sum())


def measure_log_likelihood(
    flat: np.ndarray, offsets: np.ndarray, r: np.ndarray, camera: PinholeCamera, width: int,
    quaternions: np.ndarray, positions: np.ndarray, like, params: tuple,
) -> tuple[np.ndarray, np.ndarray, int]:  # fmt: skip
    """The ``r``-th valid pixels back-projected and scored by every particle in one call, on one thread:
    ``(pts_cam (N, 3), loglik (K,), non-finite points)``, as :func:`select_valid_pixels`,
    :func:`cimloc.geometry.backproject` and :func:`project_log_likelihood` give them
    (for work below :data:`PARALLEL_POINTS`)."""
    K = quaternions.shape[0]
    pts = np.empty((r.shape[0], 3), dtype=np.float32)
    loglik = np.empty(K)
    nonfinite = np.empty(K, dtype=np.int64)
    kernels_for(like)[2](
        flat, offsets, r, width, camera.cx, camera.cy, camera.fx, camera.fy, quaternions, positions,
        params, pts, loglik, nonfinite,
    )  # fmt: skip
    return pts, loglik, int(nonfinite.sum())


def draw_pixels(depth_m: np.ndarray, n_pixels: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n_pixels`` i.i.d. uniform draws among the non-zero, finite depth pixels: rows and columns.

    Independent draws (with replacement) are what the product of per-pixel likelihoods
    of eq. 12 assumes, and they cost O(N) after one O(H W) counting pass
    (:func:`valid_pixel_offsets`), without the O(H W) permutation
    of a draw without replacement or an index of every valid pixel.  Draw ``j`` is valid
    pixel number ``rng.integers(0, n_valid)`` in image order.  An image without a valid
    pixel gives empty arrays.
    """
    depth = np.asarray(depth_m)
    flat, offsets = valid_pixel_offsets(depth)
    n_valid = int(offsets[-1])
    if n_valid == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    idx = select_valid_pixels(flat, offsets, rng.integers(0, n_valid, int(n_pixels)))
    return np.divmod(idx, depth.shape[1])


def frame_points(
    depth_m: np.ndarray | None, camera: PinholeCamera, n_pixels: int, rng: np.random.Generator
) -> np.ndarray | None:
    """Eq. 5 up to the camera frame: ``n_pixels`` random non-zero depth pixels as ``(N, 3)`` float32.

    Pixels are drawn by :func:`draw_pixels` and back-projected by
    :func:`cimloc.geometry.backproject`.  Returns ``None`` for a missing frame or one
    without a single valid pixel (the filter then skips its update).
    """
    if depth_m is None:
        return None
    depth = np.asarray(depth_m)
    if depth.shape != camera.shape:
        raise FilterError(f"depth frame has shape {depth.shape}, the camera expects {camera.shape}", field="depth_m")
    v, u = draw_pixels(depth, n_pixels, rng)
    if v.size == 0:
        return None
    return backproject(depth, camera, v, u)
