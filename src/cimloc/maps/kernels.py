"""Compiled hot loops of the maps layer: per-point mixture log-densities, EM sufficient
statistics and the batched particle log-likelihood (GMM; the HMGM's is in
:mod:`cimloc.maps.hmgm_likelihood`), all with grid culling (:mod:`cimloc.maps.culling`).

One pass over the points does everything one EM iteration needs: for every point it
evaluates the components listed in its grid cell, the log-density ``log p(x_i)`` (the
summand of eq. 12) by a log-sum-exp, the responsibilities ``r_ij``, and accumulates per
component the weighted sufficient statistics of the M-step (the GMM's here,
:func:`gmm_em_pass`; the HMGM's, with the M-step objective that checks the previous Newton
step, in :mod:`cimloc.maps.hmgm_em`), so no (N, M) responsibility matrix is written or read.
Responsibilities below ``R_MIN`` are not accumulated (their share of any statistic is below
1e-14 relative), and terms more than ``SKIP`` below a point's largest term are not
exponentiated (they would change the sum by less than the float rounding, 2.2e-16 each).
The log-sum-exp keeps each term's exponential, so a responsibility costs no exponential of
its own (:func:`_gmm_logs`).  The scalar HMGM kernel (:func:`_hmgm_logs`, the reference of
the vectorized passes of :mod:`cimloc.maps.hmgm_likelihood` and :mod:`cimloc.maps.hmgm_em`)
finds those terms before evaluating eq. 11, from division-free bounds of eq. 10, and with
``save`` keeps what the M-step's Newton statistics need (axis softmax, ``1 / (alpha + |d|)``,
responsibilities).
The HMGM likelihood paths take an optional relative tolerance (:func:`skip_for_rtol`,
``HMGM.likelihood_rtol``): terms provably below that share of a point's density are
dropped as well, with a one-sided bound on the result; 0 is the exact sum.
Points are split into chunks processed in parallel (``prange``), each with its own
accumulators, summed at the end, so results do not depend on the thread count beyond
float summation order (the EM passes' chunks are interleaved blocks of points,
:func:`_block_range`).

Component parameters come in as flat arrays so that tied and per-component widths share
one kernel: HMGM ``sig, alp`` are (M, 3); ``logc_j = log lambda_j - log Z_j``.  GMM
components are given by ``prec_chol`` (M, 3, 3), upper triangular with
``precision = U U^T`` (scikit-learn's convention) and
``logc_j = log lambda_j + log det U_j - 1.5 log(2 pi)``.
"""

from __future__ import annotations

import sys

import numpy as np
from numba import njit, prange

from cimloc.maps.culling import cell_range
from cimloc.maps.errors import MapError
from cimloc.maps.hmg import _exp_below, gaussian_like_exponent_inv_nb, log_hmg3_nb
from cimloc.maps.tail_culling import _SKIP, tail_cell
from cimloc.threads import threads_for as _threads_for

R_MIN = 1e-14
N_PAIRS = 8
PAIR_R_MIN = 1e-8
SKIP = _SKIP  # 36.04: e^-36.04 = 2.2e-16: terms this far below the largest change no float sum
N_STATS = 10  # [sum w r, 3 first-order terms, 6 second-order terms (xx, yy, zz, xy, xz, yz)]
N_HMGM_STATS = (
    12  # N_STATS, then the M-step objective at the current means over this pass's and the previous pass's pairs
)
N_AUX = 7  # per evaluated HMGM term: axis softmax (3), 1 / (alpha + |d|) (3), responsibility
LOG3 = float(np.log(3.0))
_FMAX = float(np.finfo(np.float64).max)


#: Point-component pairs below which the maps' kernels run on one thread; from there the
#: thread count is the one measured fastest at the call site (:mod:`cimloc.threads`).
PARALLEL_PAIRS = 2e5


def threads_for(work: float):
    """:func:`cimloc.threads.threads_for` with :data:`PARALLEL_PAIRS`, timed per caller of this function."""
    f = sys._getframe(1)
    return _threads_for(work, PARALLEL_PAIRS, site=(f.f_code, f.f_lineno))


