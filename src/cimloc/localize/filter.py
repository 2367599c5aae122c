"""The 6-DoF particle filter (Sec. II and IV, eq. 1-5 and 15): predict, weight, estimate, resample.

One frame (:meth:`ParticleFilter.step`):

1. predict (eq. 4a): children of every particle from the motion model (not on the first frame);
2. measure (eq. 5): the frame's non-zero depth pixels, ``n_pixels`` of them drawn at random,
   back-projected once into the camera frame and moved into the world frame for each
   particle (``(K, N, 3)``, compiled);
3. weight (eq. 4b, 12, 15): the backend's log-likelihood per particle, turned into weights
   by eq. 15 (``weighting="eq15"``) or by the tempered Bayesian rule (``"bayesian"``);
   a frame with no valid pixel skips this step and the filter keeps predicting;
4. estimate: weighted mean, best particle, bounds, covariance (:mod:`.estimates`);
5. resample when the effective sample size falls below ``ess_fraction * K``: one of the
   four resamplers, or the KLD-adaptive count with low-variance resampling; then, with
   recovery on, replace a fraction of particles by global draws (:mod:`.recovery`).

Default pixel count: 256 per frame.  Measured on the procedural scene and scene 03 (see
the report of ``benchmarks/bench_localize.py``), accuracy stops improving between 128 and
512 pixels while the cost grows linearly; the paper's chip timing implies about 185.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cimloc.errors import InputError
from cimloc.geometry import PinholeCamera, backproject, transform_points
from cimloc.localize.backends import LikelihoodBackend
from cimloc.localize.estimates import PoseEstimate, estimate_pose
from cimloc.localize.motion import MotionModel, RandomWalk
from cimloc.localize.particles import ParticleSet
from cimloc.localize.recovery import InjectionMonitor
from cimloc.localize.resampling import effective_sample_size, get_resampler, kld_resample
from cimloc.localize.tempering import adaptive_temperature, roughen
from cimloc.localize.weighting import bayesian_weights, inverse_model_score_weights
from cimloc.threads import threads_for

WEIGHTINGS = ("bayesian", "eq15")

#: Points (particles x pixels) from which eq. 5b's transform runs on all threads of an idle
#: machine, and from which it does so on a busy one (:func:`cimloc.threads.threads_for`).
#: Measured on 2 cores at 100 x 3072 points: ~0.6 ms on two threads of an idle machine,
#: ~1.1 ms on one, but 4-8 ms on two at a load average of 4-5 (joining waits for a
#: descheduled worker).
PARALLEL_POINTS = 1 << 17
BUSY_PARALLEL_POINTS = 1 << 21


class FilterError(InputError):
    """Bad filter configuration or a filter used before it was initialized."""


@dataclass(frozen=True)
class FilterConfig:
    """Hyper-parameters of :class:`ParticleFilter`.

    Parameters
    ----------
    n_pixels : int
        Depth pixels drawn per frame (default 256).
    weighting : {"bayesian", "eq15"}
        ``"bayesian"``: ``w ∝ w_prev exp(loglik / T)``; ``"eq15"``: the paper's eq. 15,
        ``w ∝ w_prev / MS``.  Default ``"bayesian"``: it localizes better (see the report).
    independent_pixels : float
        Bayesian temperature ``T = max(1, n_pixels / independent_pixels)``: the number of
        pixels whose errors are treated as independent (neighbouring depth pixels and
        model errors are strongly correlated; the untempered product is overconfident).
    resampler : str
        ``"systematic"`` (default, low variance), ``"stratified"``, ``"multinomial"``, ``"residual"``.
    ess_fraction : float
        Resample when ``ESS < ess_fraction * K``; 1.0 resamples every frame as the paper does.
    kld : bool
        Adapt the particle count with Fox's KLD bound (low-variance draws) when resampling.
    kld_epsilon, kld_delta : float
        KLD error bound and confidence.
    kld_bin_m, kld_bin_rad : float
        KLD histogram bins: metres for x, y, z and radians for roll, pitch, yaw.
    kld_n_min, kld_n_max : int
        Limits of the adaptive count.
    pixel_budget : int or None
        With a large particle count, draw only ``pixel_budget // K`` pixels (at least
        ``min_pixels``, at most ``n_pixels``): global localization starts with many
        particles and few pixels and ends with few particles and all ``n_pixels``.
    min_pixels : int
        Lower limit of the pixel count under ``pixel_budget``.
    min_ess_fraction : float or None
        Adaptive tempering (Bayesian weighting): raise the temperature above
        ``temperature(n_pixels)`` until the ESS after the update is at least this fraction
        of K (:func:`~cimloc.localize.tempering.adaptive_temperature`); None = off.
        Global localization needs it (default there 0.1).
    roughening : float
        Gordon's roughening constant ``k`` applied after each resampling (0 = off; global
        localization uses 0.2).
    recovery : bool
        Random particle injection when lost (alpha_slow / alpha_fast); needs an injector.
    alpha_slow, alpha_fast : float
        Rates of the recovery averages.
    """

    n_pixels: int = 256
    weighting: str = "bayesian"
    independent_pixels: float = 32.0
    resampler: str = "systematic"
    ess_fraction: float = 0.5
    kld: bool = False
    kld_epsilon: float = 0.05
    kld_delta: float = 0.01
    kld_bin_m: float = 0.1
    kld_bin_rad: float = np.deg2rad(10.0)
    kld_n_min: int = 100
    kld_n_max: int = 50000
    pixel_budget: int | None = None
    min_pixels: int = 32
    min_ess_fraction: float | None = None
    roughening: float = 0.0
    recovery: bool = False
    alpha_slow: float = 0.01
    alpha_fast: float = 0.3

    def __post_init__(self):
        if int(self.n_pixels) != self.n_pixels or self.n_pixels < 1:
            raise FilterError(f"n_pixels = {self.n_pixels!r}; expected a positive integer", field="n_pixels")
        if self.weighting not in WEIGHTINGS:
            raise FilterError(f"weighting = {self.weighting!r}; expected one of {WEIGHTINGS}", field="weighting")
        if not self.independent_pixels > 0:
            raise FilterError(
                f"independent_pixels = {self.independent_pixels!r}; expected > 0", field="independent_pixels"
            )
        get_resampler(self.resampler)
        if not 0 < self.ess_fraction <= 1:
            raise FilterError(f"ess_fraction = {self.ess_fraction!r}; expected in (0, 1]", field="ess_fraction")
        if self.pixel_budget is not None and self.pixel_budget < 1:
            raise FilterError(f"pixel_budget = {self.pixel_budget!r}; expected >= 1", field="pixel_budget")
        if self.min_ess_fraction is not None and not 0 < self.min_ess_fraction <= 1:
            raise FilterError(
                f"min_ess_fraction = {self.min_ess_fraction!r}; expected in (0, 1] or None", field="min_ess_fraction"
            )
        if not (np.isfinite(self.roughening) and self.roughening >= 0):
            raise FilterError(f"roughening = {self.roughening!r}; expected >= 0", field="roughening")
        if not 1 <= self.kld_n_min <= self.kld_n_max:
            raise FilterError(
                f"need 1 <= kld_n_min <= kld_n_max, got {self.kld_n_min}, {self.kld_n_max}", field="kld_n_min"
            )

    @classmethod
    def for_global(cls, n_particles: int, n_pixels: int = 256, **changes) -> FilterConfig:
        """Settings of global localization from ``n_particles`` spread over the map.

        KLD-adaptive count (at most the initial one, at least 100), a pixel budget of
        ``n_pixels // 8`` pixels per particle at the start (so the first frames cost what
        ``n_particles / 8`` fully measured particles cost, and the pixel count grows back to
        ``n_pixels`` as the set shrinks), adaptive tempering to an ESS of 10 % and
        roughening ``k = 0.2``.
        """
        kw = dict(
            n_pixels=n_pixels,
            kld=True,
            kld_n_max=int(n_particles),
            kld_n_min=min(100, int(n_particles)),
            pixel_budget=max(16, n_pixels // 8) * int(n_particles),
            min_pixels=16,
            min_ess_fraction=0.1,
            roughening=0.2,
        )
        kw.update(changes)
        return cls(**kw)

    def pixels_for(self, n_particles: int) -> int:
        """Pixels to draw this frame for ``n_particles`` particles (see ``pixel_budget``)."""
        if self.pixel_budget is None:
            return int(self.n_pixels)
        return int(
            np.clip(self.pixel_budget // max(n_particles, 1), min(self.min_pixels, self.n_pixels), self.n_pixels)
        )

    def temperature(self, n_pixels: int) -> float:
        """Bayesian temperature for ``n_pixels`` pixels: ``max(1, n_pixels / independent_pixels)``."""
        return max(1.0, n_pixels / self.independent_pixels)


def draw_pixels(depth_m: np.ndarray, n_pixels: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n_pixels`` i.i.d. uniform draws among the non-zero, finite depth pixels: rows and columns.

    Independent draws (with replacement) are what the product of per-pixel likelihoods
    of eq. 12 assumes, and they cost O(N) after the O(H W) mask instead of the O(H W)
    permutation of a draw without replacement (0.5 ms instead of 3 ms at 640x480).  An
    image without a valid pixel gives empty arrays.
    """
    flat = np.flatnonzero(np.isfinite(depth_m) & (depth_m > 0))
    if flat.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    idx = flat[rng.integers(0, flat.size, int(n_pixels))]
    return np.divmod(idx, depth_m.shape[1])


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


