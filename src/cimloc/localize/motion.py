"""Motion models ``P(x_t | u_t, x_{t-1})`` of eq. 4a: adaptive constant velocity, random walk, noisy odometry.

The paper's filter has no control input: children particles are "stochastic deviations"
of their parents (Sec. II).  That is :class:`RandomWalk`, whose fixed spreads (1.5 cm and
0.86 deg per frame) fit one kind of trajectory (scene 03's hand-held motion, docs/measurements.md).
With a control input (an odometry increment ``u_t``, the camera's motion between frames in
its own frame) :class:`NoisyOdometry` applies ``u_t`` to every particle with noise that
grows with the size of the motion (Thrun, Burgard & Fox, *Probabilistic Robotics*, Sec.
5.4, in 3D).

:class:`AdaptiveMotion` (the default, ``--motion adaptive``) needs no spread set by hand:
it predicts with the filter's own velocity (the body-frame increment between its last two
estimates, or ``u_t`` where odometry gives one) and sizes the noise from the filter's own
statistics (see the class).  It keeps state between frames: one instance per filter run.

:data:`MOTIONS` names the choices of ``--motion``; :func:`make_motion` builds one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numba import njit

from cimloc.errors import InputError
from cimloc.geometry.poses import pose_compose, pose_inverse, pose_to_quat_trans, pose_validate
from cimloc.geometry.rotations import (
    quat_from_rotvec,
    quat_multiply,
    quat_multiply_nb,
    quat_to_rotmat,
    quat_to_rotvec,
)
from cimloc.localize.motion_kernels import compose_kernel, observe_kernel, pose_quat_trans_kernel
from cimloc.localize.particles import ParticleSet

#: Names of the motion models of ``--motion`` (the first is the default).
MOTIONS = ("adaptive", "random-walk")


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


@njit(cache=True)
def predict_increment_kernel(
    positions, quats, t_inc, q_inc, sigma_pos, sigma_rot, noise_pos, noise_rot, out_pos, out_q
):  # pragma: no cover - compiled
    """Eq. 4a with a body-frame increment, per particle ``k``: ``T_k <- T_k inc exp(noise_k)``.

    ``inc`` is ``(q_inc (4,), t_inc (3,))`` in the frame of ``t-1``; the noise is
    ``sigma_pos * noise_pos[k]`` (m, added to ``t_inc`` in that frame) and the rotation vector
    ``sigma_rot * noise_rot[k]`` (rad, applied after ``q_inc`` in the camera frame), from
    standard normal draws ``(K, 3)``.  Writes ``out_pos (K, 3)`` and unit ``out_q (K, 4)``
    (``w >= 0``).  The scalar quaternion helpers of :mod:`cimloc.geometry.rotations` are
    inlined, so a fused filter step can call this per particle set without Python loops.
    """
    K = positions.shape[0]
    for k in range(K):
        w, x, y, z = quats[k, 0], quats[k, 1], quats[k, 2], quats[k, 3]
        tx = t_inc[0] + sigma_pos * noise_pos[k, 0]
        ty = t_inc[1] + sigma_pos * noise_pos[k, 1]
        tz = t_inc[2] + sigma_pos * noise_pos[k, 2]
        # rotate (tx, ty, tz) by q: R t
        r00 = 1 - 2 * (y * y + z * z)
        r01 = 2 * (x * y - w * z)
        r02 = 2 * (x * z + w * y)
        r10 = 2 * (x * y + w * z)
        r11 = 1 - 2 * (x * x + z * z)
        r12 = 2 * (y * z - w * x)
        r20 = 2 * (x * z - w * y)
        r21 = 2 * (y * z + w * x)
        r22 = 1 - 2 * (x * x + y * y)
        out_pos[k, 0] = positions[k, 0] + r00 * tx + r01 * ty + r02 * tz
        out_pos[k, 1] = positions[k, 1] + r10 * tx + r11 * ty + r12 * tz
        out_pos[k, 2] = positions[k, 2] + r20 * tx + r21 * ty + r22 * tz
        # exp of the rotation noise
        rx = sigma_rot * noise_rot[k, 0]
        ry = sigma_rot * noise_rot[k, 1]
        rz = sigma_rot * noise_rot[k, 2]
        a = np.sqrt(rx * rx + ry * ry + rz * rz)
        f = 0.5 - a * a / 48.0 if a < 1e-8 else np.sin(0.5 * a) / a
        w1, x1, y1, z1 = quat_multiply_nb(w, x, y, z, q_inc[0], q_inc[1], q_inc[2], q_inc[3])
        w2, x2, y2, z2 = quat_multiply_nb(w1, x1, y1, z1, np.cos(0.5 * a), f * rx, f * ry, f * rz)
        n = np.sqrt(w2 * w2 + x2 * x2 + y2 * y2 + z2 * z2)
        if w2 < 0:
            n = -n
        out_q[k, 0] = w2 / n
        out_q[k, 1] = x2 / n
        out_q[k, 2] = y2 / n
        out_q[k, 3] = z2 / n


def _spread(particles: ParticleSet) -> np.ndarray:
    """Per-axis variances of a particle set: position (m^2) and rotation about the weighted mean (rad^2)."""
    from cimloc.localize.estimates import estimate_pose

    cov = estimate_pose(particles).covariance
    return np.array([np.trace(cov[:3, :3]) / 3.0, np.trace(cov[3:, 3:]) / 3.0])


_ZERO2 = np.zeros(2)
_ZERO6 = np.zeros(6)
_EYE4 = np.eye(4)
_IDENTITY_QT = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # [q, t] of the identity


@dataclass
class AdaptiveMotion:
    """Constant-velocity prediction with process noise matched to the filter's own corrections.

    Prediction: every particle moves by the same body-frame increment ``inc_t`` and then by
    noise (:func:`predict_increment_kernel`).  ``inc_t`` is the filter's velocity: the
    body-frame steps between its consecutive estimates (``E_{t-2}^-1 E_{t-1}``, as a
    translation and a rotation vector) averaged exponentially with weight ``smoothing`` on
    the newest, starting at rest -- or the odometry ``u_t`` when one is given.

    Noise, per axis, from three rules with no length or angle set by hand:

    - *covariance matching* (Mehra 1972; Myers & Tapley 1976): the correction
      ``c_t = P_t^-1 E_t`` between the predicted mean ``P_t = E_{t-1} inc_t`` and the
      estimate the measurement gave is what the prediction got wrong; its running mean
      square ``s^2`` per axis (exponential average of weight ``rate`` on the newest) is the
      process noise, scaled by ``gain``.  A set too narrow to contain the truth still
      moves its mean towards it, by up to about its own spread, so the next noise grows with
      the miss; a set much wider than the prediction's error is corrected little and shrinks;
    - *spread floor*: plus ``floor`` times the particles' own spread after the update (the
      position and rotation covariance of the estimate), so the set never collapses below
      the resolution the measurement gives (where the measurement says nothing the spread
      grows by a factor ``sqrt(1 + floor^2)`` per frame);
    - *start*: until a correction has been seen, the spread of the initial particle set.

    With 100 particles and a sharp likelihood the estimate sits on the best few particles, so
    the correction also carries the estimate's own scatter, a fraction of the set's spread;
    ``gain`` must keep that feedback below 1: 2 diverged on scene 03, 0.5 and 0.7 lost the
    procedural flight, 1 tracked both (see docs/cim-modes.md, defaults).

    With a control input (``u_t``, odometry) the increment is ``u_t`` and, where ``odometry``
    is given, its noise is that model's (sized by the motion, :class:`NoisyOdometry`) rather
    than the matched one; a frame the odometry missed (``u_t = None``: no association, an
    ICP increment rejected by :func:`cimloc.localize.odometry.icp_increment`) falls back to
    the filter's own velocity and the matched noise.  The velocity and the correction
    statistics are kept up on every frame either way.

    Parameters
    ----------
    gain : float
        Noise standard deviation per RMS correction (default 1).
    rate : float
        Weight of the newest correction in the running mean square, in (0, 1] (default 0.3).
    floor : float
        Noise standard deviation per standard deviation of the updated particles (default 0.5).
    smoothing : float
        Weight of the newest step in the velocity, in (0, 1] (default 0.3).
    odometry : NoisyOdometry, optional
        The noise of frames with a control input (default: the matched noise on every frame).
    """

    gain: float = 1.0
    rate: float = 0.3
    floor: float = 0.5
    smoothing: float = 0.3
    odometry: NoisyOdometry | None = None
    _last: np.ndarray | None = field(default=None, init=False, repr=False)
    _vel: np.ndarray | None = field(default=None, init=False, repr=False)
    _inc: np.ndarray | None = field(default=None, init=False, repr=False)
    _inc_qt: np.ndarray | None = field(default=None, init=False, repr=False)  # _inc as [q, t]
    _pred: np.ndarray | None = field(default=None, init=False, repr=False)
    _ms: np.ndarray | None = field(default=None, init=False, repr=False)  # mean square correction (pos, rot)
    _spread: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False, repr=False)
    _start: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False, repr=False)

    def __post_init__(self):
        _check_positive(gain=self.gain, rate=self.rate, floor=self.floor, smoothing=self.smoothing)
        for name in ("rate", "smoothing"):
            v = getattr(self, name)
            if not 0 < v <= 1:
                raise MotionError(f"{name} = {v!r}; expected a number in (0, 1]", field=name)

    def reset(self, particles: ParticleSet | None = None) -> None:
        """Forget the velocity and the noise statistics (a new run starting from ``particles``)."""
        self._last = self._inc = self._inc_qt = self._pred = self._ms = self._vel = None
        self._spread = np.zeros(2) if particles is None else _spread(particles)
        self._start = self._spread.copy()

    @property
    def sigmas(self) -> tuple[float, float]:
        """The noise of the next prediction: per-axis position (m) and rotation (rad) standard deviations."""
        f2 = self.floor**2
        s0, s1 = self._spread.tolist()
        fp, fr = f2 * s0, f2 * s1
        if self._ms is None:
            a, b = self._start.tolist()
            return math.sqrt(max(a, fp)), math.sqrt(max(b, fr))
        g2 = self.gain**2
        m0, m1 = self._ms.tolist()
        return math.sqrt(g2 * m0 + fp), math.sqrt(g2 * m1 + fr)

    def observe(self, estimate) -> None:
        """Take the filter's estimate of the frame just processed (a :class:`~.estimates.PoseEstimate`)."""
        T = np.ascontiguousarray(estimate.T_mean, dtype=np.float64)
        cov = np.ascontiguousarray(estimate.covariance, dtype=np.float64)
        correct = self._pred is not None and getattr(estimate, "updated", True)
        step = self._last is not None
        spread, ms, vel, inc, qt = np.empty(2), np.empty(2), np.empty(6), np.empty((4, 4)), np.empty(7)
        observe_kernel(
            T, cov, self._pred if correct else T, correct, self._last if step else T, step,
            _ZERO6 if self._vel is None else self._vel, self._vel is not None,
            _ZERO2 if self._ms is None else self._ms, self._ms is not None,
            self.rate, self.smoothing, spread, ms, vel, inc, qt,
        )  # fmt: skip
        self._spread = spread
        if correct:
            self._ms = ms
        if step:
            self._vel, self._inc, self._inc_qt = vel, inc, qt
        self._last = T

    def increment(self, u: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float, float] | None:
        """The next prediction's body-frame increment ``(q (4,), t (3,))`` and noise ``(sigma_pos, sigma_rot)``.

        The increment is ``u`` where given, else the filter's velocity; records the predicted
        mean (``E_{t-1} inc``) for the next :meth:`observe`.  None where ``u`` is given and the
        :attr:`odometry` model predicts (then call its ``predict``).
        """
        if u is not None:
            inc = np.asarray(u, dtype=np.float64)
            if inc.shape != (4, 4) or not np.isfinite(inc).all():
                raise MotionError(f"control input u must be a finite (4, 4) pose, got shape {inc.shape}", field="u")
            inc = np.ascontiguousarray(pose_validate(inc, where="control input u"))
            qt = None
        elif self._inc is None:
            inc, qt = _EYE4, _IDENTITY_QT
        else:
            inc, qt = self._inc, self._inc_qt
        if self._last is not None:
            self._pred = np.empty((4, 4))
            compose_kernel(self._last, inc, self._pred)
        if u is not None and self.odometry is not None:
            return None
        if qt is None:
            qt = np.empty(7)
            pose_quat_trans_kernel(inc, qt)
        s_pos, s_rot = self.sigmas
        return qt[:4], qt[4:], s_pos, s_rot

    def predict(self, particles: ParticleSet, rng: np.random.Generator, u: np.ndarray | None = None) -> ParticleSet:
        """Children of ``particles``: the increment (``u`` if given, else the filter's velocity) plus noise."""
        plan = self.increment(u)
        if plan is None:
            return self.odometry.predict(particles, rng, u)
        q_inc, t_inc, s_pos, s_rot = plan
        K = len(particles)
        noise_pos = rng.standard_normal((K, 3))
        noise_rot = rng.standard_normal((K, 3))
        pos = np.empty((K, 3))
        q = np.empty((K, 4))
        predict_increment_kernel(
            particles.positions, particles.quaternions, t_inc, q_inc, s_pos, s_rot, noise_pos, noise_rot, pos, q
        )
        return ParticleSet(pos, q, particles.log_weights.copy())


