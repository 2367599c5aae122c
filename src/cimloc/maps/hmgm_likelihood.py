"""The HMGM likelihood paths: per-point log-densities (eq. 11-12) and their per-particle sums.

The global mode's first frames evaluate 20,000 particles x 32 pixels, most of them in free
space, where a point's density is a sum of some 15 linear tails of eq. 10 within ``SKIP``
nats of the largest (on a 256-component map of scene 03, out of some 35 its list holds),
each with three divisions and up to three exponentials.  The scalar loop of
:func:`cimloc.maps.kernels._hmgm_logs` spent about half its time in the C library's ``exp``,
one call at a time.  Here the points of a block are evaluated in passes over arrays that the
compiler turns into vector instructions (:data:`~cimloc.maps.lanes.LANES` float64 lanes):

0. the parameters of a list's components, copied into contiguous rows (:func:`_load`, once
   per run of points with the same list: the points come in tail-cell order);
1. per point, eq. 10 on every axis of every candidate: ``u_j = logc_j - max_a g_a`` and the
   axis gaps ``g_a - max_a g_a``, and ``U = max_j u_j`` (:func:`~cimloc.maps.lanes.lanes_max`);
2. per point, the candidates with ``u_j - U > -skip`` in ascending order, ``u_j - U`` and the
   gaps appended to the batch's terms (:func:`~cimloc.maps.lanes.compress_terms`);
3. on the whole batch at once (a long vector loop, not a short one a point, whose chain of
   dependent operations left the core idle), each term ``exp(u_j - U) / sum_a exp(g_a - max g)``
   (axis gaps ``<= -SKIP`` are 0, as in the EM kernel; the largest axis's gap is 0 and costs no
   exponential) by :func:`exp_nonpositive`; then per point its terms summed in order,
   ``log p = U + log sum``.

Every pass runs over a whole number of lanes (the entries past a point's candidates repeat the
last one and are masked out): a pass of 15 terms otherwise runs 7 of them in the compiler's
scalar remainder loop, where :func:`exp_nonpositive` costs 8x its vector time.

The terms kept, their order and every operation on them are those of
:func:`~cimloc.maps.kernels._hmgm_logs` but the exponential: that kernel first discards
candidates by division-free bounds, which only drops terms with ``u_j - U <= -skip``, and
keeps the largest; here every listed candidate's ``u_j`` is evaluated, so the set summed is
the same.  The tail grid of :mod:`cimloc.maps.tail_culling` therefore still gives the
exhaustive sum bit for bit, and the tolerance ``skip`` of
:func:`~cimloc.maps.kernels.skip_for_rtol` keeps its one-sided bound; :func:`exp_nonpositive`
is within one unit in the last place of NumPy's ``exp`` on ``[-60, 0]`` (tested), so every
density is the exact mixture sum to float rounding.

Points: the absolute culling grid's list first, the tail grid's list below its floor (the
rule of :func:`~cimloc.maps.kernels._hmgm_point`; :func:`_point_terms` decides by bounds where
it can); from :data:`ORDER_MIN` points on they are evaluated in the order of their tail-grid
cells (:func:`_cell_order`), which changes no bit.
"""

from __future__ import annotations

import numpy as np
from numba import get_num_threads, njit, prange

from cimloc.maps.culling import cell_coords
from cimloc.maps.kernels import BLOCK, LOG3, SKIP, _block_range
from cimloc.maps.lanes import LANES, compress_terms, lanes_max, pow2
from cimloc.maps.tail_culling import eq10_exponent, tail_cell

__all__ = ["EXP_MIN", "ORDER_MIN", "exp_nonpositive", "hmgm_log_likelihood_sum", "hmgm_score_samples"]

_LN2_HI = 0.693145751953125  # 17 significant bits: k * _LN2_HI is exact for the k used here
_LN2_LO = 1.42860682030941723212e-06  # ln 2 - _LN2_HI
_INV_LN2 = 1.4426950408889634074
#: The least argument of :func:`exp_nonpositive`: callers clamp to it and mask the terms below to 0.
EXP_MIN = -60.0

#: Points from which the likelihood paths evaluate in the tail grid's cell order.
ORDER_MIN = 4096
#: Terms a batch of pass 3 holds (:func:`_score`; at least the components).
BATCH_TERMS = 2048


