"""The 6-DoF particle filter (Sec. II and IV, eq. 1-5 and 15): predict, weight, estimate, resample.

One frame (:meth:`ParticleFilter.step`):

1. predict (eq. 4a): children of every particle from the motion model (not on the first frame);
2. measure (eq. 5): the frame's non-zero depth pixels, ``pixels.per_frame`` of them drawn at random,
   back-projected once into the camera frame and moved into the world frame for each
   particle (``(K, N, 3)``, compiled);
3. weight (eq. 4b, 12, 15): the backend's log-likelihood per particle, turned into weights
   by eq. 15 (``weighting.rule="eq15"``) or by the tempered Bayesian rule (``"bayesian"``);
   a frame with no valid pixel skips this step and the filter keeps predicting;
4. estimate: weighted mean, best particle, bounds, covariance (:mod:`.estimates`), handed to
   the motion model's ``observe`` where it has one (the adaptive model's velocity and noise);
5. resample when the effective sample size falls below ``resampling.ess_fraction * K``: one of the
   four resamplers, or the KLD-adaptive count with low-variance resampling; then, with
   recovery on, replace a fraction of particles by global draws (:mod:`.recovery`);
6. hand over (global mode, ``handover.enabled``): once the set has converged to one compact
   mode on ``handover.frames`` frames in a row, the tracking motion model takes over and the settings become
   :meth:`~cimloc.localize.config.FilterConfig.tracking`'s (:meth:`ParticleFilter.hand_over`).

The settings are a :class:`~cimloc.localize.config.FilterConfig` (grouped by concern).

Default pixel count: 256 per frame (docs/measurements.md says why).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cimloc.geometry import PinholeCamera, transform_points
from cimloc.localize.backends import BackendError, CompiledBackend, LikelihoodBackend
from cimloc.localize.config import FilterConfig, FilterError
from cimloc.localize.estimates import PoseEstimate, estimate_pose
from cimloc.localize.fused_step import fused_step, fused_supported
from cimloc.localize.measure import frame_points, project_log_likelihood
from cimloc.localize.motion import AdaptiveMotion, MotionModel
from cimloc.localize.particles import ParticleSet
from cimloc.localize.recovery import InjectionMonitor
from cimloc.localize.resampling import effective_sample_size, get_resampler, kld_resample
from cimloc.localize.tempering import adaptive_temperature, roughen
from cimloc.localize.weighting import bayesian_weights, inverse_model_score_weights
from cimloc.threads import threads_for

#: Points (particles x pixels) below which eq. 5b's transform runs on one thread; from there
#: the thread count is the one measured fastest (:func:`cimloc.threads.threads_for`).
PARALLEL_POINTS = 1 << 15


@dataclass
class StepInfo:
    """Diagnostics of the last :meth:`ParticleFilter.step`."""

    n_pixels: int = 0
    resampled: bool = False
    injected: int = 0
    temperature: float | None = None
    loglik: np.ndarray | None = None
    seconds: float = 0.0
    timings_s: dict = field(default_factory=dict)
    weighted: ParticleSet | None = None  # the particles with this frame's weights, before resampling
    path: str = ""  # "fused" (one compiled projection and likelihood pass) or "general"


class ParticleFilter:
    """A 6-DoF Monte-Carlo localization filter over any likelihood backend.

    Parameters
    ----------
    backend : LikelihoodBackend
        ``log_likelihood(points_world (K, N, 3)) -> (K,)``.
    camera : PinholeCamera
        Intrinsics of the depth frames.
    motion : MotionModel
        Default :class:`~cimloc.localize.motion.AdaptiveMotion` (the documented default of
        ``--motion``); the paper's :class:`~cimloc.localize.motion.RandomWalk` is an option.
    config : FilterConfig
    rng : numpy.random.Generator or int
        Random source or seed (pixel draws, motion noise, resampling, injection).
    injector : callable ``(n, rng) -> ParticleSet``, optional
        Draws fresh particles for recovery (usually the global initializer).
    fused : bool
        With a :class:`~cimloc.localize.backends.CompiledBackend` (the CIM lookup tables),
        project and score the pixels in one compiled pass
        (:func:`~cimloc.localize.measure.project_log_likelihood`) instead of writing the
        ``(K, N, 3)`` world points and calling ``log_likelihood``; same numbers either way.
    tracking_motion : MotionModel, optional
        The motion model after the hand-over (``config.handover``); default
        :class:`~cimloc.localize.motion.AdaptiveMotion`.

    Attributes
    ----------
    handover_frame : int or None
        The frame after which the filter handed over to tracking (None: not yet).
    """

    def __init__(
        self,
        backend: LikelihoodBackend,
        camera: PinholeCamera,
        *,
        motion: MotionModel | None = None,
        config: FilterConfig | None = None,
        rng: np.random.Generator | int | None = 0,
        injector: Callable[[int, np.random.Generator], ParticleSet] | None = None,
        fused: bool = True,
        tracking_motion: MotionModel | None = None,
    ):
        if not isinstance(backend, LikelihoodBackend):
            raise FilterError(
                f"backend {backend!r} is not a LikelihoodBackend (name, eq15_log_unit, log_likelihood)",
                field="backend",
            )
        self.backend = backend
        self._fused = fused
        self._compiled_backend = fused and isinstance(backend, CompiledBackend)
        self.camera = camera
        self.motion = AdaptiveMotion() if motion is None else motion
        self.tracking_motion = tracking_motion
        self.config = config or FilterConfig()
        self._search_config = self.config
        self._search_motion = self.motion
        self.rng = np.random.default_rng(rng)
        self.injector = injector
        if self.config.recovery.enabled and injector is None:
            raise FilterError(
                "recovery needs an injector (a function drawing global particles)", field="recovery.enabled"
            )
        rec = self.config.recovery
        self.monitor = InjectionMonitor(rec.alpha_slow, rec.alpha_fast) if rec.enabled else None
        self.particles: ParticleSet | None = None
        self.t = 0
        self.info = StepInfo()
        self._buf: np.ndarray | None = None
        self.handover_frame: int | None = None
        self._initial_spread: np.ndarray | None = None
        self._converged_frames = 0

    def initialize(self, particles: ParticleSet) -> None:
        """Start from ``particles`` (see :mod:`cimloc.localize.initialization`)."""
        self.particles = particles
        self.t = 0
        self.config, self.motion = self._search_config, self._search_motion
        self.handover_frame = None
        self._initial_spread = None
        self._converged_frames = 0
        if self.config.handover.enabled:
            self._initial_spread = _spread_std(estimate_pose(particles).covariance)
        reset = getattr(self.motion, "reset", None)  # a motion model with state (AdaptiveMotion)
        if reset is not None:
            reset(particles)

    def _world_points(self, pts_cam: np.ndarray) -> np.ndarray:
        shape = (len(self.particles), pts_cam.shape[0], 3)
        if self._buf is None or self._buf.shape != shape:
            self._buf = np.empty(shape, dtype=np.float32)
        with threads_for(shape[0] * shape[1], PARALLEL_POINTS):
            return transform_points(self.particles.poses(), pts_cam, out=self._buf)

    def _log_likelihood(self, pts_cam: np.ndarray) -> tuple[np.ndarray, str]:
        """Eq. 5b and the backend's log-likelihood ``(K,)``, fused where the backend allows; with the path taken."""
        entry = self.backend.compiled_log_likelihood() if self._compiled_backend else None
        if entry is None:
            pw = self._world_points(pts_cam)
            return np.asarray(self.backend.log_likelihood(pw), dtype=np.float64), "general"
        p = self.particles
        loglik, nonfinite = project_log_likelihood(p.quaternions, p.positions, pts_cam, *entry)
        if nonfinite:
            raise BackendError(f"points contain {nonfinite} points with non-finite coordinates", field="points")
        return loglik, "fused"

    def weigh(self, loglik: np.ndarray, n_pixels: int) -> None:
        """Eq. 4b: multiply the weights by this frame's likelihood (eq. 15 or Bayesian)."""
        p = self.particles
        cfg = self.config.weighting
        if cfg.rule == "eq15":
            w = inverse_model_score_weights(loglik, n_pixels, self.backend.eq15_log_unit)
            with np.errstate(divide="ignore"):
                lw = p.log_weights + np.log(w)
        else:
            T = cfg.temperature(n_pixels)
            if cfg.min_ess_fraction is not None:
                T = adaptive_temperature(loglik, p.log_weights, T, cfg.min_ess_fraction)
            self.info.temperature = T
            w = bayesian_weights(loglik, T, log_prior=p.log_weights)
            with np.errstate(divide="ignore"):
                lw = np.log(w)
        if not np.isfinite(lw).any():  # every particle impossible: keep the prior
            lw = p.log_weights
        self.particles = ParticleSet(p.positions, p.quaternions, lw)

    def resample(self) -> bool:
        """Resample if the ESS is low (or always with KLD); returns whether it did."""
        kld = self.config.kld
        rs = self.config.resampling
        p = self.particles
        w = p.weights
        K = len(p)
        if not kld.enabled and effective_sample_size(w) >= rs.ess_fraction * K and rs.ess_fraction < 1:
            return False
        if kld.enabled:
            idx = kld_resample(
                w,
                p.states(),
                self.rng,
                bin_size=kld.bins,
                epsilon=kld.epsilon,
                delta=kld.delta,
                n_min=kld.n_min,
                n_max=kld.n_max,
            )
        else:
            idx = get_resampler(rs.method)(w, self.rng)
        self.particles = roughen(p.take(idx), rs.roughening, self.rng)
        return True

    def inject(self, fraction: float) -> int:
        """Replace ``round(fraction * K)`` random particles by fresh draws of the injector."""
        K = len(self.particles)
        n = int(round(fraction * K))
        if n <= 0 or self.injector is None:
            return 0
        fresh = self.injector(n, self.rng)
        slots = self.rng.choice(K, size=n, replace=False)
        pos = self.particles.positions.copy()
        q = self.particles.quaternions.copy()
        pos[slots] = fresh.positions
        q[slots] = fresh.quaternions
        self.particles = ParticleSet.uniform(pos, q)
        return n

    def converged(self, est: PoseEstimate) -> bool:
        """Whether ``est``'s set is one compact mode: position and rotation spread (standard
        deviation per axis) both below ``handover.spread_fraction`` of the initial set's."""
        if self._initial_spread is None or not est.updated:
            return False
        return bool(np.all(_spread_std(est.covariance) < self.config.handover.spread_fraction * self._initial_spread))

    def hand_over(self) -> None:
        """Switch from search to tracking: the tracking motion model, started from the current
        set and its estimate, and :meth:`FilterConfig.tracking`'s settings."""
        self.config = self.config.tracking()
        self.motion = AdaptiveMotion() if self.tracking_motion is None else self.tracking_motion
        reset = getattr(self.motion, "reset", None)
        if reset is not None:
            reset(self.particles)
        observe = getattr(self.motion, "observe", None)
        if observe is not None:
            observe(estimate_pose(self.particles))
        self.handover_frame = self.t - 1

    def step(self, depth_m: np.ndarray | None, u: np.ndarray | None = None) -> PoseEstimate:
        """Process one depth frame (``None`` or all zeros: predict only); return the estimate."""
        if self.particles is None:
            raise FilterError("initialize() the filter with a particle set before step()", field="particles")
        est = None
        if self._fused and fused_supported(self):
            est = fused_step(self, depth_m, u)
        if est is None:
            est = self._step(depth_m, u)
        if self.handover_frame is None:  # a compact set on ``handover.frames`` frames in a row
            self._converged_frames = self._converged_frames + 1 if self.converged(est) else 0
            if self._converged_frames >= self.config.handover.frames:
                self.hand_over()
        return est

    def _step(self, depth_m: np.ndarray | None, u: np.ndarray | None) -> PoseEstimate:
        """The general (piece-by-piece) step."""
        t0 = time.perf_counter()
        timings = {}
        if self.t > 0:
            self.particles = self.motion.predict(self.particles, self.rng, u)
        n_pix = self.config.pixels.for_particles(len(self.particles))
        pts_cam = frame_points(depth_m, self.camera, n_pix, self.rng)
        t1 = time.perf_counter()
        timings["predict_measure"] = t1 - t0
        info = StepInfo()
        self.info = info
        updated = pts_cam is not None
        if updated:
            loglik, info.path = self._log_likelihood(pts_cam)
            t3 = time.perf_counter()
            timings["project_likelihood"] = t3 - t1
            fraction = 0.0
            if self.monitor is not None:
                fraction = self.monitor.update(loglik, pts_cam.shape[0], self.particles.log_weights)
            self.weigh(loglik, pts_cam.shape[0])
            timings["weigh"] = time.perf_counter() - t3
            info.n_pixels = pts_cam.shape[0]
            info.loglik = loglik
        t_w = time.perf_counter()
        est = estimate_pose(self.particles, updated=updated)
        info.weighted = self.particles
        observe = getattr(self.motion, "observe", None)  # the motion model learns from the estimate
        if observe is not None:
            observe(est)
        t4 = time.perf_counter()
        timings["estimate"] = t4 - t_w
        if updated:
            info.resampled = self.resample()
            if info.resampled and self.monitor is not None:
                info.injected = self.inject(fraction)
        timings["resample"] = time.perf_counter() - t4
        self.t += 1
        info.seconds = time.perf_counter() - t0
        info.timings_s = timings
        self.info = info
        return est


def _spread_std(covariance: np.ndarray) -> np.ndarray:
    """Per-axis standard deviation of position (m) and rotation (rad) of a pose covariance ``(6, 6)``."""
    cov = np.asarray(covariance, dtype=np.float64)
    return np.sqrt(np.maximum([np.trace(cov[:3, :3]) / 3.0, np.trace(cov[3:, 3:]) / 3.0], 0.0))