class ParticleFilter:
    """A 6-DoF Monte-Carlo localization filter over any likelihood backend.

    Parameters
    ----------
    backend : LikelihoodBackend
        ``log_likelihood(points_world (K, N, 3)) -> (K,)``.
    camera : PinholeCamera
        Intrinsics of the depth frames.
    motion : MotionModel
        Default :class:`~cimloc.localize.motion.RandomWalk`.
    config : FilterConfig
    rng : numpy.random.Generator or int
        Random source or seed (pixel draws, motion noise, resampling, injection).
    injector : callable ``(n, rng) -> ParticleSet``, optional
        Draws fresh particles for recovery (usually the global initializer).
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
    ):
        if not hasattr(backend, "log_likelihood"):
            raise FilterError(f"backend {backend!r} has no log_likelihood()", field="backend")
        self.backend = backend
        self.camera = camera
        self.motion = motion or RandomWalk()
        self.config = config or FilterConfig()
        self.rng = np.random.default_rng(rng)
        self.injector = injector
        if self.config.recovery and injector is None:
            raise FilterError("recovery needs an injector (a function drawing global particles)", field="recovery")
        self.monitor = (
            InjectionMonitor(self.config.alpha_slow, self.config.alpha_fast) if self.config.recovery else None
        )
        self.particles: ParticleSet | None = None
        self.t = 0
        self.info = StepInfo()
        self._buf: np.ndarray | None = None

    def initialize(self, particles: ParticleSet) -> None:
        """Start from ``particles`` (see :mod:`cimloc.localize.initialization`)."""
        self.particles = particles
        self.t = 0

    def _world_points(self, pts_cam: np.ndarray) -> np.ndarray:
        shape = (len(self.particles), pts_cam.shape[0], 3)
        if self._buf is None or self._buf.shape != shape:
            self._buf = np.empty(shape, dtype=np.float32)
        with threads_for(shape[0] * shape[1], PARALLEL_POINTS, BUSY_PARALLEL_POINTS):
            return transform_points(self.particles.poses(), pts_cam, out=self._buf)

    def weigh(self, loglik: np.ndarray, n_pixels: int) -> None:
        """Eq. 4b: multiply the weights by this frame's likelihood (eq. 15 or Bayesian)."""
        p = self.particles
        if self.config.weighting == "eq15":
            w = inverse_model_score_weights(loglik, n_pixels, self.backend.eq15_log_unit)
            with np.errstate(divide="ignore"):
                lw = p.log_weights + np.log(w)
        else:
            T = self.config.temperature(n_pixels)
            if self.config.min_ess_fraction is not None:
                T = adaptive_temperature(loglik, p.log_weights, T, self.config.min_ess_fraction)
            self.info.temperature = T
            w = bayesian_weights(loglik, T, log_prior=p.log_weights)
            with np.errstate(divide="ignore"):
                lw = np.log(w)
        if not np.isfinite(lw).any():  # every particle impossible: keep the prior
            lw = p.log_weights
        self.particles = ParticleSet(p.positions, p.quaternions, lw)

    def resample(self) -> bool:
        """Resample if the ESS is low (or always with KLD); returns whether it did."""
        cfg = self.config
        p = self.particles
        w = p.weights
        K = len(p)
        if not cfg.kld and effective_sample_size(w) >= cfg.ess_fraction * K and cfg.ess_fraction < 1:
            return False
        if cfg.kld:
            bins = np.array([cfg.kld_bin_m] * 3 + [cfg.kld_bin_rad] * 3)
            idx = kld_resample(
                w,
                p.states(),
                self.rng,
                bin_size=bins,
                epsilon=cfg.kld_epsilon,
                delta=cfg.kld_delta,
                n_min=cfg.kld_n_min,
                n_max=cfg.kld_n_max,
            )
        else:
            idx = get_resampler(cfg.resampler)(w, self.rng)
        self.particles = roughen(p.take(idx), cfg.roughening, self.rng)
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

    def step(self, depth_m: np.ndarray | None, u: np.ndarray | None = None) -> PoseEstimate:
        """Process one depth frame (``None`` or all zeros: predict only); return the estimate."""
        if self.particles is None:
            raise FilterError("initialize() the filter with a particle set before step()", field="particles")
        t0 = time.perf_counter()
        timings = {}
        if self.t > 0:
            self.particles = self.motion.predict(self.particles, self.rng, u)
        n_pix = self.config.pixels_for(len(self.particles))
        pts_cam = frame_points(depth_m, self.camera, n_pix, self.rng)
        t1 = time.perf_counter()
        timings["predict_measure"] = t1 - t0
        info = StepInfo()
        self.info = info
        updated = pts_cam is not None
        if updated:
            pw = self._world_points(pts_cam)
            t2 = time.perf_counter()
            loglik = np.asarray(self.backend.log_likelihood(pw), dtype=np.float64)
            t3 = time.perf_counter()
            timings["project"] = t2 - t1
            timings["likelihood"] = t3 - t2
            fraction = 0.0
            if self.monitor is not None:
                fraction = self.monitor.update(loglik, pts_cam.shape[0], self.particles.log_weights)
            self.weigh(loglik, pts_cam.shape[0])
            timings["weigh"] = time.perf_counter() - t3
            info.n_pixels = pts_cam.shape[0]
            info.loglik = loglik
        t_w = time.perf_counter()
        est = estimate_pose(self.particles, updated=updated)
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
