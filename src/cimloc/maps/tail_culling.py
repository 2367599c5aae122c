"""Culling of HMGM components for points anywhere, relative to the point's largest term.

The absolute culling of :mod:`cimloc.maps.culling` drops components below a density
``tau``; where a point's whole density is near or below that (free space, and everywhere
off the map), it has to evaluate every component.  A particle in free space projects most
of its pixels there, so the first frames of global localization spent most of their time
in that exhaustive sum.

This grid bounds each component *relative to the others*.  A point's exact sum keeps the
terms within ``SKIP`` of its largest exponent (:func:`cimloc.maps.kernels._hmgm_logs`,
:mod:`cimloc.maps.hmgm_likelihood`):

    u_j(x) = logc_j - max_a g_ja(|d_a|),   U(x) = max_j u_j(x),   kept: u_j(x) - U(x) > -SKIP,

with eq. 10's exponent ``g`` increasing in ``|d_a|``.  Over a cell (a box) ``u_j`` is
largest where each ``|d_a|`` is smallest and smallest where each is largest (the axes are
independent), both by one eq. 10 per axis.  A cell lists component ``j`` unless
``max_x u_j(x) < max_i min_x u_i(x) - SKIP``: a component it leaves out has, at every point
of the cell, ``u_j(x) < U(x) - SKIP``, a term the exact sum drops (the kernels' division-free
first pass drops it or evaluates it to an exact 0).  The component with the largest
``u`` at a point is always listed, so the terms summed, their order (ascending component
index) and every float operation on them are those of the exhaustive sum: the result
equals the exhaustive evaluation bit for bit.  Cells are enlarged by a relative 1e-9 and
the test has a margin of 1e-6 nats, so rounding in the point's cell index or in eq. 10
cannot break that.  (The division-free bounds ``(|d| - alpha) / sigma <= g <= |d| / sigma``
that the lists were first built from left 13% more items on scene 03's map.)

The grid covers the components' means' bounding box padded on every side by its largest
side (points beyond are evaluated exhaustively), with cubic cells of about
``CELL_SIGMAS`` times the smallest ``sigma`` (a list's slack over the point-wise test is
about the cell's side over ``sigma``), enlarged to keep at most ``2^18`` cells and ``2^24``
listed items.  Lists are built coarse-to-fine: a block of cells scans only the components
its own (valid, larger) block lists.

Each cell also keeps an upper bound of ``log p`` over it (``log p <= log sum_j exp(u_j)``:
the listed components' ``max_x u_j`` and the left-out ones' common bound); a point whose
cell's bound is below the absolute culling's floor would fall below it anyway, and goes
straight to its tail list.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

__all__ = ["TailGrid", "build_tail_grid", "eq10_exponent", "tail_cell", "tail_off"]

#: Cell side in units of the smallest ``sigma``: a list holds the components within about
#: ``SKIP + CELL_SIGMAS`` nats of the largest term's bound.
CELL_SIGMAS = 16.0
#: Padding of the means' bounding box on every side, as a fraction of its largest side.
PAD_FRACTION = 1.0
_MAX_CELLS = 1 << 18
_MAX_ITEMS = 1 << 24
_BLOCK = 4  # cells per block side in the coarse pass
_MARGIN = 1e-6  # nats: keeps a component whose bounds are within rounding of the cut
_GROW = 1e-9  # relative enlargement of a cell
_FMAX = float(np.finfo(np.float64).max)
_DEN_MIN = 1e-300  # alpha + |d| floor, as in the likelihood kernels
_SKIP = 36.04  # the kernels' SKIP (cimloc.maps.kernels imports this module, not the reverse)


@dataclass(frozen=True)
class TailGrid:
    """Cells of a uniform grid with the components that can be within ``SKIP`` of a point's largest term.

    Attributes
    ----------
    origin : (3,) float64, metres
    inv_cell : (3,) float64, 1/m
    dims : (3,) int64, cells per axis (all 0 when off)
    start : (n_cells + 1,) int64, CSR offsets into ``items``
    items : (n_items,) int32, component indices, ascending in every cell
    log_ub : (n_cells,) float64, an upper bound of ``log p(x)`` over the cell (1/m^3)
    skip : float, nats: a cell leaves out the components whose bound is more than ``skip``
        below its largest lower bound, and the kernels drop terms that far below a point's
        largest: :data:`_SKIP` for the exact sum, larger tolerances by
        :func:`cimloc.maps.kernels.skip_for_rtol`
    """

    origin: np.ndarray
    inv_cell: np.ndarray
    dims: np.ndarray
    start: np.ndarray
    items: np.ndarray
    log_ub: np.ndarray
    skip: float = _SKIP

    @property
    def arrays(self):
        """The tuple passed to the compiled kernels."""
        return (self.origin, self.inv_cell, self.dims, self.start, self.items, self.log_ub, float(self.skip))


def tail_off(skip: float = _SKIP) -> TailGrid:
    """A grid with no cells: every point is evaluated with all components (``skip`` as in :class:`TailGrid`)."""
    z = np.zeros(3)
    return TailGrid(z, z, np.zeros(3, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int32), np.zeros(0), skip)


@njit(cache=True, inline="always", error_model="numpy")
def eq10_exponent(d, inv_s, al):
    """Eq. 10's exponent ``(|d| / (al + |d|)) (|d| / s)`` from ``inv_s = 1 / s``, branch-free, increasing in
    ``|d|``: the one form of it the tail lists and the likelihood kernels (:mod:`cimloc.maps.hmgm_likelihood`)
    share, so that a list drops exactly the terms the kernels would (as
    :func:`~cimloc.maps.hmg.gaussian_like_exponent_inv_nb`, without its branches)."""
    ad = abs(d)
    return min((ad * (1.0 / max(al + ad, _DEN_MIN))) * (ad * inv_s), _FMAX)


@njit(cache=True, inline="always", error_model="numpy")
def _box_lists(lo, hi, means, alp, inv_sig, logc, cand, n_cand, out, ubs, skip):
    """Components of ``cand[:n_cand]`` that the box ``[lo, hi]`` lists, into ``out`` (their bounds
    into ``ubs``); returns their count and an upper bound of ``log p`` over the box:
    ``log(sum_listed exp(ub_j) + M exp(big - SKIP))``, the components left out each below the last term."""
    m_all = means.shape[0]
    big = -np.inf
    for t in range(n_cand):  # the largest over components of each one's least u over the box
        j = cand[t]
        f0 = eq10_exponent(max(abs(lo[0] - means[j, 0]), abs(hi[0] - means[j, 0])), inv_sig[j, 0], alp[j, 0])
        f1 = eq10_exponent(max(abs(lo[1] - means[j, 1]), abs(hi[1] - means[j, 1])), inv_sig[j, 1], alp[j, 1])
        f2 = eq10_exponent(max(abs(lo[2] - means[j, 2]), abs(hi[2] - means[j, 2])), inv_sig[j, 2], alp[j, 2])
        lb = logc[j] - max(f0, max(f1, f2))
        if lb > big:
            big = lb
    cut = big - skip - _MARGIN
    n = 0
    top = big - skip  # every component left out is below it
    for t in range(n_cand):
        j = cand[t]
        d0 = max(0.0, max(lo[0] - means[j, 0], means[j, 0] - hi[0]))
        d1 = max(0.0, max(lo[1] - means[j, 1], means[j, 1] - hi[1]))
        d2 = max(0.0, max(lo[2] - means[j, 2], means[j, 2] - hi[2]))
        n0 = eq10_exponent(d0, inv_sig[j, 0], alp[j, 0])
        near = max(n0, max(eq10_exponent(d1, inv_sig[j, 1], alp[j, 1]), eq10_exponent(d2, inv_sig[j, 2], alp[j, 2])))
        ub = logc[j] - near
        if ub >= cut:
            out[n] = j
            ubs[n] = ub
            top = max(top, ub)
            n += 1
    s = m_all * np.exp(big - skip - top)
    for t in range(n):
        s += np.exp(ubs[t] - top)
    return n, top + np.log(s)


@njit(cache=True, inline="always")
def _axis_box(a, c, origin, cell, span, lo, hi):
    e = _GROW * (cell[a] * span + abs(origin[a]) + 1.0)
    lo[a] = origin[a] + c * cell[a] - e
    hi[a] = origin[a] + (c + span) * cell[a] + e


@njit(cache=True, inline="always")
def _cell_box(i, k, l, origin, cell, span, lo, hi):
    """The box of ``span`` cells from cell ``(i, k, l)``, enlarged by :data:`_GROW`."""
    _axis_box(0, i, origin, cell, span, lo, hi)
    _axis_box(1, k, origin, cell, span, lo, hi)
    _axis_box(2, l, origin, cell, span, lo, hi)


@njit(cache=True, parallel=True)
def _lists(means, alp, inv_sig, logc, origin, cell, dims, skip, fill, start, items, log_ub):
    """Per cell, count (``fill=False``) or write (``fill=True``, at ``start``) its listed components.

    Blocks of ``_BLOCK^3`` cells run in parallel; each block lists its candidates once, and
    its cells scan only those.
    """
    m = means.shape[0]
    nb0 = (dims[0] + _BLOCK - 1) // _BLOCK
    nb1 = (dims[1] + _BLOCK - 1) // _BLOCK
    nb2 = (dims[2] + _BLOCK - 1) // _BLOCK
    counts = np.zeros(dims[0] * dims[1] * dims[2], np.int64)
    all_j = np.arange(m).astype(np.int32)
    for b in prange(nb0 * nb1 * nb2):
        bi = b // (nb1 * nb2)
        bk = (b // nb2) % nb1
        bl = b % nb2
        lo = np.empty(3)
        hi = np.empty(3)
        block = np.empty(m, np.int32)
        own = np.empty(m, np.int32)
        ubs = np.empty(m)
        _cell_box(bi * _BLOCK, bk * _BLOCK, bl * _BLOCK, origin, cell, _BLOCK, lo, hi)
        n_block = _box_lists(lo, hi, means, alp, inv_sig, logc, all_j, m, block, ubs, skip)[0]
        for i in range(bi * _BLOCK, min(dims[0], (bi + 1) * _BLOCK)):
            for k in range(bk * _BLOCK, min(dims[1], (bk + 1) * _BLOCK)):
                for l in range(bl * _BLOCK, min(dims[2], (bl + 1) * _BLOCK)):
                    _cell_box(i, k, l, origin, cell, 1, lo, hi)
                    n, bound = _box_lists(lo, hi, means, alp, inv_sig, logc, block, n_block, own, ubs, skip)
                    c = (i * dims[1] + k) * dims[2] + l
                    counts[c] = n
                    if fill:
                        items[start[c] : start[c] + n] = own[:n]
                        log_ub[c] = bound
    return counts


def build_tail_grid(
    means: np.ndarray,
    alp: np.ndarray,
    inv_sig: np.ndarray,
    logc: np.ndarray,
    pad_fraction: float = PAD_FRACTION,
    skip: float = _SKIP,
) -> TailGrid:
    """The grid of an HMGM's components (module docstring).

    Parameters
    ----------
    means : (M, 3) float64, metres
    alp, inv_sig : (M, 3) float64, the eq. 10 widths ``alpha`` (m) and ``1 / sigma`` (1/m)
    logc : (M,) float64, ``log lambda_j - log Z_j``
    skip : float, nats
        How far below a cell's largest lower bound a component may be left out:
        :data:`_SKIP` (the exact sum) or a tolerance's (:func:`cimloc.maps.kernels.skip_for_rtol`).

    Returns
    -------
    TailGrid
        Off (:func:`tail_off`) when there are no components, a width is not finite, or the
        lists would not fit the cell and item budgets.
    """
    m = means.shape[0]
    if m == 0 or not (np.all(np.isfinite(inv_sig)) and np.all(np.isfinite(alp)) and np.all(np.isfinite(logc))):
        return tail_off(skip)
    box_lo, box_hi = means.min(axis=0), means.max(axis=0)
    pad = pad_fraction * float(np.max(box_hi - box_lo))
    origin = box_lo - pad
    extent = np.maximum(box_hi - box_lo + 2.0 * pad, 1e-9)
    side = max(CELL_SIGMAS / float(np.max(inv_sig)), float(np.max(extent)) / 512.0)
    for _ in range(64):
        dims = np.maximum(np.ceil(extent / side).astype(np.int64), 1)
        if np.prod(dims) <= _MAX_CELLS:
            break
        side *= 1.25
    cell = np.full(3, side)
    args = (means, alp, inv_sig, logc, origin, cell, dims, float(skip))
    counts = _lists(*args, False, np.zeros(1, np.int64), np.zeros(0, np.int32), np.zeros(0))
    if counts.sum() > _MAX_ITEMS:
        return tail_off(skip)
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    items = np.empty(int(start[-1]), np.int32)
    log_ub = np.empty(counts.size)
    _lists(*args, True, start, items, log_ub)
    return TailGrid(origin.astype(np.float64), 1.0 / cell, dims, start, items, log_ub, float(skip))


@njit(cache=True, inline="always")
def tail_cell(x0, x1, x2, origin, inv_cell, dims):
    """The point's cell, ``-1`` off the grid (or NaN)."""
    f0 = (x0 - origin[0]) * inv_cell[0]
    f1 = (x1 - origin[1]) * inv_cell[1]
    f2 = (x2 - origin[2]) * inv_cell[2]
    if not (0.0 <= f0 < dims[0] and 0.0 <= f1 < dims[1] and 0.0 <= f2 < dims[2]):
        return -1
    return (int(f0) * dims[1] + int(f1)) * dims[2] + int(f2)
