"""The adaptive motion model's pose arithmetic, compiled (:class:`cimloc.localize.motion.AdaptiveMotion`).

Per frame the model compares the estimate with its prediction (the correction
``P_t^-1 E_t``), takes the body-frame step between consecutive estimates
(``E_{t-1}^-1 E_t``), smooths it into a velocity and turns that back into a pose increment;
per prediction it composes the increment onto the last estimate.  In NumPy that is about
forty small calls on 4x4 matrices (``pose_inverse``, ``pose_compose``, ``rotmat_to_quat``,
``quat_to_rotvec``, ``quat_from_rotvec``, ``quat_to_rotmat``): 0.3 ms per frame, more than
the lookups of the paper's 100 x 185 workload.  Here it is one call per ``observe``
(:func:`observe_kernel`) and one per prediction (:func:`compose_kernel`).

The formulas are those of the NumPy forms of :mod:`cimloc.geometry`, with their sums in the
same order: Shepperd's method for the quaternion of a rotation matrix, the log and exp maps
of :func:`~cimloc.geometry.rotations.quat_to_rotvec` and
:func:`~cimloc.geometry.rotations.quat_from_rotvec` (with their small-angle forms),
:func:`~cimloc.geometry.rotations.quat_to_rotmat_nb`.  NumPy multiplies 4x4 matrices through
BLAS (fused multiply-adds in its own order), so a composed pose can differ from the NumPy
composition in the last bit (tested to 1e-12); the results are deterministic.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cimloc.geometry.rotations import quat_to_rotmat_nb, quat_to_rotvec_nb


@njit(cache=True, inline="always")
def rotmat_quat_nb(m):  # pragma: no cover - compiled
    """Unit quaternion ``(w, x, y, z)``, ``w >= 0``, of the rotation block ``m[:3, :3]``:
    :func:`~cimloc.geometry.rotations.rotmat_to_quat` (Shepperd: the largest of ``w, x, y, z``
    recovered from the diagonal first; ties to the first), then normalized as it does."""
    m00, m01, m02 = m[0, 0], m[0, 1], m[0, 2]
    m10, m11, m12 = m[1, 0], m[1, 1], m[1, 2]
    m20, m21, m22 = m[2, 0], m[2, 1], m[2, 2]
    tr = m00 + m11 + m22
    case = 0
    best = tr
    if m00 > best:
        case, best = 1, m00
    if m11 > best:
        case, best = 2, m11
    if m22 > best:
        case = 3
    if case == 0:
        s = np.sqrt(max(1.0 + tr, 1e-300)) * 2.0
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif case == 1:
        s = np.sqrt(max(1.0 + m00 - m11 - m22, 1e-300)) * 2.0
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif case == 2:
        s = np.sqrt(max(1.0 + m11 - m00 - m22, 1e-300)) * 2.0
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = np.sqrt(max(1.0 + m22 - m00 - m11, 1e-300)) * 2.0
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return w, x, y, z


@njit(cache=True, inline="always")
def _relative_nb(A, B, out):  # pragma: no cover - compiled
    """``out (4, 4) = A^-1 B`` for rigid poses: ``[R_A^T, -R_A^T t_A]`` times ``B``
    (``pose_inverse``, then ``pose_compose``)."""
    inv = np.zeros((4, 4))
    for i in range(3):
        for j in range(3):
            inv[i, j] = A[j, i]
        inv[i, 3] = -(A[0, i] * A[0, 3] + A[1, i] * A[1, 3] + A[2, i] * A[2, 3])
    inv[3, 3] = 1.0
    _compose_nb(inv, B, out)


@njit(cache=True, inline="always")
def _compose_nb(A, B, out):  # pragma: no cover - compiled
    """``out (4, 4) = A B`` (``pose_compose``), each entry summed over ``k = 0..3`` in order."""
    for i in range(4):
        for j in range(4):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j] + A[i, 3] * B[3, j]


@njit(cache=True)
def compose_kernel(A, B, out):  # pragma: no cover - compiled
    """``out = A B`` for poses ``(4, 4)`` (:func:`~cimloc.geometry.poses.pose_compose`)."""
    _compose_nb(A, B, out)


@njit(cache=True)
def pose_quat_trans_kernel(T, out):  # pragma: no cover - compiled
    """``out (7,) = [q (w >= 0), t]`` of a pose ``(4, 4)`` (:func:`~cimloc.geometry.poses.pose_to_quat_trans`)."""
    out[0], out[1], out[2], out[3] = rotmat_quat_nb(T)
    out[4], out[5], out[6] = T[0, 3], T[1, 3], T[2, 3]


@njit(cache=True)
def observe_kernel(
    T,
    cov,
    pred,
    correct,
    last,
    step,
    vel,
    has_vel,
    ms,
    has_ms,
    rate,
    smoothing,
    out_spread,
    out_ms,
    out_vel,
    out_inc,
    out_qt,
):  # pragma: no cover - compiled
    """One :meth:`AdaptiveMotion.observe <cimloc.localize.motion.AdaptiveMotion.observe>` on estimate ``T (4, 4)``
    with covariance ``cov (6, 6)``.

    Writes ``out_spread (2,)``: the per-axis position and rotation variances (the traces of
    ``cov``'s blocks over 3); with ``correct``, ``out_ms (2,)``: the running mean square
    correction, ``(1 - rate) ms + rate c2`` (``c2 = c2_new`` without ``has_ms``), where ``c2``
    is the squared translation and rotation angle of ``pred^-1 T`` per axis; with ``step``,
    ``out_vel (6,)``: the smoothed body-frame velocity ``(1 - smoothing) vel + smoothing
    [t, rotvec]`` of ``last^-1 T`` (``vel = 0`` without ``has_vel``), its increment
    ``out_inc (4, 4)`` (exp map, then the rotation matrix) and ``out_qt (7,)``: the
    increment's ``[q, t]`` read back from that matrix as ``pose_to_quat_trans`` reads it.
    """
    out_spread[0] = (cov[0, 0] + cov[1, 1] + cov[2, 2]) / 3.0
    out_spread[1] = (cov[3, 3] + cov[4, 4] + cov[5, 5]) / 3.0
    rel = np.empty((4, 4))
    if correct:
        _relative_nb(pred, T, rel)
        w, x, y, z = rotmat_quat_nb(rel)
        rx, ry, rz = quat_to_rotvec_nb(w, x, y, z)
        c_pos = (rel[0, 3] * rel[0, 3] + rel[1, 3] * rel[1, 3] + rel[2, 3] * rel[2, 3]) / 3.0
        c_rot = (rx * rx + ry * ry + rz * rz) / 3.0
        if has_ms:
            out_ms[0] = (1.0 - rate) * ms[0] + rate * c_pos
            out_ms[1] = (1.0 - rate) * ms[1] + rate * c_rot
        else:
            out_ms[0], out_ms[1] = c_pos, c_rot
    if step:
        _relative_nb(last, T, rel)
        w, x, y, z = rotmat_quat_nb(rel)
        rx, ry, rz = quat_to_rotvec_nb(w, x, y, z)
        s = (rel[0, 3], rel[1, 3], rel[2, 3], rx, ry, rz)
        for a in range(6):
            v = vel[a] if has_vel else 0.0
            out_vel[a] = (1.0 - smoothing) * v + smoothing * s[a]
        vx, vy, vz = out_vel[3], out_vel[4], out_vel[5]
        angle = np.sqrt(vx * vx + vy * vy + vz * vz)
        half = 0.5 * angle
        f = 0.5 - angle * angle / 48.0 if angle < 1e-8 else np.sin(half) / angle
        R = quat_to_rotmat_nb(np.cos(half), f * vx, f * vy, f * vz)
        for i in range(3):
            for j in range(3):
                out_inc[i, j] = R[3 * i + j]
            out_inc[i, 3] = out_vel[i]
            out_inc[3, i] = 0.0
        out_inc[3, 3] = 1.0
        pose_quat_trans_kernel(out_inc, out_qt)
