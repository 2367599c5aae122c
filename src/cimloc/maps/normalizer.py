"""The integral of one HMG component over R^3, so that an HMGM is a proper density.

An HMGM component density is ``f(x) = exp(log_hmg(x, mu, sigma, alpha)) / Z`` with

    Z(sigma, alpha) = integral over R^3 of  1 / sum_a exp(g(x_a; sigma_a, alpha_a))  dx,

``g`` the exponent of eq. 10.  ``Z`` is finite because ``g`` grows linearly in the tails,
and it does not depend on ``mu``.  It is not separable over the axes, so it is
computed with two 1-D quadratures:

1. ``1 / S = integral_0^inf exp(-t S) dt`` turns the integrand into a product over the
   axes:  ``Z = integral_0^inf prod_a h_a(t) dt``  with
   ``h_a(t) = integral_R exp(-t exp(g_a(d))) dd``.
2. With ``D_a(v) = (v sigma + sqrt(v^2 sigma^2 + 4 v sigma alpha)) / 2`` the inverse of
   ``g_a`` on ``[0, inf)`` and an integration by parts,
   ``h_a(t) = 2 integral_u^inf D_a(z - u) K(z) dz`` with ``u = log t`` and the Gumbel
   kernel ``K(z) = exp(z - exp(z))``.  This is integrated by Gauss-Legendre in
   ``q = sqrt(z - u)`` on ``z in [u, u + 1]`` (removing the square-root end point of
   ``D``) and in ``z`` on ``[u + 1, 5]`` (``K < 1e-64`` beyond 5; the part below
   ``z = -50`` is dropped, ``< 1e-20`` relative).
3. The outer integral ``Z = integral e^u prod_a h_a(e^u) du`` is a trapezoid rule in
   ``u`` on ``[-60, 4]``: its integrand is smooth and decays exponentially at both ends,
   where the trapezoid rule converges geometrically.

``Z`` scales exactly: ``Z(c sigma, c alpha) = c^3 Z(sigma, alpha)`` per axis, so only the
shape ratios ``alpha_a / sigma_a`` are integrated and ``log Z = sum_a log sigma_a +
log Z(1, alpha / sigma)``.  The quadrature agrees with Monte Carlo and with adaptive
3-D quadrature to better than 1e-6 relative (see ``tests/test_maps_normalizer.py``).
"""

from __future__ import annotations

import numpy as np

from cimloc.maps.errors import MapError

__all__ = ["log_hmg_normalizer", "hmg_inverse_exponent"]

_U = np.linspace(-60.0, 4.0, 1281)  # outer trapezoid nodes, step 0.05
_QN, _QW = np.polynomial.legendre.leggauss(48)
_ZN, _ZW = np.polynomial.legendre.leggauss(160)


def hmg_inverse_exponent(v, sigma, alpha):
    """Distance ``d >= 0`` at which the exponent of eq. 10 reaches ``v``: ``g(d) = v``.

    Parameters
    ----------
    v : array_like
        Exponent values ``>= 0``.
    sigma, alpha : array_like
        Widths of eq. 10 (any length unit; ``d`` comes back in the same unit).

    Returns
    -------
    numpy.ndarray
        ``D(v) = (v sigma + sqrt(v^2 sigma^2 + 4 v sigma alpha)) / 2``.
    """
    v = np.asarray(v, dtype=np.float64)
    sigma = np.asarray(sigma, dtype=np.float64)
    alpha = np.asarray(alpha, dtype=np.float64)
    vs = v * sigma
    return 0.5 * (vs + np.sqrt(vs * vs + 4.0 * vs * alpha))


def _gumbel(z):
    return np.exp(z - np.exp(np.minimum(z, 700.0)))


def _h_unit(ratio):
    """``h(t)`` of the module docstring on the ``_U`` grid, for ``sigma = 1``, ``alpha = ratio``.

    ``ratio`` has shape (R,); returns (R, len(_U)).
    """
    r = np.asarray(ratio, dtype=np.float64)[:, None, None]
    u = _U[None, :, None]
    # part 1: z = u + q^2, q in [0, 1]
    q = 0.5 * (_QN + 1.0)
    wq = 0.5 * _QW
    v1 = (q * q)[None, None, :]
    part1 = 2.0 * (hmg_inverse_exponent(v1, 1.0, r) * _gumbel(u + v1) * 2.0 * q).dot(wq)
    # part 2: z in [max(u + 1, -50), 5]
    lo = np.maximum(_U + 1.0, -50.0)
    hi = np.full_like(lo, 5.0)
    half = 0.5 * np.maximum(hi - lo, 0.0)
    z = (0.5 * (hi + lo))[:, None] + half[:, None] * _ZN[None, :]
    v2 = (z - _U[:, None])[None, :, :]
    part2 = 2.0 * (hmg_inverse_exponent(v2, 1.0, r) * _gumbel(z)[None]).dot(_ZW) * half[None, :]
    return part1 + part2


def log_hmg_normalizer(sigma, alpha):
    """``log Z`` of HMG components: the log of the integral of eq. 11 (without ``I0``) over R^3.

    Parameters
    ----------
    sigma, alpha : array_like, shape (3,) or (M, 3)
        Per-axis widths of eq. 10 in metres (``sigma > 0``, ``alpha >= 0``); a scalar is
        used for all three axes.

    Returns
    -------
    float or numpy.ndarray, shape (M,)
        ``log Z`` with ``Z`` in m^3 (a float for (3,) input).  See the module docstring
        for the method and its accuracy.
    """
    s = np.asarray(sigma, dtype=np.float64)
    a = np.asarray(alpha, dtype=np.float64)
    s = s if s.ndim else np.full(3, float(s))
    a = a if a.ndim else np.full(3, float(a))
    try:
        s, a = np.broadcast_arrays(s, a)
    except ValueError:
        raise MapError(f"sigma {s.shape} and alpha {a.shape} do not broadcast", field="sigma") from None
    if s.shape[-1] != 3 or s.ndim > 2:
        raise MapError(f"widths must be scalars, (3,) or (M, 3) arrays, got shape {s.shape}", field="sigma")
    if not (np.all(np.isfinite(s)) and np.all(s > 0)):
        raise MapError(f"sigma must be positive and finite, got {s.min()}..{s.max()}", field="sigma")
    if not (np.all(np.isfinite(a)) and np.all(a >= 0)):
        raise MapError(f"alpha must be non-negative and finite, got {a.min()}..{a.max()}", field="alpha")
    single = s.ndim == 1
    s2 = s.reshape(-1, 3)
    ratio = a.reshape(-1, 3) / s2
    uniq, inv = np.unique(ratio.ravel(), return_inverse=True)
    log_h = np.log(np.maximum(_h_unit(uniq), 1e-300))  # (R, U)
    log_prod = log_h[inv.reshape(-1, 3)].sum(axis=1) + _U[None, :]  # (M, U)
    peak = log_prod.max(axis=1, keepdims=True)
    integrand = np.exp(log_prod - peak)
    step = _U[1] - _U[0]
    log_z_unit = peak[:, 0] + np.log(step * (integrand.sum(axis=1) - 0.5 * (integrand[:, 0] + integrand[:, -1])))
    log_z = log_z_unit + np.log(s2).sum(axis=1)
    return float(log_z[0]) if single else log_z
