"""Spatial culling of mixture components: a uniform grid of cells, each listing the components
that can matter there.

The bound
---------
Every component ``j`` gets an axis-aligned box ``|x_a - mu_ja| <= R_ja`` outside which its
weighted density ``lambda_j f_j(x)`` is below an absolute threshold ``tau`` (a density,
1/m^3).  A point looks up the grid cell it falls in and evaluates only the components
whose boxes overlap that cell; every component it skips is outside its box there.  So
for every point

    0 <= p(x) - p_culled(x) <= n_skipped(x) * tau <= M * tau.

A point whose culled density is below ``M tau / REL_BOUND`` (where that absolute bound
would not be small relative to it), and a point outside the union of all boxes, is
evaluated with all components.  So for every point

    0 <= log p(x) - log p_culled(x) <= log1p(REL_BOUND) ~ 1e-8,

responsibilities change by at most ``REL_BOUND`` in absolute value, and no point is ever
given ``-inf``.

``tau`` is set from the dimensionless ``cull_tol`` as ``tau = cull_tol / V`` with ``V`` the
volume of the bounding box of the training points, i.e. ``cull_tol`` times the density of
a uniform distribution over the map; ``cull_tol = 0`` turns culling off (every cell lists
every component).

The radii come from each model's own tail bound:

- HMGM (eq. 11): ``log_hmg <= -max_a g_a`` because a log-sum-exp is at least its largest
  term, so ``lambda_j f_j < tau`` once one axis has ``g_a(d_a) > G_j = log(lambda_j / (Z_j tau))``,
  i.e. ``|d_a| > R_ja = D_a(G_j)`` with :func:`~cimloc.maps.normalizer.hmg_inverse_exponent`.
- GMM: the Mahalanobis distance is at least ``d_a^2 / Sigma_aa`` for every single axis,
  so ``R_ja = sqrt(2 G_j Sigma_j,aa)`` with ``G_j = log(lambda_j N_j(mu_j) / tau)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["ComponentGrid", "build_grid", "cell_coords", "cell_range", "cull_threshold"]

REL_BOUND = 1e-8
_MAX_CELLS = 1 << 18
_MAX_ITEMS = 1 << 24


@dataclass(frozen=True)
class ComponentGrid:
    """Cells of a uniform grid with the components that may exceed ``tau`` in each.

    Attributes
    ----------
    origin : (3,) float64, metres
    inv_cell : (3,) float64, 1/m (0 on a degenerate axis)
    dims : (3,) int64, cells per axis (all 0 when culling is off)
    start : (n_cells + 1,) int64, CSR offsets into ``items``
    items : (n_items,) int32, component indices
    all_items : (M,) int32, ``0..M-1``, used for points outside the grid or culling off
    log_floor : float, ``log(M tau / REL_BOUND)``: below it a point is evaluated exhaustively
    """

    origin: np.ndarray
    inv_cell: np.ndarray
    dims: np.ndarray
    start: np.ndarray
    items: np.ndarray
    all_items: np.ndarray
    log_floor: float

    @property
    def arrays(self):
        """The tuple passed to the compiled kernels."""
        return (self.origin, self.inv_cell, self.dims, self.start, self.items, self.all_items, self.log_floor)


def cull_threshold(cull_tol: float, bounds: np.ndarray) -> float:
    """Absolute density threshold ``tau = cull_tol / V`` (1/m^3), ``V`` the bounding-box volume.

    Parameters
    ----------
    cull_tol : float
        Dimensionless tolerance (``0`` disables culling).
    bounds : (2, 3) array
        Bounding box of the training points (m); degenerate sides count as 1 mm.
    """
    side = np.maximum(np.asarray(bounds[1]) - np.asarray(bounds[0]), 1e-3)
    return float(cull_tol) / float(np.prod(side))


@njit(cache=True)
def _fill(lo_idx, hi_idx, dims):
    m = lo_idx.shape[0]
    n_cells = dims[0] * dims[1] * dims[2]
    counts = np.zeros(n_cells + 1, np.int64)
    for j in range(m):
        for i in range(lo_idx[j, 0], hi_idx[j, 0] + 1):
            for k in range(lo_idx[j, 1], hi_idx[j, 1] + 1):
                base = (i * dims[1] + k) * dims[2]
                for l in range(lo_idx[j, 2], hi_idx[j, 2] + 1):
                    counts[base + l + 1] += 1
    start = np.cumsum(counts)
    items = np.empty(start[-1], np.int32)
    pos = start[:-1].copy()
    for j in range(m):
        for i in range(lo_idx[j, 0], hi_idx[j, 0] + 1):
            for k in range(lo_idx[j, 1], hi_idx[j, 1] + 1):
                base = (i * dims[1] + k) * dims[2]
                for l in range(lo_idx[j, 2], hi_idx[j, 2] + 1):
                    c = base + l
                    items[pos[c]] = j
                    pos[c] += 1
    return start, items


def _off(m: int) -> ComponentGrid:
    return ComponentGrid(
        np.zeros(3),
        np.zeros(3),
        np.zeros(3, np.int64),
        np.zeros(1, np.int64),
        np.zeros(0, np.int32),
        np.arange(m, dtype=np.int32),
        -np.inf,
    )


def build_grid(means: np.ndarray, radii: np.ndarray, tau: float, cell_fraction: float = 1.0) -> ComponentGrid:
    """Grid over the union of the component boxes ``[mu_j - R_j, mu_j + R_j]``.

    Parameters
    ----------
    means : (M, 3) float64, metres
    radii : (M, 3) float64, metres; ``inf`` anywhere turns culling off.
    tau : float, the threshold (1/m^3) the radii were made for.
    cell_fraction : float
        Cell side as a fraction of the median box side (> 0).  Smaller cells list fewer
        components per point (a cell lists every box it touches, and a box of side ``2R``
        touches a volume up to ``(2R + cell)^3``) for more cells and listed items.

    Returns
    -------
    ComponentGrid
        The cell size per axis is ``cell_fraction`` times the median box side (at 1, a
        box spans about two cells), at least 1/64 of the grid's extent, enlarged when
        needed to keep at most 2^18 cells and 2^24 listed items.
    """
    m = means.shape[0]
    if m == 0 or not np.all(np.isfinite(radii)):
        return _off(m)
    lo = means - radii
    hi = means + radii
    g_lo = lo.min(axis=0)
    g_hi = hi.max(axis=0)
    extent = np.maximum(g_hi - g_lo, 1e-9)
    cell = np.maximum(float(cell_fraction) * np.median(2.0 * radii, axis=0), extent / 64.0)
    cell = np.maximum(cell, extent / 1e6)
    for _ in range(64):
        dims = np.maximum(np.ceil(extent / cell).astype(np.int64), 1)
        spans = np.floor((hi - g_lo) / cell) - np.floor((lo - g_lo) / cell) + 1
        n_items = float(np.prod(np.minimum(spans, dims), axis=1).sum())
        if np.prod(dims) <= _MAX_CELLS and n_items <= _MAX_ITEMS:
            break
        cell = cell * 1.25
    if np.prod(dims) > _MAX_CELLS or n_items > _MAX_ITEMS:  # pathological: every box covers everything
        return _off(m)
    inv_cell = 1.0 / cell
    lo_idx = np.clip(np.floor((lo - g_lo) * inv_cell), 0, dims - 1).astype(np.int64)
    hi_idx = np.clip(np.floor((hi - g_lo) * inv_cell), 0, dims - 1).astype(np.int64)
    start, items = _fill(lo_idx, hi_idx, dims)
    return ComponentGrid(
        g_lo.astype(np.float64),
        inv_cell,
        dims,
        start,
        items,
        np.arange(m, dtype=np.int32),
        float(np.log(m * tau / REL_BOUND)),
    )


@njit(cache=True, inline="always")
def cell_coords(x0, x1, x2, origin, inv_cell, dims):
    """``(i, k, l, inside)``: the point's cell indices, ``inside=False`` off the grid (or culling off)."""
    if dims[0] == 0:
        return 0, 0, 0, False
    i = int(np.floor((x0 - origin[0]) * inv_cell[0]))
    k = int(np.floor((x1 - origin[1]) * inv_cell[1]))
    l = int(np.floor((x2 - origin[2]) * inv_cell[2]))
    if i < 0 or k < 0 or l < 0 or i >= dims[0] or k >= dims[1] or l >= dims[2]:
        return 0, 0, 0, False
    return i, k, l, True


@njit(cache=True, inline="always")
def cell_range(x0, x1, x2, origin, inv_cell, dims, start):
    """``(lo, hi, inside)``: CSR range of the point's cell, ``inside=False`` off the grid."""
    i, k, l, inside = cell_coords(x0, x1, x2, origin, inv_cell, dims)
    if not inside:
        return 0, 0, False
    c = (i * dims[1] + k) * dims[2] + l
    return start[c], start[c + 1], True
