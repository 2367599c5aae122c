"""The particle set of the 6-DoF filter.

A particle is a camera pose hypothesis ``T_wc`` stored as a position ``(3,)`` in metres
and a unit quaternion ``(4,)`` (w, x, y, z), with a log-weight.  Weights are kept in the
log domain and normalized (``logsumexp(log_weights) == 0``) so that no product of
per-frame likelihoods ever underflows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from cimloc.errors import InputError
from cimloc.geometry.poses import pose_from_quat_trans, pose_to_quat_trans
from cimloc.geometry.rotations import (
    quat_multiply_nb,
    quat_normalize,
    quat_to_rotmat,
    quat_to_rotmat_nb,
    rotmat_to_euler,
)

#: Smallest quaternion norm accepted (that of :func:`cimloc.geometry.rotations.quat_validate`).
_EPS_NORM = 1e-12


def logsumexp(x: np.ndarray) -> float:
    """``log sum exp(x)`` of a 1-D array, stable (``-inf`` when every entry is ``-inf``)."""
    m = np.max(x)
    if not np.isfinite(m):
        return float(m)
    return float(m + np.log(np.sum(np.exp(x - m))))


@njit(cache=True)
def normalize_quats_kernel(q, out):  # pragma: no cover - compiled
    """:func:`~cimloc.geometry.rotations.quat_normalize` of ``q (K, 4)`` into ``out``, bit for bit.

    Same arithmetic as the NumPy form (the norm summed w, x, y, z in order, one division
    per component, the sign flipped where ``w < 0``) without its temporaries.  Returns False
    (``out`` undefined) when a row is non-finite or has a norm below ``_EPS_NORM``; the
    caller then lets the NumPy form raise its error.
    """
    for k in range(q.shape[0]):
        w, x, y, z = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        if not (np.isfinite(w) and np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            return False
        n = np.sqrt(((w * w + x * x) + y * y) + z * z)
        if n < _EPS_NORM:
            return False
        w, x, y, z = w / n, x / n, y / n, z / n
        if w < 0:
            w, x, y, z = -w, -x, -y, -z
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = w, x, y, z
    return True


@njit(cache=True)
def euler_inputs_kernel(q, out):  # pragma: no cover - compiled
    """The arguments of :func:`~cimloc.geometry.rotations.rotmat_to_euler`'s ``arcsin`` and
    ``arctan2`` calls for the rotations of ``q (K, 4)``, bit for bit (``quat_to_rotmat_nb``):
    ``out (6, K)`` holds ``clip(-R20, -1, 1)``, ``R21``, ``R22``, yaw's ``(R10, R00)`` (or
    ``(-R01, R11)`` at gimbal lock, ``|R20| > 1 - 1e-12``) and 1 at gimbal lock, else 0.
    Returns whether any row is at gimbal lock."""
    lock = False
    for k in range(q.shape[0]):
        r00, r01, _, r10, r11, _, r20, r21, r22 = quat_to_rotmat_nb(q[k, 0], q[k, 1], q[k, 2], q[k, 3])
        out[0, k] = min(max(-r20, -1.0), 1.0)
        out[1, k] = r21
        out[2, k] = r22
        if abs(r20) > 1.0 - 1e-12:
            lock = True
            out[3, k] = -r01
            out[4, k] = r11
            out[5, k] = 1.0
        else:
            out[3, k] = r10
            out[4, k] = r00
            out[5, k] = 0.0
    return lock


def quat_euler(q: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) ``(K, 3)`` in radians of quaternions ``q (K, 4)``
    (:func:`cimloc.geometry.rotations.rotmat_to_euler`).

    The matrix arithmetic compiled (:func:`euler_inputs_kernel`), the ``arcsin`` and
    ``arctan2`` NumPy's (numba's differ in the last bit); the same numbers as
    ``rotmat_to_euler(quat_to_rotmat(q))``, which gimbal-locked rows still go through.
    """
    K = q.shape[0]
    a = np.empty((6, K))
    lock = euler_inputs_kernel(q, a)
    out = np.empty((K, 3))
    out[:, 0] = np.arctan2(a[1], a[2])
    out[:, 1] = np.arcsin(a[0])
    out[:, 2] = np.arctan2(a[3], a[4])
    if lock:
        rows = a[5] > 0.0
        out[rows] = np.stack(rotmat_to_euler(quat_to_rotmat(q[rows])), axis=-1)
    return out


@njit(cache=True)
def rotate_body_kernel(q, rotvec, out):  # pragma: no cover - compiled
    """``q * exp(rotvec)`` per row, unnormalized: :func:`~cimloc.geometry.rotations.quat_from_rotvec`
    then :func:`~cimloc.geometry.rotations.quat_multiply`, bit for bit (same operations in the
    same order, the Taylor form of ``sin(a/2)/a`` below ``a = 1e-8``)."""
    for k in range(q.shape[0]):
        rx, ry, rz = rotvec[k, 0], rotvec[k, 1], rotvec[k, 2]
        angle = np.sqrt((rx * rx + ry * ry) + rz * rz)
        half = 0.5 * angle
        if angle < 1e-8:
            f = 0.5 - angle * angle / 48.0
        else:
            f = np.sin(half) / angle
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = quat_multiply_nb(
            q[k, 0], q[k, 1], q[k, 2], q[k, 3], np.cos(half), f * rx, f * ry, f * rz
        )