@njit(cache=True, inline="always")
def exp_nonpositive(x):
    """``exp(x)`` for ``-60 <= x <= 0`` without a branch or a call (so loops of it vectorize).

    ``x = k ln 2 + r`` with ``|r| <= ln 2 / 2`` (Cody-Waite: ``ln 2`` in two parts), ``exp(r)``
    by its Taylor polynomial of degree 13 (truncation below 4e-18 relative) and ``2^-k``
    (``0 <= k <= 87``, a normal number) from its exponent bits.
    """
    kf = np.floor(x * _INV_LN2 + 0.5)
    r = (x - kf * _LN2_HI) - kf * _LN2_LO
    p = 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    p = p * r + 1.0
    p = p * r + 1.0
    return p * pow2(int(kf))


@njit(cache=True, inline="always")
def _load(means, alp, inv_sig, logc, cand, lo, hi, soas, s):
    """The parameters of the components ``cand[lo:hi]`` into the rows of ``soas[s]`` (10, >= n + LANES):
    means (0-2), ``1 / sigma`` (3-5), ``alpha`` (6-8), ``logc`` (9), padded to a whole number
    of :data:`LANES` with the last one."""
    n_pad = (hi - lo + LANES - 1) // LANES * LANES
    for t in range(n_pad):
        j = cand[min(lo + t, hi - 1)]
        soas[s, 0, t] = means[j, 0]
        soas[s, 1, t] = means[j, 1]
        soas[s, 2, t] = means[j, 2]
        soas[s, 3, t] = inv_sig[j, 0]
        soas[s, 4, t] = inv_sig[j, 1]
        soas[s, 5, t] = inv_sig[j, 2]
        soas[s, 6, t] = alp[j, 0]
        soas[s, 7, t] = alp[j, 1]
        soas[s, 8, t] = alp[j, 2]
        soas[s, 9, t] = logc[j]


@njit(cache=True, inline="always", error_model="numpy")
def _terms(x0, x1, x2, soas, s, n, w, skip, buf, k):
    """Passes 1-2 of one point over the ``n`` components loaded in ``soas[s]`` (:func:`_load`): its
    terms within ``skip`` of the largest into ``buf[0:4]`` from column ``k``; ``w`` (4, >= n + LANES)
    is scratch.  Returns ``(U, k + their count)``."""
    n_pad = (n + LANES - 1) // LANES * LANES
    for t in range(n_pad):  # 1. eq. 10 on every axis: u into w[0], the axis gaps into w[1:4]
        g0 = eq10_exponent(x0 - soas[s, 0, t], soas[s, 3, t], soas[s, 6, t])
        g1 = eq10_exponent(x1 - soas[s, 1, t], soas[s, 4, t], soas[s, 7, t])
        g2 = eq10_exponent(x2 - soas[s, 2, t], soas[s, 5, t], soas[s, 8, t])
        gm = max(g0, max(g1, g2))
        w[0, t] = soas[s, 9, t] - gm
        w[1, t] = g0 - gm
        w[2, t] = g1 - gm
        w[3, t] = g2 - gm
    top = lanes_max(w, n_pad)
    for t in range(0, n_pad, LANES):  # 2. the terms within skip of the largest, in order
        k += compress_terms(w, buf, t, n, k, top, -skip)
    return top, k


