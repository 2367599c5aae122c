"""Rotations: unit quaternions, rotation matrices, rotation vectors and Euler angles.

Conventions:

- Quaternions are ``(..., 4)`` arrays ordered **(w, x, y, z)**, Hamilton product,
  active rotation ``v' = q v q*``.  File readers convert each format's own order.
- Rotation vectors are ``(..., 3)`` axis times angle in radians (the exponential map).
- Euler angles (:func:`euler_to_rotmat`) are roll about x, pitch about y, yaw about z,
  composed as ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (intrinsic z-y'-x'', the aerospace
  convention for a body frame x forward, y left, z up).  Radians.

Every operation has one definition here.  The NumPy functions work on batches and are the
ones the particle filter calls every frame; SciPy's :class:`~scipy.spatial.transform.Rotation`
differs from them in the last bits, which would move the filter's seeded results, so it
serves only where no filter number depends on the result (:func:`quat_slerp`).  The
``*_nb`` functions are the scalar forms of the same formulas for compiled kernels (numba
``nopython`` code cannot call the NumPy functions); the tests hold both against SciPy.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from scipy.spatial.transform import Rotation

from cimloc.geometry.errors import GeometryError

__all__ = [
    "quat_validate",
    "quat_normalize",
    "quat_conjugate",
    "quat_multiply",
    "quat_to_rotmat",
    "rotmat_to_quat",
    "quat_from_rotvec",
    "quat_to_rotvec",
    "quat_weighted_mean",
    "quat_slerp",
    "quat_align_vectors",
    "euler_to_rotmat",
    "rotmat_to_euler",
    "quat_multiply_nb",
    "quat_to_rotvec_nb",
    "quat_to_euler_nb",
    "wrap_pi_nb",
]

_EPS_NORM = 1e-12


# --------------------------------------------------------------------------- quaternions


def quat_validate(q, *, where: str | None = None) -> np.ndarray:
    """Check quaternions ``(..., 4)`` (w, x, y, z): finite, non-zero norm.

    Parameters
    ----------
    q : array_like, shape (..., 4)
    where : str, optional
        Name of the input used in the message (``"argument q0"``, ``"03.pose line 7"``).

    Returns
    -------
    numpy.ndarray, float64, shape (..., 4)
        ``q`` as float64 (not normalized).

    Raises
    ------
    GeometryError
        For a wrong last dimension, non-finite components or a norm below 1e-12; the
        message carries the failing values and ``index`` the first bad row.
    """
    q = np.asarray(q, dtype=np.float64)
    label = where or "quaternion"
    if q.ndim == 0 or q.shape[-1] != 4:
        raise GeometryError(f"{label}: expected shape (..., 4) (w, x, y, z), got {q.shape}")
    flat = q.reshape(-1, 4)
    bad_finite = ~np.isfinite(flat).all(axis=1)
    if bad_finite.any():
        i = int(np.argmax(bad_finite))
        raise GeometryError(
            f"{label}: non-finite quaternion {flat[i].tolist()} (row {i}); expected finite (w, x, y, z)", index=i
        )
    norms = np.linalg.norm(flat, axis=1)
    bad_norm = norms < _EPS_NORM
    if bad_norm.any():
        i = int(np.argmax(bad_norm))
        raise GeometryError(
            f"{label}: zero-norm quaternion {flat[i].tolist()} (row {i}); expected a non-zero (w, x, y, z)", index=i
        )
    return q


def quat_normalize(q, *, where: str | None = None) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` from validated ``q``, sign-canonical with ``w >= 0``."""
    q = quat_validate(q, where=where)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_conjugate(q) -> np.ndarray:
    """Conjugate ``(w, -x, -y, -z)``: the inverse rotation of a unit quaternion."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_multiply(q1, q2) -> np.ndarray:
    """Hamilton product ``q1 * q2`` (rotation ``q2`` first, then ``q1``), broadcast."""
    q1 = np.asarray(q1, dtype=np.float64)
    q2 = np.asarray(q2, dtype=np.float64)
    w1, x1, y1, z1 = np.moveaxis(q1, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(q2, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_to_rotmat(q) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` (normalized first)."""
    q = quat_normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rotmat_to_quat(R) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` (w >= 0) of rotation matrices ``(..., 3, 3)``.

    Shepperd's method: for each matrix the largest of ``w, x, y, z`` is recovered from the
    diagonal first, which keeps the result accurate for every rotation angle.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise GeometryError(f"rotation matrix: expected shape (..., 3, 3), got {R.shape}")
    m = R.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((m.shape[0], 4))
    # case w largest
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    qw = np.stack(
        [0.25 * s, (m[:, 2, 1] - m[:, 1, 2]) / s, (m[:, 0, 2] - m[:, 2, 0]) / s, (m[:, 1, 0] - m[:, 0, 1]) / s], axis=1
    )
    s = np.sqrt(np.maximum(1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2], 1e-300)) * 2.0
    qx = np.stack(
        [(m[:, 2, 1] - m[:, 1, 2]) / s, 0.25 * s, (m[:, 0, 1] + m[:, 1, 0]) / s, (m[:, 0, 2] + m[:, 2, 0]) / s], axis=1
    )
    s = np.sqrt(np.maximum(1.0 + m[:, 1, 1] - m[:, 0, 0] - m[:, 2, 2], 1e-300)) * 2.0
    qy = np.stack(
        [(m[:, 0, 2] - m[:, 2, 0]) / s, (m[:, 0, 1] + m[:, 1, 0]) / s, 0.25 * s, (m[:, 1, 2] + m[:, 2, 1]) / s], axis=1
    )
    s = np.sqrt(np.maximum(1.0 + m[:, 2, 2] - m[:, 0, 0] - m[:, 1, 1], 1e-300)) * 2.0
    qz = np.stack(
        [(m[:, 1, 0] - m[:, 0, 1]) / s, (m[:, 0, 2] + m[:, 2, 0]) / s, (m[:, 1, 2] + m[:, 2, 1]) / s, 0.25 * s], axis=1
    )
    for case, val in enumerate((qw, qx, qy, qz)):
        sel = k == case
        q[sel] = val[sel]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def quat_from_rotvec(rotvec) -> np.ndarray:
    """Exponential map: unit quaternions ``(..., 4)`` (w, x, y, z) of rotation vectors ``(..., 3)`` (rad)."""
    rv = np.asarray(rotvec, dtype=np.float64)
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(a/2)/a, with its Taylor series near 0
    small = angle < 1e-8
    k = np.where(small, 0.5 - angle * angle / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([np.cos(half), k * rv], axis=-1)


def quat_to_rotvec(q) -> np.ndarray:
    """Logarithmic map: rotation vectors ``(..., 3)`` (rad, angle in [0, pi]) of quaternions ``(..., 4)``."""
    q = quat_normalize(q)  # w >= 0: the short way round
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    small = s < 1e-12
    k = np.where(small, 2.0, angle / np.where(small, 1.0, s))
    return k * v


def quat_weighted_mean(q, w) -> np.ndarray:
    """Weighted average rotation ``(4,)`` of quaternions ``(K, 4)`` with weights ``(K,)``.

    Markley et al., "Averaging quaternions" (J. Guidance, Control, and Dynamics, 2007): the
    principal eigenvector of ``sum_i w_i q_i q_i^T``, insensitive to the sign of each ``q_i``;
    unit with ``w >= 0``.
    """
    q = np.asarray(q, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    M = np.einsum("k,ki,kj->ij", w, q, q)
    _, vecs = np.linalg.eigh(M)
    return quat_normalize(vecs[:, -1])


def quat_slerp(q0, q1, t) -> np.ndarray:
    """Spherical linear interpolation from ``q0`` (t=0) to ``q1`` (t=1) along the short arc.

    ``q0``, ``q1`` are ``(..., 4)``, ``t`` broadcasts against their leading shape.  The
    result is ``q0 exp(t log(q0^-1 q1))`` (SciPy's rotations; the log takes the short arc),
    unit with ``w >= 0``.
    """
    q0 = quat_normalize(q0, where="q0")
    q1 = quat_normalize(q1, where="q1")
    t = np.asarray(t, dtype=np.float64)[..., None]
    r0 = Rotation.from_quat(q0, scalar_first=True)
    step = (r0.inv() * Rotation.from_quat(q1, scalar_first=True)).as_rotvec()
    out = r0 * Rotation.from_rotvec(t * step)
    return quat_normalize(out.as_quat(canonical=True, scalar_first=True))


def quat_align_vectors(a, b) -> np.ndarray:
    """Shortest-arc rotations ``q`` ``(..., 4)`` with ``R(q) a = b`` for directions ``a, b`` ``(..., 3)``.

    ``a`` and ``b`` are normalized first.  For antiparallel vectors the rotation is a half
    turn about an axis orthogonal to ``a``.
    """
    a = _unit(a, "a")
    b = _unit(b, "b")
    a, b = np.broadcast_arrays(a, b)
    w = 1.0 + np.sum(a * b, axis=-1, keepdims=True)
    xyz = np.cross(a, b)
    # antiparallel: rotate by pi about any axis orthogonal to a
    anti = w[..., 0] < 1e-9
    if np.any(anti):
        ortho = np.cross(a[anti], np.array([1.0, 0.0, 0.0]))
        bad = np.linalg.norm(ortho, axis=-1) < 1e-6
        ortho[bad] = np.cross(a[anti][bad], np.array([0.0, 1.0, 0.0]))
        xyz = xyz.copy()
        w = w.copy()
        xyz[anti] = ortho / np.linalg.norm(ortho, axis=-1, keepdims=True)
        w[anti] = 0.0
    return quat_normalize(np.concatenate([w, xyz], axis=-1))


def _unit(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if v.shape[-1:] != (3,) or not np.isfinite(v).all() or np.any(n < _EPS_NORM):
        raise GeometryError(f"{name} must be a finite non-zero 3-vector, got {v.tolist()}")
    return v / n


# --------------------------------------------------------------------------- Euler angles


def euler_to_rotmat(roll, pitch, yaw) -> np.ndarray:
    """Rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` ``(..., 3, 3)``; angles in radians, broadcast."""
    roll, pitch, yaw = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (roll, pitch, yaw)))
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    R = np.empty(roll.shape + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def rotmat_to_euler(R) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(roll, pitch, yaw) in radians of ``R = Rz(yaw) Ry(pitch) Rx(roll)``; pitch in [-pi/2, pi/2].

    At gimbal lock (``|R20| > 1 - 1e-12``, |pitch| within 1.4e-6 rad of pi/2) roll is set
    to 0, the whole rotation about z goes into yaw, and pitch is taken as
    ``atan2(-R20, hypot(R00, R10))``: ``arcsin`` has an infinite slope there and would turn
    the matrix's rounding (1e-16) into a pitch error of 1e-8 rad.  :func:`quat_to_euler_nb`
    is the same formula for compiled kernels.
    """
    R = np.asarray(R, dtype=np.float64)
    lock = np.abs(R[..., 2, 0]) > 1.0 - 1e-12
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    if np.any(lock):
        pitch = np.where(lock, np.arctan2(-R[..., 2, 0], np.hypot(R[..., 0, 0], R[..., 1, 0])), pitch)
    roll = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    yaw = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    return roll, pitch, yaw


