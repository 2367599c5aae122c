"""The filter's step in a few compiled calls, with the numbers of the step written piece by piece.

:meth:`cimloc.localize.filter.ParticleFilter.step` runs predict, measure, weigh, estimate and
resample as separate functions, each building its own :class:`~cimloc.localize.particles.ParticleSet`
(normalizing the quaternions, checking the states, normalizing the log-weights).  At the
paper's workload (100 particles x 185 pixels) that glue costs more than the arithmetic.
:func:`fused_step` runs the same step as a handful of compiled kernels
(:mod:`cimloc.localize.step_kernels`):

- predict (the random walk: ``predict_kernel``; the default adaptive model: its compiled
  increment, :meth:`~cimloc.localize.motion.AdaptiveMotion.increment`, and
  ``adaptive_predict_kernel``), or the motion model's own ``predict``;
- measure: the valid-pixel counts, then the pixel selection, back-projection, projection and
  the backend's compiled likelihood in one pass when the work is small enough for one thread
  (:func:`~cimloc.localize.measure.measure_log_likelihood`), else
  :func:`~cimloc.localize.measure.project_log_likelihood`;
- weigh (Bayesian, fixed temperature: ``bayes_shift_kernel`` and ``normalize_kernel``), or
  the filter's own ``weigh`` (eq. 15, adaptive tempering);
- estimate (``estimate_kernel``, after NumPy's quaternion-mean eigenvector) and the
  systematic draw with its ``take`` (``systematic_take_kernel``), or the filter's own
  ``resample`` (the other resamplers, KLD), then roughening.

The numbers are those of the piece-by-piece step with the same likelihood pass, bit for
bit (tested; for the CIM backend the general path's world points can differ in the last
bit, see :mod:`cimloc.localize.measure`): the same arithmetic in the same order, NumPy's
pairwise summation where the step sums with NumPy (``pairwise_sum``), and the
transcendental functions (``exp``, ``log``, the quaternion mean's ``eigh``) still called in
NumPy between the kernels, once per array: numba's ``exp`` and ``log`` differ from NumPy's
vectorized ones in the last bit for some inputs, which would move every trajectory.  The
random draws are NumPy's, in the same order.
"""

from __future__ import annotations

import time

import numpy as np

from cimloc.localize.estimates import PoseEstimate
from cimloc.localize.measure import (
    PARALLEL_POINTS,
    frame_points,
    measure_log_likelihood,
    project_log_likelihood,
    valid_pixel_offsets,
)
from cimloc.localize.motion import AdaptiveMotion, RandomWalk
from cimloc.localize.particles import ParticleSet
from cimloc.localize.step_kernels import (
    adaptive_predict_kernel,
    bayes_shift_kernel,
    estimate_kernel,
    normalize_kernel,
    predict_kernel,
    systematic_take_kernel,
)
from cimloc.localize.tempering import roughen


def _logsumexp(x: np.ndarray) -> float:
    """:func:`~cimloc.localize.particles.logsumexp` with the ufuncs' own reductions
    (``np.max`` and ``np.sum`` are ``maximum.reduce`` and ``add.reduce`` behind a wrapper
    that costs more than the reduction of 100 entries): the same operations, the same number."""
    m = np.maximum.reduce(x)
    if not np.isfinite(m):
        return float(m)
    return float(m + np.log(np.add.reduce(np.exp(x - m))))


def _trusted_set(pos: np.ndarray, q: np.ndarray, lw: np.ndarray) -> ParticleSet:
    """A :class:`ParticleSet` of arrays the kernels have already normalized and checked."""
    p = object.__new__(ParticleSet)
    p.positions, p.quaternions, p.log_weights = pos, q, lw
    return p


def fused_supported(pf) -> bool:
    """Whether :func:`fused_step` covers the filter's settings (all but recovery's injection)."""
    return not pf.config.recovery.enabled


