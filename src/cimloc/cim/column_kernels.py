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

__all__ = ["axis_factor_nb", "column_axis_factor_nb", "column_current_nb"]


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
