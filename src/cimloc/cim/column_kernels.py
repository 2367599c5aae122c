"""The column model of the compiled evaluation paths: one input's factor and one column's current.

Both paths of the array (:mod:`cimloc.cim.direct_kernels`, :mod:`cimloc.cim.table_kernels`)
call these scalar kernels and add the column currents in the same order with the same
arithmetic, so the lookup table holds exactly the ADC code the direct path computes.

Precision: each axis factor ``exp(g)`` is evaluated in float64 and rounded to float32;
column currents are summed in float32 in units of a reference current ``i_ref`` (the
card's ``I0``), which keeps the numbers near 1 and lets the table build run on twice the
SIMD lanes.  The relative rounding of a sum of C columns is below ``C * 6e-8``, far under
the log-ADC's step (``ln C / 2^N``, 0.054 nats at 8 bits, 2e-4 at 16 bits).  The TIA and
the ADC work in float64 on that sum.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cimloc.device.sided import sided_exponent_nb

__all__ = [
    "axis_factor_nb",
    "column_axis_factor_nb",
    "column_current_nb",
    "grid_cell_nb",
    "grid_bilinear_nb",
    "grid_column_current_nb",
    "grid_lerp_nb",
    "exp_nb",
    "POW2",
]


@njit(cache=True, inline="always", error_model="numpy")
def axis_factor_nb(v, mu, sigma_lo, sigma_hi, alpha_lo, alpha_hi):
    """``exp(g(v - mu))`` of one input of a column (dimensionless), ``g`` the exponent of eq. 10 with the widths
    of the side of the peak ``v`` lies on (:func:`cimloc.device.sided.sided_exponent_nb`; eq. 10 itself when the
    two sides' widths are equal)."""
    return np.exp(sided_exponent_nb(v - mu, sigma_lo, sigma_hi, alpha_lo, alpha_hi))


@njit(cache=True, inline="always", error_model="numpy")
def column_axis_factor_nb(v, c, a, mu, sig, sig_hi, alp, alp_hi):
    """:func:`axis_factor_nb` of input ``a`` of column ``c``, its centre and widths read from the (C, 3) arrays."""
    return axis_factor_nb(v, mu[c, a], sig[c, a], sig_hi[c, a], alp[c, a], alp_hi[c, a])


@njit(cache=True, inline="always", error_model="numpy")
def column_current_nb(i0, fx, fy, fz, leak):
    """Column current from its three axis factors: eq. 11, ``I0 / sum_a exp(g_a)``, plus its leakage floor.

    ``leak`` is the column's floor current (the device card's ``leak_A``) in the units of ``i0``.

    Separable form of :func:`cimloc.maps.hmg.log_hmg` (``I = I0 exp(log_hmg)``, tested
    equal), written so the table build can reuse ``fx + fy`` across the z codes.
    """
    return i0 / ((fx + fy) + fz) + leak


@njit(cache=True, inline="always", error_model="numpy")
def grid_cell_nb(v, base, inv_step, m):
    """Cell and weight of input ``v`` on a column's grid of ``m`` nodes from ``base`` (V), ``1 / inv_step`` apart.

    Returns ``(i, w)``: the cell's first node, clamped to ``0 .. m - 2`` (outside the grid the outermost cell is
    extrapolated), and ``w = pos - i`` for ``pos = (v - base) * inv_step``.
    """
    pos = (v - base) * inv_step
    i = np.int64(np.floor(pos))
    if i < 0:
        i = np.int64(0)
    elif i > m - 2:
        i = np.int64(m - 2)
    return i, pos - np.float64(i)


@njit(cache=True, inline="always", error_model="numpy")
def grid_bilinear_nb(S, c, ix, wx, iy, wy, kz):
    """Bilinear interpolation in (x, y) of column ``c``'s grid ``S (C, m, m, m)`` at z node ``kz`` (float64)."""
    s00 = np.float64(S[c, ix, iy, kz])
    s10 = np.float64(S[c, ix + 1, iy, kz])
    s01 = np.float64(S[c, ix, iy + 1, kz])
    s11 = np.float64(S[c, ix + 1, iy + 1, kz])
    c0 = s00 + wx * (s10 - s00)
    c1 = s01 + wx * (s11 - s01)
    return c0 + wy * (c1 - c0)


#: 2^k for k = -1022 .. 1023 (float64), the scale of :func:`exp_nb`.
POW2 = np.ldexp(1.0, np.arange(-1022, 1024))


@njit(cache=True, inline="always", error_model="numpy")
def exp_nb(x):
    """``exp(x)`` to a relative 3e-10 (far below float32's 6e-8) in arithmetic that vectorizes (the table build's
    inner loop; the library's ``exp`` is a call per element): ``x = k ln 2 + r``, ``|r| <= ln 2 / 2``, a degree-8
    Taylor polynomial of ``exp(r)`` times ``2^k`` from :data:`POW2`.  ``x`` is clamped to +-700."""
    x = min(max(x, -700.0), 700.0)
    kf = np.float64(np.int32(x * 1.4426950408889634 + 1024.5)) - 1024.0
    r = (x - kf * 0.693147180369123816490) - kf * 1.90821492927058770002e-10
    p = 1.0 + r * (
        1.0
        + r
        * (
            0.5
            + r
            * (
                1.0 / 6.0
                + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0 + r * (1.0 / 40320.0)))))
            )
        )
    )
    return p * POW2[np.int32(kf) + 1022]


@njit(cache=True, inline="always", error_model="numpy")
def grid_lerp_nb(l0, l1, wz):
    """The ln current between a grid column's two z nodes ``l0``, ``l1`` at weight ``wz`` (float64)."""
    return l0 + wz * (l1 - l0)


@njit(cache=True, inline="always", error_model="numpy")
def grid_column_current_nb(ln_i, leak):
    """A grid column's current (float32, units of the reference current) from its interpolated ln current ``ln_i``
    (:func:`grid_bilinear_nb` at the two z nodes, then :func:`grid_lerp_nb`): :func:`exp_nb`, plus ``leak``."""
    return np.float32(exp_nb(ln_i)) + leak