def _predict(pf, p: ParticleSet, u) -> ParticleSet:
    if type(pf.motion) is AdaptiveMotion:
        return _predict_adaptive(pf, p, u)
    if type(pf.motion) is not RandomWalk:
        return pf.motion.predict(p, pf.rng, u)
    K = len(p)
    d_pos = pf.rng.normal(0.0, pf.motion.sigma_pos_m, (K, 3))
    d_rot = pf.rng.normal(0.0, pf.motion.sigma_rot_rad, (K, 3))
    out_pos = np.empty((K, 3))
    out_q = np.empty((K, 4))
    if not predict_kernel(p.positions, p.quaternions, d_pos, d_rot, out_pos, out_q):
        return p.perturbed(d_pos, d_rot)  # raises the error of the bad particle
    return _trusted_set(out_pos, out_q, p.log_weights - _logsumexp(p.log_weights))


def _predict_adaptive(pf, p: ParticleSet, u) -> ParticleSet:
    """``AdaptiveMotion.predict`` with the children checked and normalized in its kernel's call."""
    plan = pf.motion.increment(u)
    if plan is None:
        return pf.motion.odometry.predict(p, pf.rng, u)
    q_inc, t_inc, s_pos, s_rot = plan
    K = len(p)
    noise_pos = pf.rng.standard_normal((K, 3))
    noise_rot = pf.rng.standard_normal((K, 3))
    out_pos = np.empty((K, 3))
    out_q = np.empty((K, 4))
    if not adaptive_predict_kernel(
        p.positions, p.quaternions, t_inc, q_inc, s_pos, s_rot, noise_pos, noise_rot, out_pos, out_q
    ):
        return ParticleSet(out_pos, out_q, p.log_weights.copy())  # raises the error of the bad particle
    return _trusted_set(out_pos, out_q, p.log_weights - _logsumexp(p.log_weights))


def _measure(pf, p: ParticleSet, depth_m, entry):
    """``(pts_cam, loglik)``, or ``(None, None)`` for a frame without a valid pixel."""
    n_pix = pf.config.pixels.for_particles(len(p))
    depth = None if depth_m is None else np.asarray(depth_m)
    K = len(p)
    if (
        entry is None
        or depth is None
        or depth.dtype not in (np.float32, np.float64)
        or depth.shape != pf.camera.shape
        or K * n_pix >= PARALLEL_POINTS
    ):
        pts = frame_points(depth, pf.camera, n_pix, pf.rng)
        if pts is None:
            return None, None
        if entry is None:
            return pts, pf._log_likelihood(pts)[0]
        ll, bad = project_log_likelihood(p.quaternions, p.positions, pts, *entry)
        return pts, _checked(ll, bad)
    flat, offsets = valid_pixel_offsets(depth)
    n_valid = int(offsets[-1])
    if n_valid == 0:
        return None, None
    r = pf.rng.integers(0, n_valid, n_pix)
    pts, ll, bad = measure_log_likelihood(
        flat, offsets, r, pf.camera, depth.shape[1], p.quaternions, p.positions, *entry
    )
    return pts, _checked(ll, bad)


def _checked(ll: np.ndarray, nonfinite: int) -> np.ndarray:
    if nonfinite:
        from cimloc.localize.backends import BackendError

        raise BackendError(f"points contain {nonfinite} points with non-finite coordinates", field="points")
    return ll


