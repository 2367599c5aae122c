"""The particle set of the 6-DoF filter.

A particle is a camera pose hypothesis ``T_wc`` stored as a position ``(3,)`` in metres
and a unit quaternion ``(4,)`` (w, x, y, z), with a log-weight.  Weights are kept in the
log domain and normalized (``logsumexp(log_weights) == 0``) so that no product of
per-frame likelihoods ever underflows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cimloc.errors import InputError
from cimloc.geometry.poses import pose_from_quat_trans, pose_to_quat_trans
from cimloc.geometry.rotations import quat_from_rotvec, quat_multiply, quat_normalize, quat_to_rotmat, rotmat_to_euler


def logsumexp(x: np.ndarray) -> float:
    """``log sum exp(x)`` of a 1-D array, stable (``-inf`` when every entry is ``-inf``)."""
    m = np.max(x)
    if not np.isfinite(m):
        return float(m)
    return float(m + np.log(np.sum(np.exp(x - m))))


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
        self.quaternions = quat_normalize(np.asarray(self.quaternions, dtype=np.float64), where="particle quaternions")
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
        """(roll, pitch, yaw) ``(K, 3)`` in radians (:func:`cimloc.geometry.rotations.rotmat_to_euler`)."""
        return np.stack(rotmat_to_euler(self.rotations()), axis=-1)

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
        q = quat_multiply(self.quaternions, quat_from_rotvec(d_rotvec_body))
        return ParticleSet(self.positions + d_pos, q, self.log_weights.copy())
