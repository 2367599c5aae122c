"""The Gaussian-like function (eq. 10) and the harmonic mean of Gaussian-like functions (eq. 11).

Everything is evaluated in the log domain, so that no finite distance gives ``-inf`` or
NaN: the exponent of eq. 10 is computed as ``(|d| / sigma) * (|d| / (alpha + |d|))``, a
product of a finite number and a number in ``[0, 1)``, which never overflows before
``|d| / sigma`` does, and the log of the harmonic mean of eq. 11 is a log-sum-exp taken
around its largest term.

Two flavours of each function:

- NumPy functions (:func:`gaussian_like_exponent`, :func:`log_gaussian_like`,
  :func:`log_hmg`) that broadcast over arrays;
- numba ``@njit`` scalar kernels (:func:`gaussian_like_exponent_nb`,
  :func:`log_hmg3_nb`) for compiled callers (the EM kernels here, the device fit, the
  CIM emulator).  Both flavours share the same formula; the NumPy functions are tested
  against the kernels.

Widths ``sigma`` and ``alpha`` have the unit of ``d`` (volts on the device, metres in a
map).  :func:`widths_from_device` converts the device's widths in volts to metres for
a DAC scale ``s`` (V/m).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cimloc.maps.errors import MapError

_FMAX = float(np.finfo(np.float64).max)

__all__ = [
    "gaussian_like_exponent",
    "log_gaussian_like",
    "log_hmg",
    "gaussian_like_exponent_nb",
    "gaussian_like_exponent_inv_nb",
    "log_hmg3_nb",
    "widths_from_device",
]


def gaussian_like_exponent(d, sigma, alpha):
    """Exponent ``g(d) = d^2 / (sigma (alpha + |d|))`` of the Gaussian-like function (eq. 10).

    Parameters
    ----------
    d : array_like
        Distance from the peak, ``V_IN - mu`` (V) or ``x - mu`` (m).
    sigma, alpha : array_like
        Width parameters of eq. 10 in the unit of ``d``; ``sigma > 0``, ``alpha >= 0``.
        Broadcast against ``d``.

    Returns
    -------
    numpy.ndarray
        ``g(d) >= 0`` (dimensionless); finite for every finite ``d`` (clipped to the
        largest float when ``|d| / sigma`` itself overflows).
    """
    d = np.abs(np.asarray(d, dtype=np.float64))
    sigma = np.asarray(sigma, dtype=np.float64)
    alpha = np.asarray(alpha, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        ratio = np.where(d > 0, d / (alpha + d), 0.0)
        g = (d / sigma) * ratio
    return np.minimum(g, _FMAX)


def log_gaussian_like(d, sigma, alpha):
    """Log of the Gaussian-like function of eq. 10 without ``I0``: ``-g(d)``.

    ``I_INV / I0 = exp(-(V_IN - mu)^2 / (sigma (alpha + |V_IN - mu|)))`` (eq. 10), so
    this returns ``-g(d)`` with ``g`` from :func:`gaussian_like_exponent`; finite for
    every finite ``d``.

    Parameters
    ----------
    d : array_like
        Distance from the peak (V or m).
    sigma, alpha : array_like
        Widths of eq. 10 in the unit of ``d``.

    Returns
    -------
    numpy.ndarray
        ``log(I_INV / I0) <= 0``.
    """
    return -gaussian_like_exponent(d, sigma, alpha)


def log_hmg(x, mu, sigma, alpha):
    """Log of the harmonic mean of Gaussian-like functions of one column (eq. 11), without ``I0``.

    ``I / I0 = 1 / sum_a exp(g(x_a - mu_a))`` (eq. 11), so this returns
    ``-log sum_a exp(g_a)``, computed as a stable log-sum-exp around ``max_a g_a``.

    Parameters
    ----------
    x : array_like, shape (..., 3)
        Input voltages ``V_X, V_Y, V_Z`` (V) or points (m).
    mu : array_like, shape (..., 3)
        Peaks ``mu_X, mu_Y, mu_Z`` in the unit of ``x``; broadcast against ``x``.
    sigma, alpha : array_like, scalar or shape (..., 3)
        Widths of eq. 10 per axis, in the unit of ``x``.

    Returns
    -------
    numpy.ndarray, shape (...)
        ``log(I / I0)``, always finite for finite input and ``<= -log(3)``.
    """
    x = np.asarray(x, dtype=np.float64)
    mu = np.asarray(mu, dtype=np.float64)
    if x.shape[-1:] != (3,) or mu.shape[-1:] != (3,):
        raise MapError(f"log_hmg expects (..., 3) arrays, got x {x.shape} and mu {mu.shape}", field="x")
    g = gaussian_like_exponent(x - mu, sigma, alpha)
    gmax = g.max(axis=-1)
    return -(gmax + np.log(np.exp(g - gmax[..., None]).sum(axis=-1)))


@njit(cache=True, inline="always")
def gaussian_like_exponent_nb(d, sigma, alpha):
    """Compiled scalar ``g(d) = d^2 / (sigma (alpha + |d|))`` (eq. 10); see :func:`gaussian_like_exponent`."""
    ad = abs(d)
    if ad == 0.0:
        return 0.0
    if 1e-150 < ad < 1e150:  # one division; ad * ad neither overflows nor underflows
        return ad * ad / (sigma * (alpha + ad))
    # two divisions, each finite: ad / (alpha + ad) <= 1, and for a subnormal ad with
    # alpha = 0 the one-division form would be 0 / 0 (sigma * ad rounds to 0)
    return min((ad / sigma) * (ad / (alpha + ad)), _FMAX)


@njit(cache=True, inline="always")
def gaussian_like_exponent_inv_nb(d, inv_sigma, alpha):
    """Compiled eq. 10 exponent from the reciprocal width: ``(g(d), 1 / (alpha + |d|))``.

    ``g = (|d| / (alpha + |d|)) (|d| / sigma)`` with ``inv_sigma = 1 / sigma`` given, so the
    one division is by ``alpha + |d|``, whose reciprocal is returned for the derivatives
    of :func:`cimloc.maps.kernels._g_derivs`.  Equal to :func:`gaussian_like_exponent_nb`
    up to rounding; clipped to the largest float like it; ``(0, 0)`` for ``alpha = d = 0``.
    Below ``alpha + |d| = 1e-300`` (where the reciprocal could overflow) ``g`` is computed
    by a division and the reciprocal returned is capped at ``1e300``.
    """
    ad = abs(d)
    den = alpha + ad
    if den <= 0.0:
        return 0.0, 0.0
    if den < 1e-300:
        return (ad / den) * (ad * inv_sigma), 1e300
    iden = 1.0 / den
    return min((ad * iden) * (ad * inv_sigma), _FMAX), iden


@njit(cache=True, inline="always")
def _exp_below(g, m):
    """``exp(g - m)`` for ``g <= m``; exactly 1, without the call, at the maximum ``g == m``."""
    return 1.0 if g == m else np.exp(g - m)


@njit(cache=True, inline="always")
def log_hmg3_nb(d0, d1, d2, s0, s1, s2, a0, a1, a2):
    """Compiled scalar log of eq. 11 without ``I0``: ``-log sum_a exp(g(d_a))``.

    ``d_a = x_a - mu_a`` and ``s_a, a_a`` are the per-axis ``sigma, alpha`` (unit of ``d``).
    Same formula as :func:`log_hmg`.
    """
    g0 = gaussian_like_exponent_nb(d0, s0, a0)
    g1 = gaussian_like_exponent_nb(d1, s1, a1)
    g2 = gaussian_like_exponent_nb(d2, s2, a2)
    m = max(g0, max(g1, g2))
    return -(m + np.log(_exp_below(g0, m) + _exp_below(g1, m) + _exp_below(g2, m)))


def widths_from_device(sigma_V, alpha_V, scale_V_per_m):
    """Convert the device's widths of eq. 10 (V) into map widths (m) for a DAC scale.

    The DAC maps ``V = V_lo + s (x - x_min)`` per axis, so ``d_V = s d_m`` and eq. 10
    becomes ``g = s^2 d_m^2 / (sigma_V (alpha_V + s |d_m|)) = d_m^2 / ((sigma_V / s)
    (alpha_V / s + |d_m|))``: exactly eq. 10 with ``sigma_m = sigma_V / s`` and
    ``alpha_m = alpha_V / s``.

    Parameters
    ----------
    sigma_V, alpha_V : float
        Device widths (V), ``sigma_V > 0``, ``alpha_V >= 0``.
    scale_V_per_m : array_like, shape (3,)
        DAC scale ``s`` per axis (V/m), all ``> 0``.

    Returns
    -------
    sigma_m, alpha_m : numpy.ndarray, shape (3,)
        Widths in metres per axis.
    """
    s = np.asarray(scale_V_per_m, dtype=np.float64)
    if s.shape == ():
        s = np.full(3, float(s))
    if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise MapError(f"expected 3 positive finite DAC scales (V/m), got {s.tolist()}", field="scale_V_per_m")
    sigma_V = float(sigma_V)
    alpha_V = float(alpha_V)
    if not (np.isfinite(sigma_V) and sigma_V > 0):
        raise MapError(f"sigma_V must be positive and finite, got {sigma_V}", field="sigma_V")
    if not (np.isfinite(alpha_V) and alpha_V >= 0):
        raise MapError(f"alpha_V must be non-negative and finite, got {alpha_V}", field="alpha_V")
    return sigma_V / s, alpha_V / s
