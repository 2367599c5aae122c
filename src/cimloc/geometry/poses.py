"""Rigid-body poses: 4x4 SE(3) matrices, their algebra, and eq. 5b (points to the world frame).

A pose is a float64 ``(..., 4, 4)`` homogeneous matrix ``T_wc`` mapping camera coordinates
to world coordinates: ``p_w = R_wc p_c + t_wc``.  The hot path of the particle filter is
:func:`transform_points` (eq. 5b), numba-compiled and parallel over poses.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from cimloc.geometry.errors import GeometryError
from cimloc.geometry.rotations import quat_slerp, quat_to_rotmat, rotmat_to_euler, rotmat_to_quat

__all__ = [
    "pose_validate",
    "pose_from_rotmat_trans",
    "pose_from_quat_trans",
    "pose_to_quat_trans",
    "pose_to_xyz_rpy",
    "pose_inverse",
    "pose_compose",
    "pose_interpolate",
    "transform_points",
]


def pose_validate(T, *, where: str | None = None) -> np.ndarray:
    """Check poses ``(..., 4, 4)``: finite, last row ``[0, 0, 0, 1]``; returns float64."""
    T = np.asarray(T, dtype=np.float64)
    label = where or "pose"
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise GeometryError(f"{label}: expected shape (..., 4, 4), got {T.shape}")
    flat = T.reshape(-1, 4, 4)
    bad = ~np.isfinite(flat).all(axis=(1, 2))
    if bad.any():
        i = int(np.argmax(bad))
        raise GeometryError(f"{label}: non-finite pose (row {i}); expected finite values", index=i)
    bad = ~np.all(np.abs(flat[:, 3] - [0.0, 0.0, 0.0, 1.0]) < 1e-9, axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise GeometryError(f"{label}: last row {flat[i, 3].tolist()} (row {i}); expected [0, 0, 0, 1]", index=i)
    return T


def pose_from_rotmat_trans(R, t) -> np.ndarray:
    """Poses ``(..., 4, 4)`` from rotation matrices ``(..., 3, 3)`` and translations ``(..., 3)``, broadcast."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise GeometryError(f"rotation matrix: expected shape (..., 3, 3), got {R.shape}")
    if t.shape[-1:] != (3,):
        raise GeometryError(f"translation: expected shape (..., 3), got {t.shape}")
    if not np.isfinite(t).all():
        raise GeometryError("translation: non-finite values; expected finite metres")
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def pose_from_quat_trans(q, t) -> np.ndarray:
    """Poses ``(..., 4, 4)`` from quaternions ``(..., 4)`` (w, x, y, z) and translations ``(..., 3)``."""
    return pose_from_rotmat_trans(quat_to_rotmat(q), t)


def pose_to_quat_trans(T) -> tuple[np.ndarray, np.ndarray]:
    """Split poses ``(..., 4, 4)`` into unit quaternions ``(..., 4)`` (w >= 0) and translations."""
    T = pose_validate(T)
    return rotmat_to_quat(T[..., :3, :3]), T[..., :3, 3].copy()


def pose_to_xyz_rpy(T) -> np.ndarray:
    """``(..., 6)`` ``(x, y, z, roll, pitch, yaw)`` of poses ``(..., 4, 4)`` (m, rad; :func:`rotmat_to_euler`)."""
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([T[..., :3, 3], np.stack(rotmat_to_euler(T[..., :3, :3]), axis=-1)], axis=-1)


def pose_inverse(T) -> np.ndarray:
    """Inverse of rigid poses ``(..., 4, 4)``: ``[R^T, -R^T t]`` (``T_cw`` from ``T_wc``)."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def pose_compose(A, B) -> np.ndarray:
    """Composition ``A @ B`` of poses ``(..., 4, 4)`` (apply ``B`` first), broadcast."""
    return np.matmul(np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64))


def pose_interpolate(T0, T1, t) -> np.ndarray:
    """Interpolate poses: slerp of the rotation, linear in the translation.

    ``t`` = 0 gives ``T0``, 1 gives ``T1``; ``t`` broadcasts against the poses' leading shape.
    """
    q0, p0 = pose_to_quat_trans(T0)
    q1, p1 = pose_to_quat_trans(T1)
    t = np.asarray(t, dtype=np.float64)
    q = quat_slerp(q0, q1, t)
    p = p0 + t[..., None] * (p1 - p0)
    return pose_from_quat_trans(q, p)


# --------------------------------------------------------------------------- eq. 5b


@nb.njit(cache=True, parallel=True)
def _transform_points_kernel(T, p, out):  # pragma: no cover - compiled
    K = T.shape[0]
    N = p.shape[0]
    for k in nb.prange(K):
        r00 = np.float32(T[k, 0, 0])
        r01 = np.float32(T[k, 0, 1])
        r02 = np.float32(T[k, 0, 2])
        r10 = np.float32(T[k, 1, 0])
        r11 = np.float32(T[k, 1, 1])
        r12 = np.float32(T[k, 1, 2])
        r20 = np.float32(T[k, 2, 0])
        r21 = np.float32(T[k, 2, 1])
        r22 = np.float32(T[k, 2, 2])
        t0 = np.float32(T[k, 0, 3])
        t1 = np.float32(T[k, 1, 3])
        t2 = np.float32(T[k, 2, 3])
        for i in range(N):
            x = p[i, 0]
            y = p[i, 1]
            z = p[i, 2]
            out[k, i, 0] = r00 * x + r01 * y + r02 * z + t0
            out[k, i, 1] = r10 * x + r11 * y + r12 * z + t1
            out[k, i, 2] = r20 * x + r21 * y + r22 * z + t2


def transform_points(T_wc, points_cam, out: np.ndarray | None = None) -> np.ndarray:
    """Eq. 5b: camera-frame points to the world frame for ``K`` poses at once.

    ``C_w = R_wc C_c + t_wc`` for every pose (the paper writes it with ``R_cw^-1`` and
    ``T_cw``); this is the inner loop of the particle filter (one pose per particle).
    Each coordinate is the IEEE float32 sum ``((r0 x + r1 y) + r2 z) + t`` of the pose cast
    to float32 (no fused multiply-add), the sum the filter's fused projection computes, so
    both give the same world points (and the same DAC codes) bit for bit.

    Parameters
    ----------
    T_wc : array_like, shape (K, 4, 4) or (4, 4)
        Camera-to-world poses.
    points_cam : array_like, shape (N, 3)
        Camera-frame points (float32 is used without a copy).
    out : numpy.ndarray, float32, shape (K, N, 3), optional
        Pre-allocated output (reused across frames in a hot loop).

    Returns
    -------
    numpy.ndarray, float32, shape (K, N, 3)
        World-frame points (``(N, 3)`` if ``T_wc`` was a single ``(4, 4)`` pose).
    """
    T = np.asarray(T_wc, dtype=np.float64)
    single = T.ndim == 2
    if single:
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise GeometryError(f"transform_points: T_wc must be (K, 4, 4), got {np.shape(T_wc)}")
    p = np.ascontiguousarray(points_cam, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise GeometryError(f"transform_points: points must be (N, 3), got {p.shape}")
    shape = (T.shape[0], p.shape[0], 3)
    if out is None:
        out = np.empty(shape, dtype=np.float32)
    elif out.shape != shape or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise GeometryError(
            f"transform_points: out must be a C-contiguous float32 {shape} array, got {out.dtype} {out.shape}"
        )
    _transform_points_kernel(np.ascontiguousarray(T), p, out)
    return out[0] if single else out
