"""The programmed columns of the card's 3-D column table, as grids the compiled kernels interpolate.

Each column gets its own grid of ``ln(I / i_ref)``: the card's table for the column's pair
shifts ``D`` (:meth:`cimloc.device.column_table.ColumnTable.combined`), cut to the nodes its
inputs can reach (``V`` over the DAC range, read at ``u = V - offset``), with the change of
the peak current from programming errors and variability added.  The kernels
(:func:`cimloc.cim.direct_kernels.direct_grid_kernel`,
:func:`cimloc.cim.table_kernels.build_grid_table_kernel`) interpolate it trilinearly, as
:meth:`~cimloc.device.column_table.ColumnTable.log_current` does.
"""

from __future__ import annotations

import math

import numpy as np

from cimloc.device.column_table import table_features

__all__ = ["grid_columns", "table_offsets"]


def table_offsets(card, D_V, mu_V, i0_A):
    """Where each column reads the card's column table, and its ln current shift: ``(offset_V (C, 3), ln_shift (C,))``.

    A column programmed by ``D`` whose centre ``mu_V`` and peak current ``i0_A`` were moved
    by programming errors and variability (:func:`cimloc.cim.array.vary_columns`) away from
    the card's nominal ``programmed_mu(D)`` and ``column_i0_A exp(ln_ipeak_shift(D))`` is
    the nominal column translated by that move and scaled by that change.
    """
    D = np.asarray(D_V, dtype=float)
    offset = D + (np.asarray(mu_V, dtype=float) - card.programmed_mu(D))
    ln_shift = np.log(np.asarray(i0_A, dtype=float)) - (math.log(float(card.column_i0_A)) + card.ln_ipeak_shift(D))
    return offset, ln_shift


def grid_columns(table, D_V, offset_V, ln_shift, v_lo_V: float, v_hi_V: float, i_ref_A: float):
    """Per-column grids of ``ln(I / i_ref)`` over the DAC range.

    Parameters
    ----------
    table : ColumnTable
        The card's column table.
    D_V, offset_V : numpy.ndarray, shape (C, 3)
        Each column's pair shifts (the table's correction terms) and the input offset the
        table is read at (``D`` plus the peak's move from programming errors and variability).
    ln_shift : numpy.ndarray, shape (C,)
        Change of each column's ln peak current from those errors.
    v_lo_V, v_hi_V : float
        The DAC range (V).
    i_ref_A : float
        Reference current of the kernels' sums (A).

    Returns
    -------
    grid : numpy.ndarray, shape (C, m, m, m), float32
        ``grid[c, i, j, k]`` = ln(I / i_ref) of column c at inputs ``base[c] + step (i, j, k)``.
    base : numpy.ndarray, shape (C, 3)
        Input voltage of each column's first node (V).
    inv_step : float
        1 / the grid step (1/V).
    """
    D = np.asarray(D_V, dtype=float).reshape(-1, 3)
    off = np.asarray(offset_V, dtype=float).reshape(-1, 3)
    ln_shift = np.broadcast_to(np.asarray(ln_shift, dtype=float), (len(D),))
    n, step, lo = table.n, table.step_V, table.lo_V
    m = min(n, int(math.ceil((v_hi_V - v_lo_V) / step - 1e-9)) + 2)
    first = np.clip(np.floor((v_lo_V - off - lo) / step + 1e-9).astype(np.int64), 0, n - m)
    reach_lo = lo + first * step + off  # beyond the table (shifts over +-0.5 V) the outermost cells extrapolate
    coef = table.coefficients
    f = table_features(D)  # (C, T)
    grid = np.empty((len(D), m, m, m), dtype=np.float32)
    ln_ref = math.log(i_ref_A)
    for c in range(len(D)):
        fx, fy, fz = first[c]
        sub = coef[:, fx : fx + m, fy : fy + m, fz : fz + m]
        grid[c] = np.tensordot(f[c], sub, axes=(0, 0)) + (ln_shift[c] - ln_ref)
    return grid, reach_lo, 1.0 / step
