"""The HMGM likelihood paths: per-point log-densities (eq. 11-12) and their per-particle sums.

The global mode's first frames evaluate 20,000 particles x 32 pixels, most of them in free
space, where a point's density is a sum of some 15 linear tails of eq. 10 within ``SKIP``
nats of the largest (on a 256-component map of scene 03, out of some 40 its tail-grid cell
lists), each with three divisions and up to three exponentials.  The scalar loop of
:func:`cimloc.maps.kernels._hmgm_logs` spent about half its time in the C library's ``exp``,
one call at a time.  Here a point is evaluated in passes over short arrays that the
compiler turns into vector instructions (8 float64 lanes):

0. the parameters of its cell's components, copied into contiguous rows (:func:`_load`,
   once per run of points in the same cell: the points come in cell order), so the passes
   read them with vector loads instead of one gather per component and field;
1. eq. 10 on every axis of every candidate: ``u_j = logc_j - max_a g_a`` and the axis gaps
   ``g_a - max_a g_a``, and ``U = max_j u_j``;
2. the candidates with ``u_j - U > -skip``, copied in ascending order without a branch;
3. each term ``exp(u_j - U) / sum_a exp(g_a - max g)`` (axis gaps ``<= -SKIP`` are 0, as in
   the EM kernel; the largest axis's gap is 0 and costs no exponential), by
   :func:`exp_nonpositive`, then summed in order: ``log p = U + log sum``.

Every pass runs over a whole number of :data:`LANES` (the entries past the candidates repeat
the last one and are masked out): a pass of 15 terms otherwise runs 7 of them in the
compiler's scalar remainder loop, where :func:`exp_nonpositive` costs 8x its vector time.

The terms kept, their order and every operation on them are those of
:func:`~cimloc.maps.kernels._hmgm_logs` but the exponential: that kernel first discards
candidates by division-free bounds (``ub_j < cut``), which only drops terms with
``u_j - U <= -skip`` (``ub_j >= u_j`` and ``cut <= U - skip``), and keeps the largest; here
every listed candidate's ``u_j`` is evaluated (cheaper, in vector lanes, than the bounds
and their compaction), so the set summed is the same.  The tail grid of
:mod:`cimloc.maps.tail_culling` therefore still gives the exhaustive sum bit for bit, and the
tolerance ``skip`` of :func:`~cimloc.maps.kernels.skip_for_rtol` keeps its one-sided bound;
:func:`exp_nonpositive` is within one unit in the last place of NumPy's ``exp`` on
``[-60, 0]`` (tested), so every density is the exact mixture sum to float rounding.

Points: the absolute culling grid's list first, the tail grid's list below its floor (the
rule of :func:`~cimloc.maps.kernels._hmgm_point`); from :data:`ORDER_MIN` points on they are
evaluated in the order of their tail-grid cells (:func:`_cell_order`), which changes no bit.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir as llvm_ir
from numba import njit, prange, types
from numba.extending import intrinsic

from cimloc.maps.culling import cell_coords
from cimloc.maps.kernels import BLOCK, SKIP, _block_range
from cimloc.maps.tail_culling import eq10_exponent, tail_cell

__all__ = ["ORDER_MIN", "exp_nonpositive", "hmgm_log_likelihood_sum", "hmgm_score_samples"]

_FMAX = float(np.finfo(np.float64).max)
_LN2_HI = 0.693145751953125  # 17 significant bits: k * _LN2_HI is exact for the k used here
_LN2_LO = 1.42860682030941723212e-06  # ln 2 - _LN2_HI
_INV_LN2 = 1.4426950408889634074
_EXP_MIN = -60.0  # arguments below are clamped (they are masked out by the callers)

#: Points from which the likelihood paths evaluate in the tail grid's cell order.
ORDER_MIN = 4096
#: The vector width (float64 lanes of AVX-512) every pass of :func:`_logp` is padded to.
LANES = 8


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
    return p * _pow2(int(kf))


@intrinsic
def _f64_bits(typingctx, bits):
    """The float64 whose IEEE bits are the int64 ``bits`` (a no-op cast, vectorizes)."""
    if not isinstance(bits, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], llvm_ir.DoubleType())

    return types.float64(types.int64), codegen


@njit(cache=True, inline="always")
def _pow2(k):
    """``2^k`` exactly for ``-1022 <= k <= 1023``, from its exponent bits."""
    return _f64_bits(np.int64(k + 1023) << 52)


@njit(cache=True, inline="always")
def _load(means, alp, inv_sig, logc, cand, lo, hi, soa):
    """The parameters of the components ``cand[lo:hi]`` into the rows of ``soa`` (10, >= n + LANES):
    means (0-2), ``1 / sigma`` (3-5), ``alpha`` (6-8), ``logc`` (9), padded to a whole number
    of :data:`LANES` with the last one."""
    n_pad = (hi - lo + LANES - 1) // LANES * LANES
    for t in range(n_pad):
        j = cand[min(lo + t, hi - 1)]
        soa[0, t] = means[j, 0]
        soa[1, t] = means[j, 1]
        soa[2, t] = means[j, 2]
        soa[3, t] = inv_sig[j, 0]
        soa[4, t] = inv_sig[j, 1]
        soa[5, t] = inv_sig[j, 2]
        soa[6, t] = alp[j, 0]
        soa[7, t] = alp[j, 1]
        soa[8, t] = alp[j, 2]
        soa[9, t] = logc[j]


@njit(cache=True, inline="always", error_model="numpy")
def _logp(x0, x1, x2, soa, n, w, skip):
    """``log p(x)`` of one point over the ``n`` components loaded in ``soa`` (:func:`_load`;
    module docstring); ``w`` (8, >= n + LANES) is scratch."""
    n_pad = (n + LANES - 1) // LANES * LANES
    for t in range(n_pad):  # 1. eq. 10 on every axis: u into w[0], the axis gaps into w[1:4]
        g0 = eq10_exponent(x0 - soa[0, t], soa[3, t], soa[6, t])
        g1 = eq10_exponent(x1 - soa[1, t], soa[4, t], soa[7, t])
        g2 = eq10_exponent(x2 - soa[2, t], soa[5, t], soa[8, t])
        gm = max(g0, max(g1, g2))
        w[0, t] = soa[9, t] - gm
        w[1, t] = g0 - gm
        w[2, t] = g1 - gm
        w[3, t] = g2 - gm
    top = -np.inf
    for t in range(n):
        top = max(top, w[0, t])
    k = 0
    for t in range(n):  # 2. the terms within skip of the largest, in order, into w[4:8]
        w[4, k] = w[0, t]
        w[5, k] = w[1, t]
        w[6, k] = w[2, t]
        w[7, k] = w[3, t]
        k += w[0, t] - top > -skip
    k_pad = (k + LANES - 1) // LANES * LANES
    for q in range(k, k_pad):
        w[4, q] = w[4, k - 1]
        w[5, q] = w[5, k - 1]
        w[6, q] = w[6, k - 1]
        w[7, q] = w[7, k - 1]
    for q in range(k_pad):  # 3. each term (into w[0], 0 in the padding), then their sum in order
        du = w[4, q] - top
        g0 = w[5, q]
        g1 = w[6, q]
        g2 = w[7, q]
        # one gap is 0 (the largest axis's): two exponentials, of the first and last gaps but
        # that one (a = g0 unless g0 = 0, b = g2 unless g2 = 0; the middle axis takes the other)
        ea = exp_nonpositive(max(g1 if g0 == 0.0 else g0, _EXP_MIN))
        eb = exp_nonpositive(max(g1 if g2 == 0.0 else g2, _EXP_MIN))
        e1 = ea if g0 == 0.0 else eb
        e = 1.0 if g0 == 0.0 else (ea if g0 > -SKIP else 0.0)
        e += 1.0 if g1 == 0.0 else (e1 if g1 > -SKIP else 0.0)
        e += 1.0 if g2 == 0.0 else (eb if g2 > -SKIP else 0.0)
        ex = exp_nonpositive(max(du, _EXP_MIN)) / e
        w[0, q] = ex if q < k else 0.0
    s = 0.0
    for q in range(k):
        s += w[0, q]
    return top + np.log(s)


@njit(cache=True, inline="always", error_model="numpy")
def _point(x0, x1, x2, means, alp, inv_sig, logc, grid, tail, w, soa_t, soa_a, soa_all, loaded):
    """``log p(x)``: the absolute grid's list, or the tail grid's (or all components off it)
    when the point is off the first or its density below its floor (:func:`~cimloc.maps.kernels._hmgm_point`).

    ``soa_t`` holds the components of the tail cell ``loaded[0]``, ``soa_a[s]`` those of the
    absolute grid's list from ``loaded[1 + s]`` (``s`` the parities of the cell's indices: a tail
    cell, smaller than the absolute grid's, overlaps at most two of its cells per axis, so its
    points' lists stay loaded), each loaded when a point needs another; ``soa_all`` all components."""
    origin, inv_cell, dims, start, items, all_items, log_floor = grid
    t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, t_skip = tail
    c = tail_cell(x0, x1, x2, t_origin, t_inv_cell, t_dims)
    if c < 0 or not t_log_ub[c] < log_floor - 1e-6:
        i, k, l, inside = cell_coords(x0, x1, x2, origin, inv_cell, dims)
        a = (i * dims[1] + k) * dims[2] + l
        lo, hi = (start[a], start[a + 1]) if inside else (0, 0)
        if hi > lo:
            slot = ((i & 1) * 2 + (k & 1)) * 2 + (l & 1)
            if loaded[1 + slot] != lo:
                _load(means, alp, inv_sig, logc, items, lo, hi, soa_a[slot])
                loaded[1 + slot] = lo
            lp = _logp(x0, x1, x2, soa_a[slot], hi - lo, w, t_skip)
            if not (lp < log_floor and hi - lo < all_items.shape[0]):
                return lp
    if c >= 0:
        lo, hi = t_start[c], t_start[c + 1]
        if loaded[0] != c:
            _load(means, alp, inv_sig, logc, t_items, lo, hi, soa_t)
            loaded[0] = c
        return _logp(x0, x1, x2, soa_t, hi - lo, w, t_skip)
    return _logp(x0, x1, x2, soa_all, all_items.shape[0], w, t_skip)


