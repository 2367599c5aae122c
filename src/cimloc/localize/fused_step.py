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
- estimate (``estimate_kernel``, after NumPy's quaternion-mean eigenvector, ``mean_quat_kernel``
  and the rotations' ``arctan2`` in NumPy, ``tangent_inputs``) and the systematic draw with
  its ``take`` (``systematic_take_kernel``), or the filter's own ``resample`` (the other
  resamplers, KLD), then roughening.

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

import math
import time

import numpy as np

from cimloc.geometry.rotations import quat_normalize
from cimloc.localize.estimates import PoseEstimate, tangent_inputs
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
    mean_quat_kernel,
    normalize_kernel,
    outer_kernel,
    predict_kernel,
    shift_max_kernel,
    systematic_take_kernel,
    weights_kernel,
)
from cimloc.localize.tempering import roughen

try:  # np.linalg.eigh's LAPACK call without its wrapper's checks (half its 5 us); same numbers
    from numpy.linalg._umath_linalg import eigh_lo as _eigh_lo
except ImportError:  # pragma: no cover - another NumPy layout
    _eigh_lo = None


def _logsumexp(x: np.ndarray) -> float:
    """:func:`~cimloc.localize.particles.logsumexp` with the ufuncs' own reductions
    (``np.max`` and ``np.sum`` are ``maximum.reduce`` and ``add.reduce`` behind a wrapper
    that costs more than the reduction of 100 entries): the same operations, the same number."""
    m = np.maximum.reduce(x)
    if not np.isfinite(m):
        return float(m)
    return float(m + np.log(np.add.reduce(np.exp(x - m))))


_LOG_K: dict[int, float] = {}


def _log_k(K: int) -> float:
    """NumPy's ``log K`` (the log-sum-exp of K equal log-weights less their value), kept per K."""
    v = _LOG_K.get(K)
    if v is None:
        v = _LOG_K[K] = float(np.log(np.add.reduce(np.exp(np.zeros(K)))))
    return v


def _eigvecs(M: np.ndarray) -> np.ndarray:
    """The eigenvectors of ``np.linalg.eigh(M)`` (a symmetric 4x4), by its gufunc where NumPy has it."""
    if _eigh_lo is None:  # pragma: no cover - another NumPy layout
        return np.linalg.eigh(M)[1]
    return _eigh_lo(M, signature="d->dd")[1]


def _normalized(p: ParticleSet, uniform: bool, out_lw: np.ndarray) -> np.ndarray:
    """The predicted set's log-weights, normalized: by the kernel where they were uniform."""
    return out_lw if uniform else p.log_weights - _logsumexp(p.log_weights)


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
    out_lw = np.empty(K)
    ok, uniform = predict_kernel(
        p.positions, p.quaternions, d_pos, d_rot, out_pos, out_q, p.log_weights, _log_k(K), out_lw
    )
    if not ok:
        return p.perturbed(d_pos, d_rot)  # raises the error of the bad particle
    return _trusted_set(out_pos, out_q, _normalized(p, uniform, out_lw))


def _predict_adaptive(pf, p: ParticleSet, u) -> ParticleSet:
    """``AdaptiveMotion.predict`` with the children checked and normalized in its kernel's call."""
    plan = pf.motion.increment(u)
    if plan is None:
        return pf.motion.odometry.predict(p, pf.rng, u)
    q_inc, t_inc, s_pos, s_rot = plan
    K = len(p)
    noise = pf.rng.standard_normal((2, K, 3))  # the position draws, then the rotation draws: one call
    out_pos = np.empty((K, 3))
    out_q = np.empty((K, 4))
    out_lw = np.empty(K)
    ok, uniform = adaptive_predict_kernel(
        p.positions, p.quaternions, t_inc, q_inc, s_pos, s_rot, noise, out_pos, out_q, p.log_weights, _log_k(K), out_lw
    )
    if not ok:
        return ParticleSet(out_pos, out_q, p.log_weights.copy())  # raises the error of the bad particle
    return _trusted_set(out_pos, out_q, _normalized(p, uniform, out_lw))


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