def check_rtol(rtol, name: str = "likelihood_rtol") -> float:
    """``rtol`` as a float if it is a tolerance of the HMGM paths (a number in ``[0, 0.01]``), else a
    :class:`MapError` naming ``name``."""
    if not (isinstance(rtol, (int, float, np.number)) and np.isfinite(rtol) and 0.0 <= rtol <= 1e-2):
        raise MapError(f"{name} must be in [0, 0.01], got {rtol!r}", field=name)
    return float(rtol)


def skip_for_rtol(rtol: float, n_components: int, name: str = "likelihood_rtol") -> float:
    """Nats below a point's largest term from which the HMGM likelihood paths drop terms.

    ``rtol = 0``: :data:`SKIP`, the exact sum (every dropped term would add an exact 0).
    ``rtol > 0``: ``T = log(3 M / rtol)`` (at most :data:`SKIP`).  Every term the tail grid,
    the first pass's cut or the sum drops is then below ``3 e^-T`` times the point's largest
    term (the cut compares bounds of ``u_j = logc_j - max_a g_a``, which exceeds the term's
    log by at most ``log 3``), at most ``M`` of them, so the density is at most ``rtol``
    relative below the exact one: ``0 <= log p - log p_rtol <= -log(1 - rtol)``.
    """
    if check_rtol(rtol, name) == 0.0:
        return SKIP
    return float(min(SKIP, np.log(3.0 * max(int(n_components), 1) / rtol)))


#: Points per block of the HMGM kernels' chunks (see :func:`_block_range`).
BLOCK = 128


@njit(cache=True, inline="always")
def _block_range(b, n):
    """Points ``[b BLOCK, min(n, (b + 1) BLOCK))`` of block ``b``.

    The HMGM kernels give chunk ``c`` the blocks ``c, c + n_chunks, ...``: the cost of a
    point varies with where it lies (how many components reach it), and interleaved
    blocks give every thread a share of each region, where contiguous chunks left one
    thread waiting for the other.
    """
    return b * BLOCK, min(n, (b + 1) * BLOCK)


#: Most point chunks of an EM pass. The chunking does not depend on the thread count, so
#: neither do the sums: a seed gives the same map on any machine and any thread choice.
MAX_CHUNKS = 64