@njit(cache=True, parallel=True)
def _cell_keys(X, t_origin, t_inv_cell, t_dims):
    """Each point's tail-grid cell, the cell count for points off the grid (in parallel)."""
    n_cells = t_dims[0] * t_dims[1] * t_dims[2]
    key = np.empty(X.shape[0], np.int64)
    for i in prange(X.shape[0]):
        c = tail_cell(X[i, 0], X[i, 1], X[i, 2], t_origin, t_inv_cell, t_dims)
        key[i] = c if c >= 0 else n_cells
    return key


@njit(cache=True)
def _cell_order(X, t_origin, t_inv_cell, t_dims):
    """``(order, X[order])``: the points' indices sorted by their tail-grid cell (a stable
    counting sort, off-grid points last) and the points in that order.

    Points of a cell read the same list and the same components: evaluated in this order,
    the global frame's scattered pixels (particles all over the map) hit the cache instead
    of memory, and a cell's components are loaded once per run.  Identity when the grid is
    off.  The points are copied as they are placed (a sequential read), 3x faster than
    NumPy's ``X[order]`` of (N, 3) rows.
    """
    n = X.shape[0]
    n_cells = t_dims[0] * t_dims[1] * t_dims[2]
    key = _cell_keys(X, t_origin, t_inv_cell, t_dims)
    counts = np.zeros(n_cells + 2, np.int64)
    for i in range(n):
        counts[key[i] + 1] += 1
    for c in range(n_cells + 1):
        counts[c + 1] += counts[c]
    order = np.empty(n, np.int64)
    Xo = np.empty((n, 3))
    for i in range(n):
        c = key[i]
        q = counts[c]
        order[q] = i
        Xo[q, 0] = X[i, 0]
        Xo[q, 1] = X[i, 1]
        Xo[q, 2] = X[i, 2]
        counts[c] = q + 1
    return order, Xo


@njit(cache=True, parallel=True, error_model="numpy")
def _score(X, means, alp, inv_sig, logc, grid, tail, out):
    """``out[i] = log p(X[i])``, in chunks of interleaved blocks (:func:`~cimloc.maps.kernels._block_range`)."""
    n = out.shape[0]
    m = means.shape[0]
    all_items = grid[5]
    n_chunks = max(1, min(n // 256, 64))
    n_blocks = (n + BLOCK - 1) // BLOCK
    for c in prange(n_chunks):
        w = np.empty((8, m + LANES))
        soa_t = np.empty((10, m + LANES))
        soa_a = np.empty((8, 10, m + LANES))
        soa_all = np.empty((10, m + LANES))
        _load(means, alp, inv_sig, logc, all_items, 0, m, soa_all)
        loaded = np.full(9, -1, np.int64)
        for b in range(c, n_blocks, n_chunks):
            i0, i1 = _block_range(b, n)
            for i in range(i0, i1):
                out[i] = _point(
                    X[i, 0], X[i, 1], X[i, 2], means, alp, inv_sig, logc, grid, tail, w, soa_t, soa_a, soa_all, loaded
                )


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
    order, Xo = _cell_order(X, *tail[:3])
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