def normalized_quaternions(q, where: str) -> np.ndarray:
    """Unit, sign-canonical quaternions ``(K, 4)``: :func:`~cimloc.geometry.rotations.quat_normalize`, compiled."""
    q = np.ascontiguousarray(q, dtype=np.float64)
    if q.ndim == 2 and q.shape[1] == 4:
        out = np.empty_like(q)
        if normalize_quats_kernel(q, out):
            return out
    return quat_normalize(q, where=where)  # other shapes, and the error of a bad row


class ParticleError(InputError):
    """A malformed particle set (shapes that disagree, non-finite states or weights)."""


@dataclass
class ParticleSet:
    """``K`` weighted pose hypotheses.

    Attributes
    ----------
    positions : numpy.ndarray, float64, shape (K, 3)
        Camera positions in the world frame, metres.
    quaternions : numpy.ndarray, float64, shape (K, 4)
        Camera-to-world rotations, unit (w, x, y, z).
    log_weights : numpy.ndarray, float64, shape (K,)
        Normalized log-weights (``logsumexp == 0``).
    """

    positions: np.ndarray
    quaternions: np.ndarray
    log_weights: np.ndarray

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64)
        self.quaternions = normalized_quaternions(self.quaternions, where="particle quaternions")
        self.log_weights = np.asarray(self.log_weights, dtype=np.float64)
        K = self.positions.shape[0] if self.positions.ndim == 2 else -1
        if (
            self.positions.shape != (K, 3)
            or self.quaternions.shape != (K, 4)
            or self.log_weights.shape != (K,)
            or K < 1
        ):
            raise ParticleError(
                f"particle set needs positions (K, 3), quaternions (K, 4) and log_weights "
                f"(K,) with K >= 1; got {self.positions.shape}, {self.quaternions.shape}, "
                f"{self.log_weights.shape}",
                field="particles",
            )
        if not np.isfinite(self.positions).all():
            raise ParticleError("particle positions contain non-finite values", field="positions")
        if np.isnan(self.log_weights).any() or not np.isfinite(self.log_weights).any():
            raise ParticleError("particle log-weights are NaN or all -inf", field="log_weights")
        self.log_weights = self.log_weights - logsumexp(self.log_weights)

    @classmethod
    def uniform(cls, positions: np.ndarray, quaternions: np.ndarray) -> ParticleSet:
        """Particles with equal weights ``1/K``."""
        K = np.asarray(positions).shape[0]
        return cls(positions, quaternions, np.full(K, -np.log(max(K, 1))))

    @classmethod
    def from_poses(cls, T_wc: np.ndarray, log_weights: np.ndarray | None = None) -> ParticleSet:
        """Particles from camera-to-world poses ``(K, 4, 4)`` (equal weights unless given)."""
        q, t = pose_to_quat_trans(np.asarray(T_wc, dtype=np.float64))
        if log_weights is None:
            return cls.uniform(t, q)
        return cls(t, q, log_weights)

    def __len__(self) -> int:
        return self.positions.shape[0]

    @property
    def weights(self) -> np.ndarray:
        """Normalized weights ``(K,)``."""
        w = np.exp(self.log_weights)
        return w / w.sum()

    def poses(self) -> np.ndarray:
        """Camera-to-world poses ``T_wc`` ``(K, 4, 4)`` float64."""
        return pose_from_quat_trans(self.quaternions, self.positions)

    def rotations(self) -> np.ndarray:
        """Rotation matrices ``R_wc`` ``(K, 3, 3)``."""
        return quat_to_rotmat(self.quaternions)

    def euler(self) -> np.ndarray:
        """(roll, pitch, yaw) ``(K, 3)`` in radians (:func:`quat_euler`)."""
        return quat_euler(self.quaternions)

    def states(self) -> np.ndarray:
        """``(K, 6)`` states ``(x, y, z, roll, pitch, yaw)`` in metres and radians (for binning)."""
        return np.concatenate([self.positions, self.euler()], axis=1)

    def take(self, idx: np.ndarray) -> ParticleSet:
        """The particles ``idx`` (repeats allowed) with equal weights: the result of resampling."""
        idx = np.asarray(idx, dtype=np.int64)
        return ParticleSet.uniform(self.positions[idx], self.quaternions[idx])

    def concat(self, other: ParticleSet, other_mass: float) -> ParticleSet:
        """This set and ``other`` joined, ``other`` carrying total weight ``other_mass`` in (0, 1)."""
        lw = np.concatenate([self.log_weights + np.log1p(-other_mass), other.log_weights + np.log(other_mass)])
        return ParticleSet(
            np.concatenate([self.positions, other.positions]), np.concatenate([self.quaternions, other.quaternions]), lw
        )

    def perturbed(self, d_pos: np.ndarray, d_rotvec_body: np.ndarray) -> ParticleSet:
        """Each particle moved by ``d_pos`` (K, 3) (world frame, m) and rotated by ``d_rotvec_body``
        (K, 3) (camera frame, rad): ``q <- q * exp(d_rotvec)``; weights kept."""
        rv = np.ascontiguousarray(d_rotvec_body, dtype=np.float64)
        if rv.shape != self.positions.shape:
            raise ParticleError(
                f"rotation steps must be (K, 3) = {self.positions.shape}, got {rv.shape}", field="d_rotvec"
            )
        q = np.empty_like(self.quaternions)
        rotate_body_kernel(self.quaternions, rv, q)
        return ParticleSet(self.positions + d_pos, q, self.log_weights.copy())
