"""The filter's step in a few compiled calls, with the numbers of the step written piece by piece.

:meth:`cimloc.localize.filter.ParticleFilter.step` runs predict, measure, weigh, estimate and
resample as separate functions, each building its own :class:`~cimloc.localize.particles.ParticleSet`
(normalizing the quaternions, checking the states, normalizing the log-weights).  At the
paper's workload (100 particles x 185 pixels) that glue costs more than the arithmetic.
:func:`fused_step` runs the same step as a handful of compiled kernels:

- predict (the random walk: :func:`predict_kernel`), or the motion model's own ``predict``;
- measure: the valid-pixel counts, then the pixel selection, back-projection, projection and
  the backend's compiled likelihood in one pass when the work is small enough for one thread
  (:func:`~cimloc.localize.measure.measure_log_likelihood`), else
  :func:`~cimloc.localize.measure.project_log_likelihood`;
- weigh (Bayesian, fixed temperature: :func:`bayes_shift_kernel`), or the weighting's own
  functions (eq. 15, adaptive tempering);
- estimate and systematic resampling in one kernel (:func:`estimate_resample_kernel`), or
  estimate then the configured resampler, KLD and roughening.

The numbers are those of the piece-by-piece step, bit for bit (tested): the same arithmetic
in the same order, NumPy's pairwise summation where the step sums with NumPy
(:func:`pairwise_sum`), and the transcendental functions (``exp``, ``log``, the quaternion
mean's ``eigh``) still called in NumPy between the kernels, once per array: numba's ``exp``
and ``log`` differ from NumPy's vectorized ones in the last bit for some inputs, which would
move every trajectory.  The random draws are NumPy's, in the same order.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from cimloc.localize.estimates import (
    PoseEstimate,
    _pose_kernel,
    _tangent_kernel,
    _weighted_quantile_kernel,
)
from cimloc.localize.measure import (
    PARALLEL_POINTS,
    frame_points,
    measure_log_likelihood,
    project_log_likelihood,
    valid_pixel_offsets,
)
from cimloc.localize.motion import RandomWalk
from cimloc.localize.particles import ParticleSet, logsumexp, normalize_quats_kernel, rotate_body_kernel

_QUANTILES = np.array([0.025, 0.975])


@njit(cache=True, inline="always")
def _pairwise_block(a, lo, n):  # pragma: no cover - compiled
    """NumPy's sum of at most 128 entries: in order below 8, else over 8 accumulators."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        b = lo + i
        r0 += a[b]
        r1 += a[b + 1]
        r2 += a[b + 2]
        r3 += a[b + 3]
        r4 += a[b + 4]
        r5 += a[b + 5]
        r6 += a[b + 6]
        r7 += a[b + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def pairwise_sum(a):  # pragma: no cover - compiled
    """``np.sum(a)`` of a contiguous float64 vector, bit for bit: NumPy's pairwise summation
    (blocks of at most 128 summed over 8 accumulators, larger ranges split in two at a
    multiple of 8 and the halves' sums added), from 0.

    The recursion is unrolled onto a stack (numba's disk cache does not keep recursive
    functions).
    """
    n = a.shape[0]
    if n <= 128:
        return 0.0 + _pairwise_block(a, 0, n)
    lo_s = np.empty(64, dtype=np.int64)
    n_s = np.empty(64, dtype=np.int64)
    st_s = np.empty(64, dtype=np.int64)
    vals = np.empty(64)
    top = 0
    nv = 0
    lo_s[0], n_s[0], st_s[0] = 0, n, 0
    while top >= 0:
        lo, m, st = lo_s[top], n_s[top], st_s[top]
        if m <= 128:
            vals[nv] = _pairwise_block(a, lo, m)
            nv += 1
            top -= 1
            continue
        m2 = m // 2
        m2 -= m2 % 8
        if st == 0:
            st_s[top] = 1
            top += 1
            lo_s[top], n_s[top], st_s[top] = lo, m2, 0
        elif st == 1:
            st_s[top] = 2
            top += 1
            lo_s[top], n_s[top], st_s[top] = lo + m2, m - m2, 0
        else:
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
            top -= 1
    return 0.0 + vals[0]


@njit(cache=True)
def predict_kernel(pos, quats, d_pos, d_rot, out_pos, out_q):  # pragma: no cover - compiled
    """The random walk's children as ``ParticleSet.perturbed`` builds them: ``pos + d_pos`` and
    the normalized ``q exp(d_rot)``; False when a position is not finite or a quaternion
    cannot be normalized (the caller then lets ``ParticleSet`` raise its error)."""
    rotate_body_kernel(quats, d_rot, out_q)
    ok = True
    for k in range(pos.shape[0]):
        for a in range(3):
            v = pos[k, a] + d_pos[k, a]
            out_pos[k, a] = v
            ok &= np.isfinite(v)
    return normalize_quats_kernel(out_q, out_q) and ok


@njit(cache=True)
def bayes_shift_kernel(loglik, log_prior, temperature, out):  # pragma: no cover - compiled
    """``loglik / T + log_prior`` minus its maximum into ``out`` (the exponent of
    :func:`~cimloc.localize.weighting.bayesian_weights`); returns the maximum, NaN when a
    log-likelihood is NaN or ``+inf`` (the caller then takes the checked NumPy path)."""
    m = -np.inf
    for k in range(loglik.shape[0]):
        v = loglik[k]
        if np.isnan(v) or v == np.inf:
            return np.nan
        x = v / temperature + log_prior[k]
        out[k] = x
        if x > m:
            m = x
    if np.isfinite(m):
        for k in range(out.shape[0]):
            out[k] -= m
    return m


@njit(cache=True)
def normalize_kernel(e, q, out_w, out_q):  # pragma: no cover - compiled
    """``e / np.sum(e)`` into ``out_w`` and the quaternions normalized again into ``out_q``
    (what constructing the weighted set does); False when one cannot be normalized."""
    s = pairwise_sum(e)
    for k in range(e.shape[0]):
        out_w[k] = e[k] / s
    return normalize_quats_kernel(q, out_q)


@njit(cache=True)
def estimate_kernel(pos, quats, log_w, w, mean_vec, out):  # pragma: no cover - compiled
    """Everything of :func:`~cimloc.localize.estimates.estimate_pose` after the quaternion mean's
    eigenvector ``mean_vec`` and the ESS of the resampling test, in the same kernels.

    ``out`` receives ``[T_mean (16), T_best (16), lower (6), upper (6), covariance (36), ess,
    resampling's ess]``.
    """
    K = pos.shape[0]
    qm = np.empty((1, 4))
    qv = np.empty((1, 4))
    qv[0, :] = mean_vec
    normalize_quats_kernel(qv, qm)
    p_mean = np.empty(3)
    cov = np.empty((6, 6))
    states = np.empty((K, 6))
    _tangent_kernel(pos, quats, w, qm[0], p_mean, cov, states)
    out[0:16] = _pose_kernel(qm[0], p_mean).ravel()
    best = np.argmax(log_w)
    out[16:32] = _pose_kernel(quats[best], pos[best]).ravel()
    q = np.empty((2, 6))
    _weighted_quantile_kernel(states, w, _QUANTILES, q)
    out[32:38] = q[0]
    out[38:44] = q[1]
    out[44:80] = cov.ravel()
    out[80] = 1.0 / pairwise_sum(w * w)
    w2 = w / pairwise_sum(w)
    out[81] = 1.0 / pairwise_sum(w2 * w2)


@njit(cache=True)
def systematic_take_kernel(w, u, pos, quats, log_k, out_pos, out_q, out_lw):  # pragma: no cover - compiled
    """Systematic resampling with offset ``u`` as :func:`~cimloc.localize.resampling.systematic`
    (``w / np.sum(w)``, ``cumsum``, pointers ``(u + i) / K``, ``searchsorted`` right), then
    ``ParticleSet.take``: the parents' states, quaternions normalized again, uniform
    log-weights ``-log K`` less their log-sum-exp (``log_k``: NumPy's ``log K``)."""
    K = w.shape[0]
    s = pairwise_sum(w)
    cdf = np.empty(K)
    c = 0.0
    for k in range(K):
        c += w[k] / s
        cdf[k] = c
    cdf[K - 1] = 1.0
    for i in range(K):
        j = np.searchsorted(cdf, (u + np.float64(i)) / K, side="right")
        for a in range(3):
            out_pos[i, a] = pos[j, a]
        for a in range(4):
            out_q[i, a] = quats[j, a]
    ok = normalize_quats_kernel(out_q, out_q)
    c0 = -log_k
    lse = c0 + log_k  # logsumexp of K equal entries: max + log(K * exp(0))
    for i in range(K):
        out_lw[i] = c0 - lse
    return ok


def _trusted_set(pos: np.ndarray, q: np.ndarray, lw: np.ndarray) -> ParticleSet:
    """A :class:`ParticleSet` of arrays the kernels have already normalized and checked."""
    p = object.__new__(ParticleSet)
    p.positions, p.quaternions, p.log_weights = pos, q, lw
    return p


def fused_supported(pf) -> bool:
    """Whether :func:`fused_step` covers the filter's settings (all but recovery's injection)."""
    return not pf.config.recovery.enabled


def _predict(pf, p: ParticleSet, u) -> ParticleSet:
    if type(pf.motion) is not RandomWalk:
        return pf.motion.predict(p, pf.rng, u)
    K = len(p)
    d_pos = pf.rng.normal(0.0, pf.motion.sigma_pos_m, (K, 3))
    d_rot = pf.rng.normal(0.0, pf.motion.sigma_rot_rad, (K, 3))
    out_pos = np.empty((K, 3))
    out_q = np.empty((K, 4))
    if not predict_kernel(p.positions, p.quaternions, d_pos, d_rot, out_pos, out_q):
        return p.perturbed(d_pos, d_rot)  # raises the error of the bad particle
    return _trusted_set(out_pos, out_q, p.log_weights - logsumexp(p.log_weights))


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
            with np.errstate(divide="ignore"):
                lw = np.log(e / np.sum(e))
            lw = lw - logsumexp(lw)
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
    from cimloc.localize.tempering import roughen

    pf.particles = roughen(_trusted_set(out_pos, out_q, out_lw), rs.roughening, pf.rng)
    return True