def n_chunks_for(n: int) -> int:
    """Number of point chunks: at most :data:`MAX_CHUNKS`, none smaller than 256 points."""
    return int(max(1, min(MAX_CHUNKS, n // 256)))


@njit(cache=True)
def _sum_chunks(acc):
    """``acc.sum(axis=0)`` summed chunk after chunk, on one thread.

    Inside a parallel kernel numba would split ``acc.sum(axis=0)`` over the threads, and the
    statistics would then depend in their last bits on the thread count.
    """
    out = np.zeros(acc.shape[1:])
    for c in range(acc.shape[0]):
        out += acc[c]
    return out


@njit(cache=True, inline="always")
def _axis_exp(g, gm):
    """``exp(g - gm)`` for ``g <= gm``: :func:`~cimloc.maps.hmg._exp_below` (exactly 1 at the
    maximum), and 0 below ``-SKIP``, with no call there."""
    return _exp_below(g, gm) if g - gm > -SKIP else 0.0


@njit(cache=True, inline="always")
def _hmgm_logs(x0, x1, x2, means, alp, inv_sig, logc, cand, lo, hi, buf, keep, aux, save, skip):
    """Log weighted component densities of one point; returns ``(log p(x), k)``.

    Two passes over the candidates ``cand[lo:hi]``:

    1. division-free bounds from ``(|d| - alpha) / sigma <= g(d) <= |d| / sigma`` (eq. 10):
       ``ub_j = logc_j - max_a (|d_a| - alpha_a) / sigma_a`` bounds ``log lambda_j f_j`` from
       above, ``logc_j - log 3 - max_a |d_a| / sigma_a`` from below; ``L`` is the largest
       lower bound, so the largest term is at least ``L``; without ``save`` (the scalar
       reference of :mod:`cimloc.maps.hmgm_likelihood`'s passes), the cut is raised to
       ``u* - SKIP``, ``u*`` the exponent below of the candidate with the largest lower bound
       (one eq. 10 per point): a candidate below it has
       ``u_j <= ub_j < U - SKIP`` and would only add an exact 0 to the sum, so the result is the
       same bit for bit (the EM pass keeps every candidate: its statistics read their terms);
    2. eq. 11 only for the candidates with ``ub_j >= L - SKIP`` (every other term is below
       ``e^-SKIP = 2.3e-16`` times the largest; the candidate with the largest lower bound
       is always kept), as ``log lambda_j f_j = u_j - log e_j`` with ``u_j = logc_j - max_a g_a``
       and ``e_j = sum_a exp(g_a - max_a g_a)`` in ``[1, 3]``.

    The log-sum-exp is taken around ``U = max_j u_j`` as ``U + log sum_j exp(u_j - U) / e_j``
    (one log per point); terms with ``u_j < U - SKIP`` (below ``3 e^-SKIP`` of the largest)
    are dropped without their exponentials.  ``buf[t] = (u, e)`` for the ``k`` evaluated
    terms, their components in ``keep[:k]``.  With ``save``, ``aux[t]`` receives what the
    M-step statistics reuse: the axis softmax ``exp(g_a - max g) / e`` (0:3),
    ``1 / (alpha_a + |d_a|)`` (3:6) and the responsibility ``r_t`` (6).

    ``skip`` stands for ``SKIP`` in the cuts above: :data:`SKIP` itself for the exact sum (the
    EM pass always), or a likelihood tolerance's (:func:`skip_for_rtol`).
    """
    big = -np.inf
    t_big = lo
    for t in range(lo, hi):
        j = cand[t]
        a0 = abs(x0 - means[j, 0])
        a1 = abs(x1 - means[j, 1])
        a2 = abs(x2 - means[j, 2])
        far = min(max(a0 * inv_sig[j, 0], max(a1 * inv_sig[j, 1], a2 * inv_sig[j, 2])), _FMAX)
        near = min(
            max(
                (a0 - alp[j, 0]) * inv_sig[j, 0],
                max((a1 - alp[j, 1]) * inv_sig[j, 1], (a2 - alp[j, 2]) * inv_sig[j, 2]),
            ),
            _FMAX,
        )
        buf[t - lo, 0] = logc[j] - near
        lb = (logc[j] - LOG3) - far
        if lb > big:
            big = lb
            t_big = t
    cut = big - skip
    if not save and hi > lo:  # a tighter cut from the largest lower bound's own term (see the docstring)
        j = cand[t_big]
        g0 = gaussian_like_exponent_inv_nb(x0 - means[j, 0], inv_sig[j, 0], alp[j, 0])[0]
        g1 = gaussian_like_exponent_inv_nb(x1 - means[j, 1], inv_sig[j, 1], alp[j, 1])[0]
        g2 = gaussian_like_exponent_inv_nb(x2 - means[j, 2], inv_sig[j, 2], alp[j, 2])[0]
        cut = max(cut, (logc[j] - max(g0, max(g1, g2))) - skip - 1e-9)
    top = -np.inf
    k = 0
    for t in range(lo, hi):
        if buf[t - lo, 0] < cut:
            continue
        j = cand[t]
        g0, i0 = gaussian_like_exponent_inv_nb(x0 - means[j, 0], inv_sig[j, 0], alp[j, 0])
        g1, i1 = gaussian_like_exponent_inv_nb(x1 - means[j, 1], inv_sig[j, 1], alp[j, 1])
        g2, i2 = gaussian_like_exponent_inv_nb(x2 - means[j, 2], inv_sig[j, 2], alp[j, 2])
        gm = max(g0, max(g1, g2))
        u = logc[j] - gm
        e = 0.0
        if u > top - skip:  # else dropped below: no exponentials
            if u > top:
                top = u
            e0 = _axis_exp(g0, gm)
            e1 = _axis_exp(g1, gm)
            e2 = _axis_exp(g2, gm)
            e = e0 + e1 + e2  # eq. 11: log_hmg = -(max g + log e)
            if save:
                ie = 1.0 / e
                aux[k, 0] = e0 * ie
                aux[k, 1] = e1 * ie
                aux[k, 2] = e2 * ie
                aux[k, 3] = i0
                aux[k, 4] = i1
                aux[k, 5] = i2
        buf[k, 0] = u  # k <= t - lo: the bound there has been read
        buf[k, 1] = e
        keep[k] = j
        k += 1
    ssum = 0.0
    for t in range(k):
        du = buf[t, 0] - top
        ex = np.exp(du) / buf[t, 1] if du > -skip else 0.0
        ssum += ex
        if save:
            aux[t, 6] = ex
    if save:
        inv = 1.0 / ssum
        for t in range(k):
            aux[t, 6] *= inv
    return top + np.log(ssum), k


@njit(cache=True, inline="always")
def _gmm_logs(x0, x1, x2, means, prec_chol, logc, cand, lo, hi, buf, near):
    """Log weighted Gaussian densities of one point; returns ``(log p(x), k, s)``.

    Three loops over the candidates ``cand[lo:hi]``: their log terms ``v_t`` into ``buf``
    and the largest ``V``; the positions ``t`` of the ``k`` terms with ``v_t - V > -SKIP``
    into ``near[:k]`` (branch-free, in order); their exponentials ``e_q = exp(v_t - V)``
    into ``buf[:k]``, summed in order to ``s``, so ``log p(x) = V + log s``.  The
    responsibilities of the M-step statistics are then ``e_q / s`` with no exponential
    of their own.
    """
    mx = -np.inf
    for t in range(lo, hi):
        j = cand[t]
        d0 = x0 - means[j, 0]
        d1 = x1 - means[j, 1]
        d2 = x2 - means[j, 2]
        y0 = d0 * prec_chol[j, 0, 0]
        y1 = d0 * prec_chol[j, 0, 1] + d1 * prec_chol[j, 1, 1]
        y2 = d0 * prec_chol[j, 0, 2] + d1 * prec_chol[j, 1, 2] + d2 * prec_chol[j, 2, 2]
        v = logc[j] - 0.5 * (y0 * y0 + y1 * y1 + y2 * y2)
        buf[t - lo] = v
        mx = max(mx, v)
    k = 0
    for t in range(lo, hi):
        near[k] = t
        k += buf[t - lo] - mx > -SKIP
    s = 0.0
    for q in range(k):  # near[q] - lo >= q: buf[q] is overwritten only after it was read
        e = np.exp(buf[near[q] - lo] - mx)
        buf[q] = e
        s += e
    return mx + np.log(s), k, s


@njit(cache=True, inline="always")
def _g_derivs(d, iden, inv_s, al):
    """First two derivatives ``g'(d)``, ``g''(d)`` of the eq. 10 exponent, without a division.

    ``g' = sign(d) |d| (|d| + 2 al) / (s (al + |d|)^2)`` and ``g'' = 2 al^2 / (s (al + |d|)^3)``
    from ``iden = 1 / (al + |d|)`` (:func:`~cimloc.maps.hmg.gaussian_like_exponent_inv_nb`)
    and ``inv_s = 1 / s``; written as products of factors ``<= 2`` so nothing overflows.
    """
    ad = abs(d)
    gp = (ad * iden) * ((ad + 2.0 * al) * iden) * inv_s
    ai = al * iden
    return gp if d >= 0.0 else -gp, 2.0 * ai * ai * iden * inv_s


@njit(cache=True, inline="always")
def _candidates(x0, x1, x2, origin, inv_cell, dims, start, items, all_items):
    lo, hi, inside = cell_range(x0, x1, x2, origin, inv_cell, dims, start)
    if inside and hi > lo:
        return items, lo, hi
    return all_items, 0, all_items.shape[0]


@njit(cache=True, inline="always")
def _hmgm_point(
    x0,
    x1,
    x2,
    means,
    alp,
    inv_sig,
    logc,
    origin,
    inv_cell,
    dims,
    start,
    items,
    all_items,
    log_floor,
    t_origin,
    t_inv_cell,
    t_dims,
    t_start,
    t_items,
    t_log_ub,
    t_skip,
    buf,
    keep,
    aux,
    save,
):
    """``(log p(x), k)`` of one point (:func:`_hmgm_logs`): its cell's components; when the point
    is off the grid or its culled density is below ``exp(log_floor)`` (where the culling bound
    would not be small relative to it), the components its cell of the tail grid lists
    (:mod:`cimloc.maps.tail_culling`: the exhaustive sum's result, bit for bit), or all of
    them off that grid.  A point whose tail cell bounds ``log p`` below ``log_floor`` skips
    the first try (its result would be below the floor)."""
    c = tail_cell(x0, x1, x2, t_origin, t_inv_cell, t_dims)
    if c < 0 or not t_log_ub[c] < log_floor - 1e-6:
        lo, hi, inside = cell_range(x0, x1, x2, origin, inv_cell, dims, start)
        if inside and hi > lo:
            lp, k = _hmgm_logs(x0, x1, x2, means, alp, inv_sig, logc, items, lo, hi, buf, keep, aux, save, t_skip)
            if not (lp < log_floor and hi - lo < all_items.shape[0]):
                return lp, k
    if c >= 0:
        return _hmgm_logs(
            x0, x1, x2, means, alp, inv_sig, logc, t_items, t_start[c], t_start[c + 1], buf, keep, aux, save, t_skip
        )
    return _hmgm_logs(
        x0, x1, x2, means, alp, inv_sig, logc, all_items, 0, all_items.shape[0], buf, keep, aux, save, t_skip
    )


@njit(cache=True, inline="always")
def _gmm_point(
    x0, x1, x2, means, prec_chol, logc, origin, inv_cell, dims, start, items, all_items, log_floor, buf, near
):
    """As :func:`_hmgm_point` for Gaussian components: ``(log p(x), cand, k, s)`` of
    :func:`_gmm_logs`, the near terms' components ``cand[near[:k]]``."""
    cand, lo, hi = _candidates(x0, x1, x2, origin, inv_cell, dims, start, items, all_items)
    lp, k, s = _gmm_logs(x0, x1, x2, means, prec_chol, logc, cand, lo, hi, buf, near)
    if lp < log_floor and hi - lo < all_items.shape[0]:
        cand = all_items
        lp, k, s = _gmm_logs(x0, x1, x2, means, prec_chol, logc, cand, 0, all_items.shape[0], buf, near)
    return lp, cand, k, s


@njit(cache=True, parallel=True)
def gmm_score_samples(X, means, prec_chol, logc, origin, inv_cell, dims, start, items, all_items, log_floor):
    """Per-point GMM log-density ``log sum_j lambda_j N(x_i; mu_j, Sigma_j)``, (N,)."""
    n = X.shape[0]
    out = np.empty(n)
    m = means.shape[0]
    n_chunks = max(1, min(n // 256, 64))
    for c in prange(n_chunks):
        buf = np.empty(m)
        near = np.empty(m, np.int64)
        for i in range(c * n // n_chunks, (c + 1) * n // n_chunks):
            out[i] = _gmm_point(
                X[i, 0],
                X[i, 1],
                X[i, 2],
                means,
                prec_chol,
                logc,
                origin,
                inv_cell,
                dims,
                start,
                items,
                all_items,
                log_floor,
                buf,
                near,
            )[0]
    return out


@njit(cache=True, parallel=True)
def gmm_log_likelihood_sum(P, means, prec_chol, logc, origin, inv_cell, dims, start, items, all_items, log_floor):
    """eq. 12 with a GMM per particle: P (K, N, 3) -> (K,) summed log-densities."""
    k_n = P.shape[0]
    out = np.empty(k_n)
    m = means.shape[0]
    for k in prange(k_n):
        buf = np.empty(m)
        near = np.empty(m, np.int64)
        acc = 0.0
        for i in range(P.shape[1]):
            x0 = P[k, i, 0]
            x1 = P[k, i, 1]
            x2 = P[k, i, 2]
            acc += _gmm_point(
                x0,
                x1,
                x2,
                means,
                prec_chol,
                logc,
                origin,
                inv_cell,
                dims,
                start,
                items,
                all_items,
                log_floor,
                buf,
                near,
            )[0]
        out[k] = acc
    return out


@njit(cache=True, parallel=True)
def gmm_em_pass(X, sw, means, prec_chol, logc, origin, inv_cell, dims, start, items, all_items, log_floor, n_chunks):
    """One E-step of GMM EM with the sufficient statistics of its closed-form M-step.

    Moments are taken about the current means (``d = x - mu_j``) for accuracy.  The
    responsibilities are the near terms' exponentials of :func:`_gmm_logs` over their sum,
    accumulated at once per chunk (no (N, M) matrix); chunks are interleaved blocks of
    points as in the HMGM kernels (:func:`_block_range`).

    Returns
    -------
    loglik : (N,) per-point log-density at the current parameters
    stats : (M, 10) ``[sum w r, sum w r d (3), sum w r d d^T (xx, yy, zz, xy, xz, yz)]``
    """
    n = X.shape[0]
    m = means.shape[0]
    n_blocks = (n + BLOCK - 1) // BLOCK
    loglik = np.empty(n)
    acc = np.zeros((n_chunks, m, N_STATS))
    for c in prange(n_chunks):
        buf = np.empty(m)
        near = np.empty(m, np.int64)
        a = acc[c]
        for b in range(c, n_blocks, n_chunks):
            i0, i1 = _block_range(b, n)
            for i in range(i0, i1):
                x0 = X[i, 0]
                x1 = X[i, 1]
                x2 = X[i, 2]
                lp, cand, k, s = _gmm_point(
                    x0,
                    x1,
                    x2,
                    means,
                    prec_chol,
                    logc,
                    origin,
                    inv_cell,
                    dims,
                    start,
                    items,
                    all_items,
                    log_floor,
                    buf,
                    near,
                )
                loglik[i] = lp
                w = sw[i]
                inv = 1.0 / s
                for q in range(k):
                    r = buf[q] * inv
                    if r < R_MIN:
                        continue
                    j = cand[near[q]]
                    wr = w * r
                    d0 = x0 - means[j, 0]
                    d1 = x1 - means[j, 1]
                    d2 = x2 - means[j, 2]
                    a[j, 0] += wr
                    a[j, 1] += wr * d0
                    a[j, 2] += wr * d1
                    a[j, 3] += wr * d2
                    a[j, 4] += wr * d0 * d0
                    a[j, 5] += wr * d1 * d1
                    a[j, 6] += wr * d2 * d2
                    a[j, 7] += wr * d0 * d1
                    a[j, 8] += wr * d0 * d2
                    a[j, 9] += wr * d1 * d2
    return loglik, _sum_chunks(acc)


@njit(cache=True, parallel=True)
def nearest_labels(X, means):
    """Index of the nearest mean (Euclidean) for every point, (N,) int64."""
    n = X.shape[0]
    out = np.empty(n, np.int64)
    for i in prange(n):
        best = np.inf
        bj = 0
        for j in range(means.shape[0]):
            d0 = X[i, 0] - means[j, 0]
            d1 = X[i, 1] - means[j, 1]
            d2 = X[i, 2] - means[j, 2]
            dd = d0 * d0 + d1 * d1 + d2 * d2
            if dd < best:
                best = dd
                bj = j
        out[i] = bj
    return out


@njit(cache=True, parallel=True)
def hmgm_q_pairs(X, pair_j, pair_wr, sig, alp, trial_means, active, n_chunks):
    """The HMGM M-step objective at trial means, for the line search along the Newton steps.

    ``Q[j, s] = sum_i w_i r_ij log_hmg(x_i, trial_means[s, j])`` over the pairs kept by
    :func:`~cimloc.maps.hmgm_em.hmgm_em_pass` (responsibilities ``>= PAIR_R_MIN``, the ``N_PAIRS`` largest per
    point, which hold all but ~1e-9 of the points' weight in the benchmark's map), for the
    components with ``active[j]`` (0 for the others).  ``Z_j`` does not depend on the
    mean, so ``Q[j, s]`` ranks the trial means as the EM objective does.

    Returns
    -------
    (M, S) float64
    """
    n = X.shape[0]
    m = trial_means.shape[1]
    n_s = trial_means.shape[0]
    acc = np.zeros((n_chunks, m, n_s))
    for c in prange(n_chunks):
        a = acc[c]
        for i in range(c * n // n_chunks, (c + 1) * n // n_chunks):
            for k in range(pair_j.shape[1]):
                j = pair_j[i, k]
                if j < 0:
                    break
                if not active[j]:
                    continue
                wr = pair_wr[i, k]
                for s in range(n_s):
                    a[j, s] += wr * log_hmg3_nb(
                        X[i, 0] - trial_means[s, j, 0],
                        X[i, 1] - trial_means[s, j, 1],
                        X[i, 2] - trial_means[s, j, 2],
                        sig[j, 0],
                        sig[j, 1],
                        sig[j, 2],
                        alp[j, 0],
                        alp[j, 1],
                        alp[j, 2],
                    )
    return _sum_chunks(acc)
