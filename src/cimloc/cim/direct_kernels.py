"""Compiled direct path of the array emulator: every point through the columns of its bank, and the out-of-range floor.

Shares the scalar kernels of :mod:`cimloc.cim.converters` and :mod:`cimloc.cim.column_kernels`
with the table path (:mod:`cimloc.cim.table_kernels`), and adds the column currents in the
same order (column 0 first) with the same arithmetic (no fast-math; IEEE division without
Python's zero check, so the loops vectorize): the two paths agree bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from cimloc.cim.column_kernels import (
    column_axis_factor_nb,
    column_current_nb,
    grid_bilinear_nb,
    grid_cell_nb,
    grid_column_current_nb,
    grid_lerp_nb,
)
from cimloc.cim.converters import dac_locate_nb, dac_voltage_nb, log_adc_code_nb, nonfinite3_nb

__all__ = ["direct_kernel", "direct_grid_kernel", "floor_outside_kernel"]


@njit(cache=True, parallel=True, error_model="numpy")
def direct_kernel(
    points,
    lo,
    inv_tile,
    ntiles,
    max_code,
    v_lo,
    lsb,
    mu,
    sig,
    sig_hi,
    alp,
    alp_hi,
    i0_rel,
    leak_rel,
    i_ref,
    bank_start,
    gain,
    v_range,
    inv_ln_c,
    adc_levels,
    codes,
    currents,
    dac_clipped,
    nonfinite,
):
    """Column-by-column evaluation of every point: DAC -> columns (eq. 10-11) -> sum -> TIA -> log-ADC.

    ``sig, alp`` and ``sig_hi, alp_hi`` (C, 3) are each column's widths below and above its peak;
    ``i0_rel`` and ``leak_rel`` (float32) are each column's ``I0 / i_ref`` and floor ``/ i_ref``.
    Writes ``codes (K, N)``,
    ``currents (K, N)`` (summed column current, A), ``dac_clipped (K,)`` (points with a
    clipped coordinate, per particle) and ``nonfinite (K,)`` (points with a non-finite
    coordinate, per particle: :func:`nonfinite3_nb`, as the lookup path counts them).
    """
    K = points.shape[0]
    N = points.shape[1]
    for k in prange(K):
        nclip = 0
        nbad = 0
        for n in range(N):
            x = np.float64(points[k, n, 0])
            y = np.float64(points[k, n, 1])
            z = np.float64(points[k, n, 2])
            t0, c0, k0 = dac_locate_nb(x, lo[0], inv_tile[0], ntiles[0], max_code)
            t1, c1, k1 = dac_locate_nb(y, lo[1], inv_tile[1], ntiles[1], max_code)
            t2, c2, k2 = dac_locate_nb(z, lo[2], inv_tile[2], ntiles[2], max_code)
            bank = (t0 * ntiles[1] + t1) * ntiles[2] + t2
            vx = dac_voltage_nb(c0, v_lo, lsb)
            vy = dac_voltage_nb(c1, v_lo, lsb)
            vz = dac_voltage_nb(c2, v_lo, lsb)
            acc = np.float32(0.0)
            for col in range(bank_start[bank], bank_start[bank + 1]):
                fx = np.float32(column_axis_factor_nb(vx, col, 0, mu, sig, sig_hi, alp, alp_hi))
                fy = np.float32(column_axis_factor_nb(vy, col, 1, mu, sig, sig_hi, alp, alp_hi))
                fz = np.float32(column_axis_factor_nb(vz, col, 2, mu, sig, sig_hi, alp, alp_hi))
                acc += column_current_nb(i0_rel[col], fx, fy, fz, leak_rel[col])
            cur = np.float64(acc) * i_ref
            currents[k, n] = cur
            codes[k, n] = log_adc_code_nb(cur * gain, v_range, inv_ln_c, adc_levels)
            nclip += k0 | k1 | k2
            nbad += nonfinite3_nb(x, y, z)
        dac_clipped[k] = nclip
        nonfinite[k] = nbad


@njit(cache=True, parallel=True, error_model="numpy")
def direct_grid_kernel(
    points,
    lo,
    inv_tile,
    ntiles,
    max_code,
    v_lo,
    lsb,
    grid,
    base,
    inv_step,
    leak_rel,
    i_ref,
    bank_start,
    gain,
    v_range,
    inv_ln_c,
    adc_levels,
    codes,
    currents,
    dac_clipped,
    nonfinite,
):
    """:func:`direct_kernel` for columns given as grids of their ln current (card format 4's column table).

    ``grid (C, m, m, m)`` holds each column's ln(I / i_ref) at the nodes ``base[c] + step * (i, j, k)`` (V) of its
    inputs, ``inv_step = 1 / step``; the current at an input triple is the trilinear interpolation
    (:func:`~cimloc.cim.column_kernels.grid_bilinear_nb` at the two z nodes, then along z), exponentiated, plus
    ``leak_rel``.  Outputs as :func:`direct_kernel`.
    """
    K = points.shape[0]
    N = points.shape[1]
    m = grid.shape[1]
    for k in prange(K):
        nclip = 0
        nbad = 0
        for n in range(N):
            x = np.float64(points[k, n, 0])
            y = np.float64(points[k, n, 1])
            z = np.float64(points[k, n, 2])
            t0, c0, k0 = dac_locate_nb(x, lo[0], inv_tile[0], ntiles[0], max_code)
            t1, c1, k1 = dac_locate_nb(y, lo[1], inv_tile[1], ntiles[1], max_code)
            t2, c2, k2 = dac_locate_nb(z, lo[2], inv_tile[2], ntiles[2], max_code)
            bank = (t0 * ntiles[1] + t1) * ntiles[2] + t2
            vx = dac_voltage_nb(c0, v_lo, lsb)
            vy = dac_voltage_nb(c1, v_lo, lsb)
            vz = dac_voltage_nb(c2, v_lo, lsb)
            acc = np.float32(0.0)
            for col in range(bank_start[bank], bank_start[bank + 1]):
                ix, wx = grid_cell_nb(vx, base[col, 0], inv_step, m)
                iy, wy = grid_cell_nb(vy, base[col, 1], inv_step, m)
                iz, wz = grid_cell_nb(vz, base[col, 2], inv_step, m)
                l0 = grid_bilinear_nb(grid, col, ix, wx, iy, wy, iz)
                l1 = grid_bilinear_nb(grid, col, ix, wx, iy, wy, iz + 1)
                acc += grid_column_current_nb(grid_lerp_nb(l0, l1, wz), leak_rel[col])
            cur = np.float64(acc) * i_ref
            currents[k, n] = cur
            codes[k, n] = log_adc_code_nb(cur * gain, v_range, inv_ln_c, adc_levels)
            nclip += k0 | k1 | k2
            nbad += nonfinite3_nb(x, y, z)
        dac_clipped[k] = nclip
        nonfinite[k] = nbad


@njit(cache=True, parallel=True)
def floor_outside_kernel(points, lo, hi, top_code, codes, code_sum, low_rail, high_rail):  # pragma: no cover
    """The out-of-range floor: codes of points outside the box ``[lo, hi]`` set to 0 in place.

    Writes the per-particle sums of the resulting codes ``code_sum (K,)`` and the counts of
    codes on the ADC's rails (``low_rail``: 0, ``high_rail``: ``top_code``), in one pass.
    """
    K, N = codes.shape
    for k in prange(K):
        s = 0
        nlow = 0
        nhigh = 0
        for i in range(N):
            x = points[k, i, 0]
            y = points[k, i, 1]
            z = points[k, i, 2]
            if x < lo[0] or x > hi[0] or y < lo[1] or y > hi[1] or z < lo[2] or z > hi[2]:
                codes[k, i] = 0
            q = np.int64(codes[k, i])
            s += q
            nlow += q == 0
            nhigh += q == top_code
        code_sum[k] = s
        low_rail[k] = nlow
        high_rail[k] = nhigh
