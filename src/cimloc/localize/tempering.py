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

from cimloc.localize.particles import ParticleSet, logsumexp


def _ess_of_log(lw: np.ndarray) -> float:
    lw = lw - logsumexp(lw)
    return float(np.exp(-logsumexp(2.0 * lw)))


def adaptive_temperature(
    loglik: np.ndarray, log_prior: np.ndarray, t_min: float, min_ess_fraction: float, iters: int = 40
) -> float:
    """Smallest temperature ``T >= t_min`` with ``ESS(log_prior + loglik / T) >= min_ess_fraction * K``.

    The ESS cannot exceed the prior's; the target is capped at ``ESS(prior)``.  Bisection
    on ``log T``; particles with ``-inf`` log-likelihood stay at weight 0 at every ``T``.
    """
    ll = np.asarray(loglik, dtype=np.float64)
    lp = np.asarray(log_prior, dtype=np.float64)
    ok = np.isfinite(ll)
    if ok.sum() < 2:
        return float(t_min)
    ll, lp = ll[ok], lp[ok]
    target = min(min_ess_fraction * ll.size, 0.999 * _ess_of_log(lp))
    if _ess_of_log(lp + ll / t_min) >= target:
        return float(t_min)
    lo, hi = np.log(t_min), np.log(t_min) + 1.0
    while _ess_of_log(lp + ll / np.exp(hi)) < target and hi < np.log(t_min) + 60:
        lo, hi = hi, hi + 2.0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if _ess_of_log(lp + ll / np.exp(mid)) >= target:
            hi = mid
        else:
            lo = mid
    return float(np.exp(hi))


@njit(cache=True)
def _spread_kernel(positions, eul, sin_out, cos_out, e_pos):  # pragma: no cover - compiled
    """``e_pos = ptp(positions, axis=0)``, and the sine and cosine of ``eul - eul[0]`` (K, 3), whose
    ``arctan2`` is ``np.angle(np.exp(1j * (eul - eul[0])))`` bit for bit (NumPy's complex ``exp`` of
    an imaginary number is ``cos + i sin``, and numba's ``sin`` and ``cos`` are NumPy's)."""
    for a in range(3):
        lo = positions[0, a]
        hi = positions[0, a]
        for k in range(positions.shape[0]):
            v = positions[k, a]
            lo = min(lo, v)
            hi = max(hi, v)
            x = eul[k, a] - eul[0, a]
            sin_out[k, a] = np.sin(x)
            cos_out[k, a] = np.cos(x)
        e_pos[a] = hi - lo


@njit(cache=True)
def _ptp_kernel(d, out):  # pragma: no cover - compiled
    """``out = ptp(d, axis=0)`` of ``d (K, 3)``."""
    for a in range(3):
        lo = d[0, a]
        hi = d[0, a]
        for k in range(d.shape[0]):
            lo = min(lo, d[k, a])
            hi = max(hi, d[k, a])
        out[a] = hi - lo


def roughen(particles: ParticleSet, k: float, rng: np.random.Generator) -> ParticleSet:
    """Gordon's roughening: jitter positions (world axes) and orientations (camera axes).

    The jitter's standard deviation per dimension is ``k * E * K^(-1/6)``, with ``E`` the
    range of the particles' positions along each world axis and, for the rotation, the
    range of their Euler angles (roll, pitch, yaw, each wrapped to ``(-pi, pi]`` about the
    first particle's) -- the spread the set itself shows, so a converged set is hardly
    disturbed.  The ranges and the wrap's sines and cosines are compiled
    (:func:`_spread_kernel`), its ``arctan2`` is NumPy's.
    """
    K = len(particles)
    if k <= 0 or K < 2:
        return particles
    scale = k * K ** (-1.0 / 6.0)
    eul = particles.euler()
    s, c, e_pos, e_rot = np.empty((K, 3)), np.empty((K, 3)), np.empty(3), np.empty(3)
    _spread_kernel(particles.positions, eul, s, c, e_pos)
    _ptp_kernel(np.arctan2(s, c), e_rot)
    return particles.perturbed(
        rng.normal(0.0, 1.0, (K, 3)) * (scale * e_pos), rng.normal(0.0, 1.0, (K, 3)) * (scale * float(np.mean(e_rot)))
    )
