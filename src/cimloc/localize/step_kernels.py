"""The compiled kernels of the fused filter step (:mod:`cimloc.localize.fused_step`).

Each repeats the arithmetic of the piece-by-piece step it replaces in the same order, so
the results are the same bit for bit; where that step sums with NumPy, :func:`pairwise_sum`
repeats NumPy's pairwise order.  No ``exp`` or ``log`` is taken here: the driver calls
NumPy's between the kernels.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cimloc.localize.estimates import _pose_kernel, _tangent_kernel, _weighted_quantile_kernel
from cimloc.localize.motion import predict_increment_kernel
from cimloc.localize.particles import normalize_quats_kernel, rotate_body_kernel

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


@njit(cache=True, inline="always")
def _uniform_shift_nb(log_w, log_k, out_lw):  # pragma: no cover - compiled
    """``log_w - logsumexp(log_w)`` into ``out_lw`` when every entry is the same finite number
    (the set a resampling left): the log-sum-exp is then ``m + log K`` exactly (``exp(0)`` is 1
    and K ones sum to K), ``log_k`` being NumPy's ``log K``; False (nothing written) otherwise."""
    m = log_w[0]
    if not np.isfinite(m):
        return False
    for k in range(log_w.shape[0]):
        if log_w[k] != m:
            return False
    lse = m + log_k
    for k in range(log_w.shape[0]):
        out_lw[k] = log_w[k] - lse
    return True


@njit(cache=True)
def predict_kernel(pos, quats, d_pos, d_rot, out_pos, out_q, log_w, log_k, out_lw):  # pragma: no cover - compiled
    """The random walk's children as ``ParticleSet.perturbed`` builds them: ``pos + d_pos`` and
    the normalized ``q exp(d_rot)``; returns ``(ok, uniform)``: ``ok`` False when a position is
    not finite or a quaternion cannot be normalized (the caller then lets ``ParticleSet``
    raise its error), ``uniform`` when the log-weights were normalized into ``out_lw``
    (:func:`_uniform_shift_nb`; else the caller normalizes them)."""
    rotate_body_kernel(quats, d_rot, out_q)
    ok = True
    for k in range(pos.shape[0]):
        for a in range(3):
            v = pos[k, a] + d_pos[k, a]
            out_pos[k, a] = v
            ok &= np.isfinite(v)
    ok = normalize_quats_kernel(out_q, out_q) and ok
    return ok, _uniform_shift_nb(log_w, log_k, out_lw)


@njit(cache=True)
def adaptive_predict_kernel(
    pos, quats, t_inc, q_inc, sigma_pos, sigma_rot, noise, out_pos, out_q, log_w, log_k, out_lw
):  # pragma: no cover - compiled
    """The adaptive model's children (:func:`~cimloc.localize.motion.predict_increment_kernel`,
    ``noise (2, K, 3)``: the position draws, then the rotation draws) as the ``ParticleSet`` it
    returns holds them: quaternions normalized once more; returns ``(ok, uniform)`` as
    :func:`predict_kernel`."""
    predict_increment_kernel(pos, quats, t_inc, q_inc, sigma_pos, sigma_rot, noise[0], noise[1], out_pos, out_q)
    ok = True
    for k in range(out_pos.shape[0]):
        for a in range(3):
            ok &= np.isfinite(out_pos[k, a])
    ok = normalize_quats_kernel(out_q, out_q) and ok
    return ok, _uniform_shift_nb(log_w, log_k, out_lw)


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


@njit(cache=True, inline="always")
def _outer_nb(w, q, out_m):  # pragma: no cover - compiled
    """``out_m (4, 4) = np.einsum("k,ki,kj->ij", w, q, q)`` bit for bit: NumPy's loop sums
    ``(w_k q_ki) q_kj`` over k in order, from 0 (the matrix of Markley's quaternion mean)."""
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for k in range(w.shape[0]):
                acc += w[k] * q[k, i] * q[k, j]
            out_m[i, j] = acc