# --------------------------------------------------------------------------- compiled scalar forms


@nb.njit(cache=True, inline="always")
def quat_multiply_nb(w1, x1, y1, z1, w2, x2, y2, z2):  # pragma: no cover - compiled
    """Hamilton product ``q1 * q2`` of two scalar quaternions, as :func:`quat_multiply`."""
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


@nb.njit(cache=True, inline="always")
def quat_to_rotvec_nb(w, x, y, z):  # pragma: no cover - compiled
    """Rotation vector ``(rx, ry, rz)`` of a (not necessarily unit) quaternion, as :func:`quat_to_rotvec`."""
    n = np.sqrt(w * w + x * x + y * y + z * z)
    if w < 0:
        n = -n
    w, x, y, z = w / n, x / n, y / n, z / n
    s = np.sqrt(x * x + y * y + z * z)
    f = 2.0 if s < 1e-12 else 2.0 * np.arctan2(s, w) / s
    return f * x, f * y, f * z


@nb.njit(cache=True, inline="always")
def quat_to_euler_nb(w, x, y, z):  # pragma: no cover - compiled
    """(roll, pitch, yaw) of a quaternion: :func:`quat_to_rotmat` then :func:`rotmat_to_euler`, fused."""
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    if abs(r20) > 1.0 - 1e-12:
        r00 = 1 - 2 * (y * y + z * z)
        r10 = 2 * (x * y + w * z)
        pitch = np.arctan2(-r20, np.sqrt(r00 * r00 + r10 * r10))
        return 0.0, pitch, np.arctan2(-2 * (x * y - w * z), 1 - 2 * (x * x + z * z))
    pitch = np.arcsin(min(max(-r20, -1.0), 1.0))
    return np.arctan2(r21, r22), pitch, np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))


