"""The column model's exponent: eq. 10 with one width pair on each side of the peak (our extension, not the paper's).

The paper's eq. 10 (:func:`cimloc.maps.hmg.gaussian_like_exponent`) is symmetric about its
peak.  The circuit's current is not: below the peak an input's NMOS limits the stack,
above it its PMOS, and the two tails fall at different rates.  The emulator's columns
therefore take, per input ``a``, the exponent

    g_a(d) = g(d; sigma_lo_a, alpha_lo_a)   for d < 0,
    g_a(d) = g(d; sigma_hi_a, alpha_hi_a)   for d >= 0,

``g`` eq. 10's exponent and ``d = V_a - mu_a``, and combine the inputs as eq. 11 does.  Its
maximum stays at ``mu`` (every ``g_a`` is 0 there and grows on both sides), so the model's
peak can be put where the circuit peaks.  With equal widths on both sides it is eq. 10
exactly, evaluated by the same kernel (:func:`sided_exponent_nb`).

Widths are arrays ``(..., 3, 2)``: input, then side (0 below the peak, 1 above).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cimloc.maps.hmg import gaussian_like_exponent, gaussian_like_exponent_nb

__all__ = ["sided_exponent", "log_sided_hmg", "sided_exponent_nb"]


def sided_exponent(d, sigma, alpha):
    """Exponent ``g_a(d)``, with the widths of d's side: ``sigma``, ``alpha`` (..., 2), index 0 below the peak."""
    d = np.asarray(d, dtype=np.float64)
    s = np.asarray(sigma, dtype=np.float64)
    a = np.asarray(alpha, dtype=np.float64)
    hi = d >= 0
    return gaussian_like_exponent(d, np.where(hi, s[..., 1], s[..., 0]), np.where(hi, a[..., 1], a[..., 0]))


def log_sided_hmg(v, mu, sigma, alpha):
    """``-log sum_a exp(g_a(v_a - mu_a))``: eq. 11's combination of the sided exponents (without ``I0``).

    ``v``, ``mu`` (..., 3); ``sigma``, ``alpha`` (3, 2) or broadcastable to (..., 3, 2).
    """
    g = sided_exponent(np.asarray(v, dtype=np.float64) - np.asarray(mu, dtype=np.float64), sigma, alpha)
    gmax = g.max(axis=-1)
    return -(gmax + np.log(np.exp(g - gmax[..., None]).sum(axis=-1)))


@njit(cache=True, inline="always")
def sided_exponent_nb(d, sigma_lo, sigma_hi, alpha_lo, alpha_hi):
    """Compiled scalar :func:`sided_exponent`: eq. 10's kernel with the widths of ``d``'s side."""
    if d < 0.0:
        return gaussian_like_exponent_nb(d, sigma_lo, alpha_lo)
    return gaussian_like_exponent_nb(d, sigma_hi, alpha_hi)