def make_motion(name: str, *, odometry: bool = False) -> MotionModel:
    """The motion model ``name`` of :data:`MOTIONS` for a run with (``odometry``) or without a control input.

    Without odometry, ``"adaptive"`` is :class:`AdaptiveMotion` and ``"random-walk"`` the
    paper's :class:`RandomWalk`.  With odometry, ``"random-walk"`` is :class:`NoisyOdometry`
    alone and ``"adaptive"`` is :class:`AdaptiveMotion` taking :class:`NoisyOdometry`'s noise
    on the frames with a control input (sized by the motion: 10 % of the increment plus a
    2 mm / 0.002 rad floor; the corrections an adaptive model would match there are
    dominated by the estimate's own jitter, not by the odometry's error, and would widen the
    prediction needlessly) and its own velocity and matched noise on the frames the odometry
    missed.
    """
    if name not in MOTIONS:
        raise MotionError(f"motion model {name!r}; expected one of {MOTIONS}", field="motion")
    if odometry:
        return AdaptiveMotion(odometry=NoisyOdometry()) if name == "adaptive" else NoisyOdometry()
    return AdaptiveMotion() if name == "adaptive" else RandomWalk()


def odometry_increments(T_wc: np.ndarray) -> np.ndarray:
    """Control inputs ``u_t = T_{t-1}^-1 T_t`` ``(F, 4, 4)`` of a trajectory ``(F, 4, 4)`` (``u_0 = I``)."""
    T = np.asarray(T_wc, dtype=np.float64)
    u = np.empty_like(T)
    u[0] = np.eye(4)
    u[1:] = pose_compose(pose_inverse(T[:-1]), T[1:])
    return u