@nb.njit(cache=True, inline="always")
def wrap_pi_nb(d):  # pragma: no cover - compiled
    """The difference ``d`` of two angles in ``(-pi, pi]`` each, taken to ``(-pi, pi]`` by one turn.

    No ``sin``, ``cos`` or ``arctan2``: ``d - 2 pi`` above ``pi``, ``d + 2 pi`` at or below ``-pi``.
    """
    if d > np.pi:
        return d - 2.0 * np.pi
    if d <= -np.pi:
        return d + 2.0 * np.pi
    return d


@nb.njit(cache=True, inline="always")
def quat_to_rotmat_nb(w, x, y, z):  # pragma: no cover - compiled
    """Rows ``(r00, r01, r02, r10, .., r22)`` of the rotation of a quaternion, as :func:`quat_to_rotmat`.

    Normalized first as :func:`quat_normalize` does (norm summed w, x, y, z in order, sign
    made ``w >= 0``), so the result equals the NumPy form bit for bit.
    """
    n = np.sqrt(((w * w + x * x) + y * y) + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return (
        1 - 2 * (y * y + z * z),
        2 * (x * y - w * z),
        2 * (x * z + w * y),
        2 * (x * y + w * z),
        1 - 2 * (x * x + z * z),
        2 * (y * z - w * x),
        2 * (x * z - w * y),
        2 * (y * z + w * x),
        1 - 2 * (x * x + y * y),
    )