def _weigh(pf, p: ParticleSet, ll: np.ndarray, n_pixels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``ParticleFilter.weigh``: the weighted set's quaternions and normalized log-weights, and its weights."""
    cfg = pf.config.weighting
    K = ll.shape[0]
    if cfg.rule == "bayesian" and cfg.min_ess_fraction is None:
        T = cfg.temperature(n_pixels)
        shifted = np.empty(K)
        m = bayes_shift_kernel(ll, p.log_weights, T, shifted)
        if np.isfinite(m):
            pf.info.temperature = T
            e = np.exp(shifted)
            w = e / np.add.reduce(e)
            if np.minimum.reduce(w) > 0.0:
                lw = np.log(w)
            else:  # weights that underflow to 0: log 0 = -inf without the warning
                with np.errstate(divide="ignore"):
                    lw = np.log(w)
            lw = lw - _logsumexp(lw)
            e = np.exp(lw)
            w = np.empty(K)
            q = np.empty((K, 4))
            if normalize_kernel(e, p.quaternions, w, q):
                return q, lw, w
    pf.particles = p
    pf.weigh(ll, n_pixels)  # eq. 15, adaptive tempering, the corner cases and their errors
    q, lw = pf.particles.quaternions, pf.particles.log_weights
    e = np.exp(lw)
    return q, lw, e / e.sum()


def fused_step(pf, depth_m, u=None) -> PoseEstimate | None:
    """One :meth:`~cimloc.localize.filter.ParticleFilter.step` of ``pf`` with its pieces compiled;
    ``None`` (nothing done) where the step must go the general way: the first frame, whose
    likelihood records the chip's activity."""
    entry = pf.backend.compiled_log_likelihood() if pf._compiled_backend else None
    if pf._compiled_backend and entry is None:
        return None
    t0 = time.perf_counter()
    timings = {}
    p = pf.particles
    if pf.t > 0:
        p = _predict(pf, p, u)
        pf.particles = p
    info = type(pf.info)()  # a fresh StepInfo (the filter's own record)
    pf.info = info
    t1 = time.perf_counter()
    timings["predict"] = t1 - t0
    pts, ll = _measure(pf, p, depth_m, entry)
    t2 = time.perf_counter()
    timings["measure_likelihood"] = t2 - t1
    updated = pts is not None
    K = len(p)
    if updated:
        info.path = "fused" if entry is not None else "general"
        info.n_pixels = pts.shape[0]
        info.loglik = ll
        q_w, lw, w = _weigh(pf, p, ll, pts.shape[0])
        timings["weigh"] = time.perf_counter() - t2
    else:
        q_w, lw = p.quaternions, p.log_weights
        e = np.exp(lw)
        w = e / e.sum()
    t_w = time.perf_counter()
    weighted = _trusted_set(p.positions, q_w, lw)
    vec = np.linalg.eigh(np.einsum("k,ki,kj->ij", w, q_w, q_w))[1][:, -1]
    out = np.empty(82)
    estimate_kernel(p.positions, q_w, lw, w, np.ascontiguousarray(vec), out)
    est = PoseEstimate(
        T_mean=out[0:16].reshape(4, 4),
        T_best=out[16:32].reshape(4, 4),
        lower=out[32:38],
        upper=out[38:44],
        covariance=out[44:80].reshape(6, 6),
        ess=float(out[80]),
        n_particles=K,
        updated=updated,
    )
    info.weighted = weighted
    pf.particles = weighted
    observe = getattr(pf.motion, "observe", None)
    if observe is not None:
        observe(est)
    t4 = time.perf_counter()
    timings["estimate"] = t4 - t_w
    if updated:
        info.resampled = _resample(pf, weighted, w, float(out[81]))
    timings["resample"] = time.perf_counter() - t4
    pf.t += 1
    info.seconds = time.perf_counter() - t0
    info.timings_s = timings
    return est


def _resample(pf, p: ParticleSet, w: np.ndarray, ess: float) -> bool:
    """``ParticleFilter.resample`` with the systematic draw and ``take`` compiled."""
    kld = pf.config.kld
    rs = pf.config.resampling
    K = len(p)
    if kld.enabled or rs.method != "systematic":
        return pf.resample()
    if ess >= rs.ess_fraction * K and rs.ess_fraction < 1:
        return False
    out_pos = np.empty((K, 3))
    out_q = np.empty((K, 4))
    out_lw = np.empty(K)
    u = pf.rng.random()
    if not systematic_take_kernel(w, u, p.positions, p.quaternions, np.log(K), out_pos, out_q, out_lw):
        raise AssertionError("resampled quaternions of a normalized set failed to normalize")
    pf.particles = roughen(_trusted_set(out_pos, out_q, out_lw), rs.roughening, pf.rng)
    return True