@njit(cache=True)
def outer_kernel(w, q, out_m):  # pragma: no cover - compiled
    """:func:`_outer_nb` on its own (the step's paths that weigh in NumPy)."""
    _outer_nb(w, q, out_m)


@njit(cache=True)
def weights_kernel(e, out_w):  # pragma: no cover - compiled
    """``e / np.sum(e)`` into ``out_w``; returns the smallest weight."""
    s = pairwise_sum(e)
    lo = np.inf
    for k in range(e.shape[0]):
        v = e[k] / s
        out_w[k] = v
        lo = min(lo, v)
    return lo


@njit(cache=True)
def shift_max_kernel(x, out):  # pragma: no cover - compiled
    """The first half of :func:`~cimloc.localize.fused_step._logsumexp`: returns ``m = max(x)``
    (NaN if an entry is NaN, as ``np.maximum.reduce``) and, when it is finite, writes ``x - m``."""
    m = x[0]
    for k in range(x.shape[0]):
        v = x[k]
        if np.isnan(v):
            return np.nan
        if v > m:
            m = v
    if np.isfinite(m):
        for k in range(x.shape[0]):
            out[k] = x[k] - m
    return m


@njit(cache=True)
def normalize_kernel(e, q, out_w, out_q, out_m):  # pragma: no cover - compiled
    """``e / np.sum(e)`` into ``out_w``, the quaternions normalized again into ``out_q`` (what
    constructing the weighted set does) and the quaternion mean's matrix of the two into
    ``out_m`` (:func:`_outer_nb`); False when a quaternion cannot be normalized."""
    s = pairwise_sum(e)
    for k in range(e.shape[0]):
        out_w[k] = e[k] / s
    ok = normalize_quats_kernel(q, out_q)
    _outer_nb(out_w, out_q, out_m)
    return ok


@njit(cache=True)
def mean_quat_kernel(vecs, out):  # pragma: no cover - compiled
    """The quaternion mean ``out (4,)``: the last eigenvector in ``vecs (4, 4)`` of its matrix,
    normalized as :func:`~cimloc.geometry.rotations.quat_weighted_mean` does; False (nothing
    written) when that vector is not finite."""
    qv = np.empty((1, 4))
    for a in range(4):
        v = vecs[a, 3]
        if not np.isfinite(v):
            return False
        qv[0, a] = v
    qm = np.empty((1, 4))
    normalize_quats_kernel(qv, qm)
    out[:] = qm[0]
    return True


@njit(cache=True)
def estimate_kernel(pos, quats, log_w, w, qm, dev, half, eul, out):  # pragma: no cover - compiled
    """Everything of :func:`~cimloc.localize.estimates.estimate_pose` after the quaternion mean
    ``qm`` (:func:`mean_quat_kernel`) and its :func:`~cimloc.localize.estimates.tangent_inputs`
    ``dev``, ``half``, ``eul``, and the ESS of the resampling test, in the same kernels.

    ``out`` receives ``[T_mean (16), T_best (16), lower (6), upper (6), covariance (36), ess,
    resampling's ess]``.
    """
    K = pos.shape[0]
    p_mean = np.empty(3)
    cov = np.empty((6, 6))
    states = np.empty((K, 6))
    _tangent_kernel(pos, w, dev, half, eul, qm, p_mean, cov, states)
    out[0:16] = _pose_kernel(qm, p_mean).ravel()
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
    (``w / np.sum(w)``, ``cumsum``, pointers ``(u + i) / K``, ``searchsorted`` right by one walk
    along the cdf, kept below ``K``), then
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
    j = 0
    for i in range(K):
        x = (u + np.float64(i)) / K  # increasing in i: searchsorted's answer by a walk along the cdf
        while j < K - 1 and cdf[j] <= x:
            j += 1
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
