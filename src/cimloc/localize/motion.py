"""Motion models ``P(x_t | u_t, x_{t-1})`` of eq. 4a: a random walk and noisy odometry.

The paper's filter has no control input: children particles are "stochastic deviations"
of their parents (Sec. II).  That is :class:`RandomWalk`.  With a control input (an
odometry increment ``u_t``, the camera's motion between frames in its own frame)
:class:`NoisyOdometry` applies ``u_t`` to every particle with noise that grows with the
size of the motion (Thrun, Burgard & Fox, *Probabilistic Robotics*, Sec. 5.4, in 3D).

Default spreads follow the trajectories at hand: a hand-held or drone camera at
0.2-1 m/s filmed at 30 frames/s moves 0.7-3 cm and turns up to about 1 degree per frame
(RGB-D Scenes v2 scene 03: 0.7 cm mean, 1.4 cm max, 0.5 deg mean, 1.2 deg max).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cimloc.errors import InputError
from cimloc.geometry.poses import pose_compose, pose_inverse, pose_to_quat_trans
from cimloc.geometry.rotations import quat_from_rotvec, quat_multiply, quat_to_rotmat, quat_to_rotvec
from cimloc.localize.particles import ParticleSet


class MotionError(InputError):
    """Bad motion-model parameters or a malformed control input."""


class MotionModel(Protocol):
    """Samples ``x_t ~ P(x_t | u_t, x_{t-1})`` for every particle (eq. 4a)."""

    def predict(self, particles: ParticleSet, rng: np.random.Generator, u: np.ndarray | None = None) -> ParticleSet: ...


def _check_positive(**values: float) -> None:
    for name, v in values.items():
        if not (np.isfinite(v) and v >= 0):
            raise MotionError(f"{name} = {v!r}; expected a finite number >= 0", field=name)


@dataclass(frozen=True)
class RandomWalk:
    """The paper's stochastic deviations: ``p += N(0, sigma_pos^2 I)``, ``q <- q exp(N(0, sigma_rot^2 I))``.

    Parameters
    ----------
    sigma_pos_m : float
        Standard deviation of the per-frame position step along each world axis, metres
        (default 1.5 cm: covers 0.2-1 m/s at 30 frames/s).
    sigma_rot_rad : float
        Standard deviation of the per-frame rotation about each camera axis, radians
        (default 0.015 rad = 0.86 deg).
    """

    sigma_pos_m: float = 0.015
    sigma_rot_rad: float = 0.015

    def __post_init__(self):
        _check_positive(sigma_pos_m=self.sigma_pos_m, sigma_rot_rad=self.sigma_rot_rad)

    def predict(self, particles: ParticleSet, rng: np.random.Generator, u: np.ndarray | None = None) -> ParticleSet:
        """Children of ``particles`` one frame later (``u`` is ignored: no control input)."""
        K = len(particles)
        return particles.perturbed(
            rng.normal(0.0, self.sigma_pos_m, (K, 3)), rng.normal(0.0, self.sigma_rot_rad, (K, 3))
        )


@dataclass(frozen=True)
class NoisyOdometry:
    """Odometry motion model: ``T_t = T_{t-1} u_t exp(noise)``, noise growing with ``|u_t|``.

    ``u_t`` is the camera's motion from frame ``t-1`` to ``t`` expressed in the frame of
    ``t-1`` (``T_{t-1}^-1 T_t``, a 4x4 pose).  Per particle the increment is perturbed in
    the camera frame with

    - translation noise, per axis: ``floor_pos_m + a_tt |dt| + a_tr |dtheta|``,
    - rotation noise, per axis: ``floor_rot_rad + a_rr |dtheta| + a_rt |dt|``,

    ``|dt|`` in metres and ``|dtheta|`` in radians (the 3D form of Thrun et al.'s
    ``alpha_1..alpha_4``).
    """

    a_tt: float = 0.1
    a_tr: float = 0.02
    a_rr: float = 0.1
    a_rt: float = 0.05
    floor_pos_m: float = 0.002
    floor_rot_rad: float = 0.002

    def __post_init__(self):
        _check_positive(
            a_tt=self.a_tt,
            a_tr=self.a_tr,
            a_rr=self.a_rr,
            a_rt=self.a_rt,
            floor_pos_m=self.floor_pos_m,
            floor_rot_rad=self.floor_rot_rad,
        )

    def predict(self, particles: ParticleSet, rng: np.random.Generator, u: np.ndarray | None = None) -> ParticleSet:
        """Apply the odometry increment ``u`` (4, 4) with noise to every particle."""
        if u is None:
            raise MotionError(
                "noisy odometry needs a control input u (the 4x4 camera motion "
                "between frames); use RandomWalk without one",
                field="u",
            )
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (4, 4) or not np.isfinite(u).all():
            raise MotionError(f"control input u must be a finite (4, 4) pose, got shape {u.shape}", field="u")
        q_u, t_u = pose_to_quat_trans(u)
        dt = float(np.linalg.norm(t_u))
        dth = float(np.linalg.norm(quat_to_rotvec(q_u)))
        s_pos = self.floor_pos_m + self.a_tt * dt + self.a_tr * dth
        s_rot = self.floor_rot_rad + self.a_rr * dth + self.a_rt * dt
        K = len(particles)
        t_noisy = t_u[None, :] + rng.normal(0.0, s_pos, (K, 3))  # camera frame of t-1
        q_noisy = quat_multiply(q_u[None, :], quat_from_rotvec(rng.normal(0.0, s_rot, (K, 3))))
        R = quat_to_rotmat(particles.quaternions)
        positions = particles.positions + np.einsum("kij,kj->ki", R, t_noisy)
        quats = quat_multiply(particles.quaternions, q_noisy)
        return ParticleSet(positions, quats, particles.log_weights.copy())


def odometry_increments(T_wc: np.ndarray) -> np.ndarray:
    """Control inputs ``u_t = T_{t-1}^-1 T_t`` ``(F, 4, 4)`` of a trajectory ``(F, 4, 4)`` (``u_0 = I``)."""
    T = np.asarray(T_wc, dtype=np.float64)
    u = np.empty_like(T)
    u[0] = np.eye(4)
    u[1:] = pose_compose(pose_inverse(T[:-1]), T[1:])
    return u
