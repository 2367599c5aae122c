"""Keeping a particle set alive in a large state space: adaptive tempering and roughening.

Global localization starts with thousands of particles spread over a room.  A frame of
depth pixels scores a particle 30 cm from the truth almost as badly as one across the
room, so the plain Bayesian update puts all the weight on the luckiest few and the set
collapses before the truth has been found.  Two standard remedies:

- adaptive tempering (annealed / tempered particle filters: Deutscher, Blake & Reid,
  CVPR 2000; Jasra et al., Scand. J. Stat. 2011): raise the temperature ``T`` of
  ``w ∝ w_prev exp(loglik / T)`` just enough that the effective sample size stays at
  least ``min_ess_fraction * K`` -- the update then never destroys more diversity than
  the target allows, and sharpens as the particles agree;
- roughening (Gordon, Salmond & Smith, IEE Proc. F 1993): after resampling, jitter every
  state dimension by ``N(0, (k E K^(-1/d))^2)``, ``E`` the range of the particles along that
  dimension, ``d = 6``: copies of one parent spread out over the gap between parents.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cimloc.geometry.rotations import wrap_pi_nb
from cimloc.localize.particles import ParticleSet
from cimloc.localize.step_kernels import pairwise_sum
from cimloc.maps.hmgm_likelihood import EXP_MIN, exp_nonpositive

#: The temperature search stops when its bracket on ``log T`` is this narrow (``T`` to 1e-8 relative).
LOG_T_TOL = 1e-8


@njit(cache=True)
def _ess_kernel(lp, ll, inv_t, x, e, e2):  # pragma: no cover - compiled
    """``ESS(lp + ll * inv_t) = (sum e)^2 / sum e^2``, ``e = exp(x - max x)``, one exponential per entry.

    The exponentials are :func:`~cimloc.maps.hmgm_likelihood.exp_nonpositive` (branch-free, in
    vector lanes); entries more than 60 nats below the largest count 0 (their share of either
    sum is below 1e-26).  ``x``, ``e``, ``e2`` are scratch; the sums are NumPy's pairwise order.
    """
    n = lp.shape[0]
    for k in range(n):
        x[k] = lp[k] + ll[k] * inv_t
    m = -np.inf
    for k in range(n):
        m = max(m, x[k])
    for k in range(n):
        d = x[k] - m
        v = exp_nonpositive(max(d, EXP_MIN))
        v = v if d > EXP_MIN else 0.0
        e[k] = v
        e2[k] = v * v
    s1 = pairwise_sum(e)
    return s1 * s1 / pairwise_sum(e2)


@njit(cache=True)
def _temperature_kernel(ll, lp, t_min, min_ess_fraction, tol):  # pragma: no cover - compiled
    """:func:`adaptive_temperature` on the finite entries ``ll``, ``lp``.

    ``y = log T``; the bracket ``lo < y <= hi`` (ESS below the target at ``lo``, at or above it at
    ``hi``) grows by 2 from ``log t_min``, then shrinks by regula falsi on ``f(y) = log ESS -
    log target`` with the Illinois rule (an end kept twice in a row has its ``f`` halved) and
    every trial kept ``tol / 2`` inside the bracket, with a bisection in place of every fourth
    step when the three before it did not halve the bracket, until it is ``tol`` wide;
    ``T = exp(hi)``.
    """
    n = ll.shape[0]
    x, e, e2 = np.empty(n), np.empty(n), np.empty(n)
    target = min(min_ess_fraction * n, 0.999 * _ess_kernel(lp, ll, 0.0, x, e, e2))
    ess_min = _ess_kernel(lp, ll, 1.0 / t_min, x, e, e2)
    if ess_min >= target:
        return t_min
    log_target = np.log(target)
    lo = np.log(t_min)
    f_lo = np.log(ess_min) - log_target
    hi = lo + 1.0
    f_hi = np.log(_ess_kernel(lp, ll, np.exp(-hi), x, e, e2)) - log_target
    while f_hi < 0 and hi < np.log(t_min) + 60:
        lo, f_lo = hi, f_hi
        hi = hi + 2.0
        f_hi = np.log(_ess_kernel(lp, ll, np.exp(-hi), x, e, e2)) - log_target
    if f_hi < 0:
        return np.exp(hi)
    side = 0
    width = hi - lo  # the bracket three steps ago
    steps = 0
    while hi - lo > tol:
        steps += 1
        if steps % 4 == 0 and hi - lo > 0.5 * width:
            mid = 0.5 * (lo + hi)  # three steps did not halve the bracket: bisect (at most 4x bisection's steps)
        else:
            mid = hi - f_hi * (hi - lo) / (f_hi - f_lo)
            mid = min(max(mid, lo + 0.5 * tol), hi - 0.5 * tol)
        if steps % 4 == 0:
            width = hi - lo
        f_mid = np.log(_ess_kernel(lp, ll, np.exp(-mid), x, e, e2)) - log_target
        if f_mid >= 0:
            hi, f_hi = mid, f_mid
            if side == 1:
                f_lo *= 0.5
            side = 1
        else:
            lo, f_lo = mid, f_mid
            if side == -1:
                f_hi *= 0.5
            side = -1
    return np.exp(hi)


def adaptive_temperature(
    loglik: np.ndarray, log_prior: np.ndarray, t_min: float, min_ess_fraction: float, tol: float = LOG_T_TOL
) -> float:
    """Smallest temperature ``T >= t_min`` with ``ESS(log_prior + loglik / T) >= min_ess_fraction * K``.

    The ESS cannot exceed the prior's; the target is capped at ``ESS(prior)``.  A bracketed
    root search on ``log T``, to a bracket ``tol`` wide (compiled, :func:`_temperature_kernel`);
    particles with ``-inf`` log-likelihood stay at weight 0 at every ``T``.
    """
    ll = np.asarray(loglik, dtype=np.float64)
    lp = np.asarray(log_prior, dtype=np.float64)
    ok = np.isfinite(ll)
    if ok.sum() < 2:
        return float(t_min)
    ll, lp = np.ascontiguousarray(ll[ok]), np.ascontiguousarray(lp[ok])
    return float(_temperature_kernel(ll, lp, float(t_min), float(min_ess_fraction), float(tol)))


@njit(cache=True)
def _spread_kernel(positions, eul, e_pos, e_rot):  # pragma: no cover - compiled
    """``e_pos = ptp(positions, axis=0)`` and ``e_rot = ptp(wrap(eul - eul[0]), axis=0)`` (K, 3), the
    wrap to ``(-pi, pi]`` by :func:`~cimloc.geometry.rotations.wrap_pi_nb`."""
    for a in range(3):
        lo = positions[0, a]
        hi = positions[0, a]
        r_lo = 0.0
        r_hi = 0.0
        for k in range(positions.shape[0]):
            v = positions[k, a]
            lo = min(lo, v)
            hi = max(hi, v)
            x = wrap_pi_nb(eul[k, a] - eul[0, a])
            r_lo = min(r_lo, x)
            r_hi = max(r_hi, x)
        e_pos[a] = hi - lo
        e_rot[a] = r_hi - r_lo


def roughen(particles: ParticleSet, k: float, rng: np.random.Generator) -> ParticleSet:
    """Gordon's roughening: jitter positions (world axes) and orientations (camera axes).

    The jitter's standard deviation per dimension is ``k * E * K^(-1/6)``, with ``E`` the
    range of the particles' positions along each world axis and, for the rotation, the
    range of their Euler angles (roll, pitch, yaw, each wrapped to ``(-pi, pi]`` about the
    first particle's) -- the spread the set itself shows, so a converged set is hardly
    disturbed.  The ranges and the wrap are compiled (:func:`_spread_kernel`).
    """
    K = len(particles)
    if k <= 0 or K < 2:
        return particles
    scale = k * K ** (-1.0 / 6.0)
    eul = particles.euler()
    e_pos, e_rot = np.empty(3), np.empty(3)
    _spread_kernel(particles.positions, eul, e_pos, e_rot)
    return particles.perturbed(
        rng.normal(0.0, 1.0, (K, 3)) * (scale * e_pos), rng.normal(0.0, 1.0, (K, 3)) * (scale * float(np.mean(e_rot)))
    )