@njit(cache=True, inline="always", error_model="numpy")
def _exp_terms(buf, k):
    """Pass 3 on the terms ``buf[0:4, :k]`` (``u_j - U`` and the axis gaps) of any points: each term
    ``exp(u_j - U) / sum_a exp(g_a - max g)`` into ``buf[4]``, over a whole number of :data:`LANES`."""
    for q in range((k + LANES - 1) // LANES * LANES):
        du = buf[0, q]
        g0 = buf[1, q]
        g1 = buf[2, q]
        g2 = buf[3, q]
        # one gap is 0 (the largest axis's): two exponentials, of the first and last gaps but
        # that one (a = g0 unless g0 = 0, b = g2 unless g2 = 0; the middle axis takes the other)
        ea = exp_nonpositive(max(g1 if g0 == 0.0 else g0, EXP_MIN))
        eb = exp_nonpositive(max(g1 if g2 == 0.0 else g2, EXP_MIN))
        e1 = ea if g0 == 0.0 else eb
        e = 1.0 if g0 == 0.0 else (ea if g0 > -SKIP else 0.0)
        e += 1.0 if g1 == 0.0 else (e1 if g1 > -SKIP else 0.0)
        e += 1.0 if g2 == 0.0 else (eb if g2 > -SKIP else 0.0)
        buf[4, q] = exp_nonpositive(max(du, EXP_MIN)) / e


@njit(cache=True, inline="always", error_model="numpy")
def _log_sum(top, buf, lo, hi):
    """``U + log sum`` of the terms ``buf[4, lo:hi]``, summed in order."""
    acc = 0.0
    for q in range(lo, hi):
        acc += buf[4, q]
    return top + np.log(acc)


# The per-point steps take the grids' arrays one by one, unpacked once in :func:`_score`: unpacking
# the tuples at every point cost an atomic reference count (a call) per array.
# fmt: off
@njit(cache=True, inline="always", error_model="numpy")
def _list(x0, x1, x2, means, alp, inv_sig, logc, origin, inv_cell, dims, start, items, n_all, log_floor,
          t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, soas, loaded, absolute):
    # fmt: on
    """``(s, n, again)``: the point's list loaded in ``soas[s]``, its length, and whether it is the
    absolute grid's list, to be replaced by the tail grid's if the density is below its floor.

    The absolute grid's list when ``absolute``, the point is on it and its tail cell's bound is not
    below the floor; else the tail grid's; else all components (:func:`~cimloc.maps.kernels._hmgm_point`).
    ``soas[0]`` holds the components of the tail cell ``loaded[0]``, ``soas[1 + p]`` those of the
    absolute grid's list from ``loaded[1 + p]`` (``p`` the parities of the cell's indices: a tail
    cell, smaller than the absolute grid's, overlaps at most two of its cells per axis, so its
    points' lists stay loaded), each loaded when a point needs another; ``soas[9]`` all components."""
    c = tail_cell(x0, x1, x2, t_origin, t_inv_cell, t_dims)
    if absolute and (c < 0 or not t_log_ub[c] < log_floor - 1e-6):
        i, k, l, inside = cell_coords(x0, x1, x2, origin, inv_cell, dims)
        a = (i * dims[1] + k) * dims[2] + l
        lo, hi = (start[a], start[a + 1]) if inside else (0, 0)
        if hi > lo:
            s = 1 + ((i & 1) * 2 + (k & 1)) * 2 + (l & 1)
            if loaded[s] != lo:
                _load(means, alp, inv_sig, logc, items, lo, hi, soas, s)
                loaded[s] = lo
            return s, hi - lo, hi - lo < n_all
    if c >= 0:
        lo, hi = t_start[c], t_start[c + 1]
        if loaded[0] != c:
            _load(means, alp, inv_sig, logc, t_items, lo, hi, soas, 0)
            loaded[0] = c
        return 0, hi - lo, False
    return 9, n_all, False


# fmt: off
@njit(cache=True, inline="always", error_model="numpy")
def _point_terms(x0, x1, x2, means, alp, inv_sig, logc, origin, inv_cell, dims, start, items, n_all, log_floor,
                 t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, soas, loaded, skip, logs, w, buf, k):
    # fmt: on
    """Passes 1-2 of a point with its list (:func:`_list`) into ``buf`` from column ``k``: ``(U, k +
    count, again)``, ``again`` when its density is still to be compared with the absolute grid's floor.

    For the absolute grid's list the sum's bounds often decide it before pass 3: every term is at
    most 1 and the largest at least 1/3, so ``U - log 3 <= log p <= U + log(count)`` (to rounding,
    well within the margin; ``logs[c] = log c``); below the floor the point is evaluated with its
    tail list at once."""
    # fmt: off
    s, n, again = _list(x0, x1, x2, means, alp, inv_sig, logc, origin, inv_cell, dims, start, items, n_all,
                        log_floor, t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, soas, loaded, True)
    # fmt: on
    top, k1 = _terms(x0, x1, x2, soas, s, n, w, skip, buf, k)
    if again:
        margin = 1e-6 * (1.0 + abs(log_floor))
        if top + logs[k1 - k] < log_floor - margin:
            # fmt: off
            s, n, _ = _list(x0, x1, x2, means, alp, inv_sig, logc, origin, inv_cell, dims, start, items, n_all,
                            log_floor, t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, soas, loaded, False)
            # fmt: on
            top, k1 = _terms(x0, x1, x2, soas, s, n, w, skip, buf, k)
            again = False
        elif top - LOG3 > log_floor + margin:
            again = False
    return top, k1, again


# fmt: off
@njit(cache=True, inline="always", error_model="numpy")
def _flush(X, p0, p1, i0, batch, out, means, alp, inv_sig, logc, origin, inv_cell, dims, start, items, n_all,
           log_floor, t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, soas, loaded, skip):
    # fmt: on
    """Pass 3 on the batch of points ``p0:p1`` (their terms in ``batch``' ``buf``, their ``U``, term
    ends and ``again`` from ``p - i0``), each point's ``log p`` into ``out``; a point evaluated with the
    absolute grid's list whose density is below the grid's floor again with its tail list."""
    w, buf, one, tops, ends, again, k = batch
    _exp_terms(buf, k)
    lo = 0
    for p in range(p0, p1):
        lp = _log_sum(tops[p - i0], buf, lo, ends[p - i0])
        lo = ends[p - i0]
        if again[p - i0] and lp < log_floor:
            x0, x1, x2 = X[p, 0], X[p, 1], X[p, 2]
            # fmt: off
            s, n, _ = _list(x0, x1, x2, means, alp, inv_sig, logc, origin, inv_cell, dims, start, items, n_all,
                            log_floor, t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, soas, loaded, False)
            # fmt: on
            top, k1 = _terms(x0, x1, x2, soas, s, n, w, skip, one, 0)
            _exp_terms(one, k1)
            lp = _log_sum(top, one, 0, k1)
        out[p] = lp


@njit(cache=True, parallel=True)
def _cell_order(X, t_origin, t_inv_cell, t_dims, n_parts):
    """``(order, X[order])``: the points' indices sorted by their tail-grid cell (off-grid points
    last) and the points in that order, by a stable counting sort in parallel parts (each part's
    keys and counts, the offsets, each part's points placed; 3x faster than NumPy's ``X[order]``);
    ``n_parts`` at least 1.

    Points of a cell read the same list and the same components: evaluated in this order,
    the global frame's scattered pixels (particles all over the map) hit the cache instead
    of memory, and a cell's components are loaded once per run.  Identity when the grid is off.
    """
    n = X.shape[0]
    n_cells = t_dims[0] * t_dims[1] * t_dims[2]
    key = np.empty(n, np.int64)
    counts = np.zeros((n_parts, n_cells + 1), np.int64)
    for p in prange(n_parts):
        for i in range(p * n // n_parts, (p + 1) * n // n_parts):
            c = tail_cell(X[i, 0], X[i, 1], X[i, 2], t_origin, t_inv_cell, t_dims)
            key[i] = c if c >= 0 else n_cells
            counts[p, key[i]] += 1
    at = 0
    for c in range(n_cells + 1):
        for p in range(n_parts):
            k = counts[p, c]
            counts[p, c] = at
            at += k
    order = np.empty(n, np.int64)
    Xo = np.empty((n, 3))
    for p in prange(n_parts):
        for i in range(p * n // n_parts, (p + 1) * n // n_parts):
            q = counts[p, key[i]]
            order[q] = i
            Xo[q, 0] = X[i, 0]
            Xo[q, 1] = X[i, 1]
            Xo[q, 2] = X[i, 2]
            counts[p, key[i]] = q + 1
    return order, Xo


@njit(cache=True, parallel=True, error_model="numpy")
def _score(X, means, alp, inv_sig, logc, grid, tail, out):
    """``out[i] = log p(X[i])``, in chunks of interleaved blocks (:func:`~cimloc.maps.kernels._block_range`).

    A block's points are evaluated in batches: passes 1-2 point by point, their terms one after
    the other in ``buf``, then pass 3 on all of them at once (long vector loops instead of a
    short one a point), then each point's sum in order (:func:`_flush`)."""
    n = out.shape[0]
    m = means.shape[0]
    origin, inv_cell, dims, start, items, all_items, log_floor = grid
    t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, skip = tail
    n_all = all_items.shape[0]
    cap = max(BATCH_TERMS, m)
    n_chunks = max(1, min(n // 256, 64))
    n_blocks = (n + BLOCK - 1) // BLOCK
    for c in prange(n_chunks):
        w = np.empty((4, m + LANES))
        buf = np.zeros((5, cap + 2 * LANES))
        soas = np.empty((10, 10, m + LANES))
        _load(means, alp, inv_sig, logc, all_items, 0, m, soas, 9)
        loaded = np.full(9, -1, np.int64)
        logs = np.log(np.arange(m + 1).astype(np.float64))
        tops, ends, again = np.empty(BLOCK), np.empty(BLOCK, np.int64), np.empty(BLOCK, np.bool_)
        one = np.zeros((5, m + 2 * LANES))
        for b in range(c, n_blocks, n_chunks):
            i0, i1 = _block_range(b, n)
            p0 = i0  # the batch: points p0:i, their terms buf[:, :k]
            k = 0
            for i in range(i0, i1 + 1):
                if i == i1 or k + m > cap:
                    # fmt: off
                    _flush(X, p0, i, i0, (w, buf, one, tops, ends, again, k), out, means, alp, inv_sig, logc,
                           origin, inv_cell, dims, start, items, n_all, log_floor, t_origin, t_inv_cell, t_dims,
                           t_start, t_items, t_log_ub, soas, loaded, skip)
                    # fmt: on
                    p0 = i
                    k = 0
                if i < i1:
                    # fmt: off
                    tops[i - i0], k, again[i - i0] = _point_terms(
                        X[i, 0], X[i, 1], X[i, 2], means, alp, inv_sig, logc, origin, inv_cell, dims, start, items,
                        n_all, log_floor, t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, soas, loaded,
                        skip, logs, w, buf, k)
                    # fmt: on
                    ends[i - i0] = k


def hmgm_score_samples(X, means, alp, inv_sig, logc, grid: tuple, tail: tuple) -> np.ndarray:
    """Per-point HMGM log-density ``log sum_j lambda_j f_j(x_i)`` (summand of eq. 12), (N,).

    ``X`` (N, 3) float64; ``alp``, ``inv_sig`` (M, 3) the widths ``alpha`` and ``1 / sigma``;
    ``logc_j = log lambda_j - log Z_j``; ``grid`` a :class:`~cimloc.maps.culling.ComponentGrid`'s
    arrays, ``tail`` a :class:`~cimloc.maps.tail_culling.TailGrid`'s (with its ``skip``).
    """
    X = np.ascontiguousarray(X, dtype=np.float64)
    n = X.shape[0]
    grid, tail = tuple(grid), tuple(tail)
    if n < ORDER_MIN:
        out = np.empty(n)
        _score(X, means, alp, inv_sig, logc, grid, tail, out)
        return out
    order, Xo = _cell_order(X, *tail[:3], max(1, get_num_threads()))
    vals = np.empty(n)
    _score(Xo, means, alp, inv_sig, logc, grid, tail, vals)
    out = np.empty(n)
    out[order] = vals
    return out


@njit(cache=True, parallel=True)
def _sum_rows(V):
    """``V.sum(axis=1)`` of a (K, N) array, each row summed in order."""
    out = np.empty(V.shape[0])
    for k in prange(V.shape[0]):
        acc = 0.0
        for i in range(V.shape[1]):
            acc += V[k, i]
        out[k] = acc
    return out


def hmgm_log_likelihood_sum(P, means, alp, inv_sig, logc, grid: tuple, tail: tuple) -> np.ndarray:
    """Eq. 12 per particle: ``sum_i log p(x_ki)`` for ``P`` (K, N, 3) -> (K,), each particle's
    log-densities (:func:`hmgm_score_samples`) summed in pixel order."""
    k_n, n_px = P.shape[0], P.shape[1]
    V = hmgm_score_samples(P.reshape(k_n * n_px, 3), means, alp, inv_sig, logc, grid, tail)
    return _sum_rows(V.reshape(k_n, n_px))
