"""The HMGM E-step with the M-step's statistics, vectorized over the points of a culling cell.

A point has few terms (11 candidates, 6 evaluated in the benchmark's map of 100k points x 256
components), too few for loops over one point's terms to vectorize (an earlier attempt was no
faster); the scalar kernel (:func:`cimloc.maps.kernels._hmgm_logs`) spent most of its time in
the C library's ``exp``.  The points of a cell share its candidate list: :func:`hmgm_em_pass`
sorts them by cell (:func:`_cell_slabs`, a counting sort each pass; a fit sorts its points
once beforehand, :func:`in_cell_order`, so that this moves few and the per-point arrays are
read in order) and evaluates :data:`SLAB` at a time in sweeps over the candidates (parameters
in registers) around loops over the points that vectorize, with
:func:`~cimloc.maps.hmgm_likelihood.exp_nonpositive` (within one ulp of ``exp``): 1. the bounds
of eq. 10 and the cut ``L - skip`` (a candidate below it at every point of the slab is
skipped); 2. eq. 10 per axis, ``u_j``, ``e_j = sum_a exp(g_a - max g)``, the axis softmax,
``1 / (alpha + |d|)`` and the scalar kernel's running-maximum rule; 3. the terms summed in
candidate order, ``log p = U + log sum``; 4. the responsibilities and the Newton statistics
(:func:`~cimloc.maps.kernels._g_derivs`) summed per component over the slab; then per point the
kept pairs and the M-step objectives.  A point whose culled density is below the grid's floor
is evaluated again with every component (the rule of :func:`~cimloc.maps.kernels._hmgm_point`).
The candidates, cut, dropped terms, each point's sum and every operation on a term are the
scalar kernel's but the exponential, so the log-densities equal its own to float rounding and
the statistics (summed slab by slab) to float summation (tested against a NumPy E-step); slabs
go to fixed chunks in turn, summed in order: the same numbers on any thread count.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from cimloc.maps.culling import cell_range
from cimloc.maps.hmg import log_hmg3_nb
from cimloc.maps.hmgm_likelihood import EXP_MIN, exp_nonpositive
from cimloc.maps.kernels import LOG3, N_HMGM_STATS, N_PAIRS, PAIR_R_MIN, R_MIN, SKIP, _g_derivs, _sum_chunks

__all__ = ["SLAB", "hmgm_em_pass", "in_cell_order"]

#: Points of one cell evaluated together (the vector loops' trip count).
SLAB = 32
_FMAX = float(np.finfo(np.float64).max)
_DEN_MIN = 1e-300  # alpha + |d| floor, as in tail_culling.eq10_exponent
# rows of the per-(candidate, point) scratch W: u, e, term then responsibility, softmax (3), 1 / (alpha + |d|) (3)
_U, _E, _R, _P, _I = 0, 1, 2, 3, 6
_N_ROWS = 9
_BLK = _N_ROWS * SLAB  # W holds, per candidate, its rows of SLAB points one after the other


@njit(cache=True)
def _cell_slabs(X, origin, inv_cell, dims, start, m):
    """Points sorted by their cell's candidate list (a stable counting sort), in slabs of at most :data:`SLAB`:
    ``order`` (N,) and per slab ``[first position in order, points, list start, list end]``, a list end of
    ``-1`` for every component (points off the grid or in an empty cell, last)."""
    n = X.shape[0]
    n_items = start[-1]
    key = np.empty(n, np.int64)
    ends = np.empty(n_items + 1, np.int64)
    counts = np.zeros(n_items + 2, np.int64)
    for i in range(n):
        lo, hi, inside = cell_range(X[i, 0], X[i, 1], X[i, 2], origin, inv_cell, dims, start)
        c = lo if inside and hi > lo else n_items
        key[i] = c
        ends[c] = hi
        counts[c + 1] += 1
    for c in range(n_items + 1):
        counts[c + 1] += counts[c]
    n_slabs = 0
    for c in range(n_items + 1):
        n_slabs += (counts[c + 1] - counts[c] + SLAB - 1) // SLAB
    slabs = np.empty((n_slabs, 4), np.int64)
    s = 0
    for c in range(n_items + 1):
        for p in range(counts[c], counts[c + 1], SLAB):
            slabs[s, 0] = p
            slabs[s, 1] = min(SLAB, counts[c + 1] - p)
            slabs[s, 2] = c if c < n_items else 0
            slabs[s, 3] = ends[c] if c < n_items else -1
            s += 1
    order = np.empty(n, np.int64)
    for i in range(n):
        c = key[i]
        order[counts[c]] = i
        counts[c] += 1
    return order, slabs


@njit(cache=True, inline="always", error_model="numpy")
def _slab_terms(n_p, cand, lo, n_c, xs, means, alp, inv_sig, logc, W, top, ssum, rows, skip):
    """Sweeps 1-3 of a slab: ``W`` (rows above), per point ``top`` (``U``) and ``ssum``; ``rows[r]``: whether
    candidate ``r`` is past the cut at a point of the slab (the rows of the others are skipped, ``e = 0``)."""
    for p in range(n_p):
        ssum[p] = -np.inf  # the largest lower bound first
        top[p] = -np.inf
    for r in range(n_c):  # 1. the upper bounds (into the rows _U) and the largest lower bound per point
        j = cand[lo + r]
        m0, m1, m2 = means[j, 0], means[j, 1], means[j, 2]
        al0, al1, al2 = alp[j, 0], alp[j, 1], alp[j, 2]
        s0, s1, s2 = inv_sig[j, 0], inv_sig[j, 1], inv_sig[j, 2]
        lc = logc[j]
        b = r * _BLK
        for p in range(n_p):
            a0 = abs(xs[p] - m0)
            a1 = abs(xs[SLAB + p] - m1)
            a2 = abs(xs[2 * SLAB + p] - m2)
            far = min(max(a0 * s0, max(a1 * s1, a2 * s2)), _FMAX)
            near = min(max((a0 - al0) * s0, max((a1 - al1) * s1, (a2 - al2) * s2)), _FMAX)
            W[b + _U * SLAB + p] = lc - near
            ssum[p] = max(ssum[p], (lc - LOG3) - far)
    for p in range(n_p):
        ssum[p] -= skip  # the cut
    for r in range(n_c):  # 2. eq. 10 for the candidates past the cut, the running maximum
        j = cand[lo + r]
        m0, m1, m2 = means[j, 0], means[j, 1], means[j, 2]
        al0, al1, al2 = alp[j, 0], alp[j, 1], alp[j, 2]
        s0, s1, s2 = inv_sig[j, 0], inv_sig[j, 1], inv_sig[j, 2]
        lc = logc[j]
        b = r * _BLK
        n_kept = 0
        for p in range(n_p):
            n_kept += not (W[b + _U * SLAB + p] < ssum[p])
        rows[r] = n_kept > 0
        if n_kept == 0:
            for p in range(n_p):
                W[b + _E * SLAB + p] = 0.0
                W[b + _R * SLAB + p] = 0.0
            continue
        for p in range(n_p):
            a0 = abs(xs[p] - m0)
            a1 = abs(xs[SLAB + p] - m1)
            a2 = abs(xs[2 * SLAB + p] - m2)
            kept = not (W[b + _U * SLAB + p] < ssum[p])
            i0 = 1.0 / max(al0 + a0, _DEN_MIN)
            i1 = 1.0 / max(al1 + a1, _DEN_MIN)
            i2 = 1.0 / max(al2 + a2, _DEN_MIN)
            g0 = min((a0 * i0) * (a0 * s0), _FMAX)
            g1 = min((a1 * i1) * (a1 * s1), _FMAX)
            g2 = min((a2 * i2) * (a2 * s2), _FMAX)
            gm = max(g0, max(g1, g2))
            d0 = g0 - gm
            d1 = g1 - gm
            d2 = g2 - gm
            e0 = exp_nonpositive(max(d0, EXP_MIN))
            e1 = exp_nonpositive(max(d1, EXP_MIN))
            e2 = exp_nonpositive(max(d2, EXP_MIN))
            e0 = 1.0 if d0 == 0.0 else (e0 if d0 > -SKIP else 0.0)
            e1 = 1.0 if d1 == 0.0 else (e1 if d1 > -SKIP else 0.0)
            e2 = 1.0 if d2 == 0.0 else (e2 if d2 > -SKIP else 0.0)
            e = e0 + e1 + e2
            ie = 1.0 / e
            u = lc - gm
            t = top[p]
            live = kept and u > t - skip  # a kept term below the running maximum less skip gets e = 0
            top[p] = max(t, u) if live else t
            W[b + _U * SLAB + p] = u
            W[b + _E * SLAB + p] = e if live else 0.0
            W[b + _P * SLAB + p] = e0 * ie
            W[b + (_P + 1) * SLAB + p] = e1 * ie
            W[b + (_P + 2) * SLAB + p] = e2 * ie
            W[b + _I * SLAB + p] = i0
            W[b + (_I + 1) * SLAB + p] = i1
            W[b + (_I + 2) * SLAB + p] = i2
    for p in range(n_p):
        ssum[p] = 0.0
    for r in range(n_c):  # 3. the terms, summed in candidate order
        b = r * _BLK
        for p in range(n_p if rows[r] else 0):
            du = W[b + _U * SLAB + p] - top[p]
            e = W[b + _E * SLAB + p]
            ex = exp_nonpositive(max(du, EXP_MIN)) / e
            ex = ex if du > -skip and e > 0.0 else 0.0
            W[b + _R * SLAB + p] = ex
            ssum[p] += ex


@njit(cache=True, inline="always", error_model="numpy")
def _slab_statistics(n_p, cand, lo, n_c, xs, ws, use, means, alp, inv_sig, W, inv, T, sums, rows, a):
    """Sweep 4: the responsibilities (rows ``_R`` of ``W``), the statistics of the points ``use`` added to ``a``."""
    for r in range(n_c):
        b = r * _BLK
        for p in range(n_p if rows[r] else 0):
            W[b + _R * SLAB + p] *= inv[p]
    for r in range(n_c):  # (the loops write one array each, so the compiler's alias checks stay few)
        if not rows[r]:
            continue
        j = cand[lo + r]
        m0, m1, m2 = means[j, 0], means[j, 1], means[j, 2]
        al0, al1, al2 = alp[j, 0], alp[j, 1], alp[j, 2]
        s0, s1, s2 = inv_sig[j, 0], inv_sig[j, 1], inv_sig[j, 2]
        b = r * _BLK
        for p in range(n_p):
            rr = W[b + _R * SLAB + p]
            wr = ws[p] * rr
            gp0, gpp0 = _g_derivs(xs[p] - m0, W[b + _I * SLAB + p], s0, al0)
            gp1, gpp1 = _g_derivs(xs[SLAB + p] - m1, W[b + (_I + 1) * SLAB + p], s1, al1)
            gp2, gpp2 = _g_derivs(xs[2 * SLAB + p] - m2, W[b + (_I + 2) * SLAB + p], s2, al2)
            p0 = W[b + _P * SLAB + p]
            p1 = W[b + (_P + 1) * SLAB + p]
            p2 = W[b + (_P + 2) * SLAB + p]
            q0 = p0 * gp0
            q1 = p1 * gp1
            q2 = p2 * gp2
            on = use[p] and rr >= R_MIN
            T[p] = wr if on else 0.0
            T[SLAB + p] = wr * q0 if on else 0.0
            T[2 * SLAB + p] = wr * q1 if on else 0.0
            T[3 * SLAB + p] = wr * q2 if on else 0.0
            T[4 * SLAB + p] = wr * (p0 * (gp0 * gp0 + gpp0) - q0 * q0) if on else 0.0
            T[5 * SLAB + p] = wr * (p1 * (gp1 * gp1 + gpp1) - q1 * q1) if on else 0.0
            T[6 * SLAB + p] = wr * (p2 * (gp2 * gp2 + gpp2) - q2 * q2) if on else 0.0
            T[7 * SLAB + p] = wr * q0 * q1 if on else 0.0
            T[8 * SLAB + p] = wr * q0 * q2 if on else 0.0
            T[9 * SLAB + p] = wr * q1 * q2 if on else 0.0
        for k in range(10):
            sums[k] = 0.0
        for p in range(n_p):  # ten sums side by side, each in point order
            for k in range(10):
                sums[k] += T[k * SLAB + p]
        for k in range(10):
            a[j, k] += -sums[k] if 4 <= k <= 6 else sums[k]  # the Hessian's minus sign


@njit(cache=True, parallel=True, error_model="numpy")
def hmgm_em_pass(
    X,
    sw,
    means,
    sig,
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
    n_chunks,
    prev_j,
    prev_wr,
    pair_j,
    pair_wr,
    skip,
):
    """One E-step of HMGM EM with the statistics of one Newton step for every mean.

    For ``log f_j = -LSE_a g_a(x_a - mu_ja) - log Z_j`` (eq. 11 normalized) the gradient in
    ``mu_j`` is ``p_a g'_a`` and the Hessian ``-(diag(p g'^2 + p g'') - (p g')(p g')^T)`` with
    ``p_a = softmax_a(g_a)``; both summed weighted by ``w_i r_ij`` (``r`` below ``R_MIN`` left out).
    It keeps per point up to ``N_PAIRS`` (component, ``w r``) pairs with ``r >= PAIR_R_MIN`` (the
    largest when there are more) in ``pair_j, pair_wr`` (N, N_PAIRS) (the caller's, so that two
    buffers alternate; a row ends at its first ``-1``) and sums the M-step objective
    ``Q_j(mu_j) = sum w r log_hmg`` at the current means over them (column 10: what the next
    M-step must not lower) and over the previous pass's pairs ``prev_j, prev_wr`` (column 11: the
    previous M-step's objective at its new means; ``prev_j`` of shape (0, N_PAIRS) when none),
    from this pass's eq. 11 values, or :func:`~cimloc.maps.hmg.log_hmg3_nb` for a component it
    dropped.  ``skip``: :data:`~cimloc.maps.kernels.SKIP` for the exact E-step, or a fitting
    tolerance's (:func:`~cimloc.maps.kernels.skip_for_rtol`, ``HMGM.fit_rtol``).

    Returns
    -------
    loglik : (N,) per-point log-density at the current parameters
    stats : (M, 12) ``[sum w r, gradient (3), Hessian (xx, yy, zz, xy, xz, yz), Q_j, Q_j over prev pairs]``
    """
    n = X.shape[0]
    m = means.shape[0]
    check = prev_j.shape[0] == n
    order, slabs = _cell_slabs(X, origin, inv_cell, dims, start, m)
    n_slabs = slabs.shape[0]
    loglik = np.empty(n)
    acc = np.zeros((n_chunks, m, N_HMGM_STATS))
    for c in prange(n_chunks):
        W = np.empty(m * _BLK)  # flat, rows at fixed offsets: the compiler checks one range for all
        T = np.empty(10 * SLAB)
        sums = np.empty(10)
        rows = np.empty(m, np.bool_)
        xs = np.empty(3 * SLAB)
        ws = np.empty(SLAB)
        idx = np.empty(SLAB, np.int64)
        top = np.empty(SLAB)
        ssum = np.empty(SLAB)
        inv = np.empty(SLAB)
        use = np.empty(SLAB, np.bool_)
        fall = np.empty(SLAB, np.int64)  # points to evaluate again with every component
        n_fall = 0
        pos = np.empty(m, np.int64)  # pos[j]: the row of component j, valid where at_j[j] == the slab's stamp
        at_j = np.full(m, -1, np.int64)
        lh_s = np.empty(N_PAIRS)  # log_hmg of the point's kept pairs, their rows in row_s
        row_s = np.empty(N_PAIRS, np.int64)
        a = acc[c]
        stamp = 0
        k_s = 0  # this chunk's slabs: c, c + n_chunks, ...
        while c + k_s * n_chunks < n_slabs or n_fall > 0:
            if n_fall > 0:  # the last slab's points below the floor, again with every component
                n_p = n_fall
                for p in range(n_p):
                    idx[p] = fall[p]
                n_fall = 0
                cand = all_items
                lo = 0
                n_c = m
                may_fall = False
            else:
                sl = slabs[c + k_s * n_chunks]
                k_s += 1
                n_p = sl[1]
                for p in range(n_p):
                    idx[p] = order[sl[0] + p]
                lo = sl[2]
                cand = items if sl[3] >= 0 else all_items
                n_c = sl[3] - lo if sl[3] >= 0 else m
                may_fall = n_c < m
            for p in range(n_p):
                i = idx[p]
                xs[p] = X[i, 0]
                xs[SLAB + p] = X[i, 1]
                xs[2 * SLAB + p] = X[i, 2]
                ws[p] = sw[i]
            _slab_terms(n_p, cand, lo, n_c, xs, means, alp, inv_sig, logc, W, top, ssum, rows, skip)
            for p in range(n_p):
                lp = top[p] + np.log(ssum[p])
                inv[p] = 1.0 / ssum[p]
                use[p] = not (may_fall and lp < log_floor)
                if use[p]:
                    loglik[idx[p]] = lp
            _slab_statistics(n_p, cand, lo, n_c, xs, ws, use, means, alp, inv_sig, W, inv, T, sums, rows, a)
            stamp += 1
            for r in range(n_c):
                pos[cand[lo + r]] = r
                at_j[cand[lo + r]] = stamp
            for p in range(n_p):  # per point: the kept pairs and the objectives
                i = idx[p]
                if not use[p]:
                    fall[n_fall] = i
                    n_fall += 1
                    continue
                w = ws[p]
                slot = 0
                for r in range(n_c):
                    rr = W[r * _BLK + _R * SLAB + p]
                    if rr < PAIR_R_MIN:
                        continue
                    wr = w * rr
                    if slot < N_PAIRS:
                        pair_j[i, slot] = r
                        pair_wr[i, slot] = wr
                        slot += 1
                    else:  # full: replace the smallest kept pair if this one is larger
                        low = 0
                        for q in range(1, N_PAIRS):
                            if pair_wr[i, q] < pair_wr[i, low]:
                                low = q
                        if wr > pair_wr[i, low]:
                            pair_j[i, low] = r
                            pair_wr[i, low] = wr
                for q in range(slot):  # slots held rows: turn them into components
                    r = pair_j[i, q]
                    j = cand[lo + r]
                    pair_j[i, q] = j
                    b = r * _BLK + p
                    lh_s[q] = (W[b + _U * SLAB] - logc[j]) - np.log(W[b + _E * SLAB])
                    row_s[q] = r  # the row's log_hmg kept for the previous pass's pairs (one log per term)
                    a[j, 10] += pair_wr[i, q] * lh_s[q]
                if slot < N_PAIRS:
                    pair_j[i, slot] = -1  # terminator; the slots after it are never read
                for q in range(N_PAIRS if check else 0):
                    j = prev_j[i, q]
                    if j < 0:
                        break
                    r = pos[j] if at_j[j] == stamp else -1
                    b = r * _BLK + p
                    if r >= 0 and W[b + _E * SLAB] > 0.0:
                        t = 0
                        while t < slot and row_s[t] != r:  # a kept pair's log_hmg: the same value, no log
                            t += 1
                        lh = lh_s[t] if t < slot else (W[b + _U * SLAB] - logc[j]) - np.log(W[b + _E * SLAB])
                    else:
                        lh = log_hmg3_nb(
                            xs[p] - means[j, 0],
                            xs[SLAB + p] - means[j, 1],
                            xs[2 * SLAB + p] - means[j, 2],
                            sig[j, 0],
                            sig[j, 1],
                            sig[j, 2],
                            alp[j, 0],
                            alp[j, 1],
                            alp[j, 2],
                        )
                    a[j, 11] += prev_wr[i, q] * lh
    return loglik, _sum_chunks(acc)


def in_cell_order(cached, X, w, grid):
    """``(X, order, X[order], w[order])``, the points sorted by their cell of the culling ``grid``; ``cached``
    (the previous call's tuple) is returned for the same ``X``: a fit sorts its points once."""
    if cached is not None and cached[0] is X:
        return cached
    order = _cell_slabs(X, grid.origin, grid.inv_cell, grid.dims, grid.start, grid.all_items.shape[0])[0]
    return X, order, np.ascontiguousarray(X[order]), np.ascontiguousarray(w[order])