def _weigh(pf, p: ParticleSet, ll: np.ndarray, n_pixels: int) -> tuple[np.ndarray, ...]:
    """``ParticleFilter.weigh``: the weighted set's quaternions and normalized log-weights, its
    weights and the quaternion mean's matrix of the two (:func:`~.step_kernels.outer_kernel`).

    The Bayesian rule at a fixed temperature: the reductions and divisions in kernels, the
    ``exp`` and ``log`` in NumPy between them (``_logsumexp``'s steps, one by one)."""
    cfg = pf.config.weighting
    K = ll.shape[0]
    M = np.empty((4, 4))
    if cfg.rule == "bayesian" and cfg.min_ess_fraction is None:
        T = cfg.temperature(n_pixels)
        buf = np.empty(K)
        m = bayes_shift_kernel(ll, p.log_weights, T, buf)
        if math.isfinite(m):
            pf.info.temperature = T
            e = np.exp(buf)
            w = np.empty(K)
            if weights_kernel(e, w) > 0.0:
                lw = np.log(w)
            else:  # weights that underflow to 0: log 0 = -inf without the warning
                with np.errstate(divide="ignore"):
                    lw = np.log(w)
            m = shift_max_kernel(lw, buf)
            lse = m if not math.isfinite(m) else m + np.log(np.add.reduce(np.exp(buf)))
            lw = lw - lse
            e = np.exp(lw)
            q = np.empty((K, 4))
            if normalize_kernel(e, p.quaternions, w, q, M):
                return q, lw, w, M
    pf.particles = p
    pf.weigh(ll, n_pixels)  # eq. 15, adaptive tempering, the corner cases and their errors
    q, lw = pf.particles.quaternions, pf.particles.log_weights
    e = np.exp(lw)
    w = e / e.sum()
    outer_kernel(w, q, M)
    return q, lw, w, M


def _estimate(out: np.ndarray, K: int, updated: bool) -> PoseEstimate:
    """The :class:`PoseEstimate` of :func:`~.step_kernels.estimate_kernel`'s ``out``, its fields
    set directly (the frozen dataclass's ``__init__`` costs 2 us, for eight assignments)."""
    est = object.__new__(PoseEstimate)
    est.__dict__.update(
        T_mean=out[0:16].reshape(4, 4),
        T_best=out[16:32].reshape(4, 4),
        lower=out[32:38],
        upper=out[38:44],
        covariance=out[44:80].reshape(6, 6),
        ess=float(out[80]),
        n_particles=K,
        updated=updated,
    )
    return est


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
        q_w, lw, w, M = _weigh(pf, p, ll, pts.shape[0])
        timings["weigh"] = time.perf_counter() - t2
    else:
        q_w, lw = p.quaternions, p.log_weights
        e = np.exp(lw)
        w = e / e.sum()
        M = np.empty((4, 4))
        outer_kernel(w, q_w, M)
    t_w = time.perf_counter()
    weighted = _trusted_set(p.positions, q_w, lw)
    out = np.empty(82)
    qm = np.empty(4)
    if not mean_quat_kernel(_eigvecs(M), qm):
        vecs = np.linalg.eigh(M)[1]  # raises where LAPACK failed
        if not mean_quat_kernel(vecs, qm):
            quat_normalize(vecs[:, -1])  # raises the general path's error
    estimate_kernel(p.positions, q_w, lw, w, qm, *tangent_inputs(q_w, qm), out)
    est = _estimate(out, K, updated)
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
    if not systematic_take_kernel(w, u, p.positions, p.quaternions, _log_k(K), out_pos, out_q, out_lw):
        raise AssertionError("resampled quaternions of a normalized set failed to normalize")
    pf.particles = roughen(_trusted_set(out_pos, out_q, out_lw), rs.roughening, pf.rng)
    return True
