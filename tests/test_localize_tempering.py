"""cimloc.localize.tempering: the adaptive temperature against a scan of the ESS, and roughening's spread."""

from __future__ import annotations

import numpy as np
import pytest

from cimloc.geometry import rotmat_to_euler
from cimloc.localize.particles import ParticleSet
from cimloc.localize.tempering import adaptive_temperature, roughen


def _ess(log_w: np.ndarray) -> float:
    """Effective sample size 1 / sum w^2 of unnormalized log-weights, written out."""
    w = np.exp(log_w - log_w.max())
    w /= w.sum()
    return 1.0 / np.sum(w**2)


def test_the_temperature_is_the_smallest_that_keeps_the_ess():
    rng = np.random.default_rng(5)
    loglik = rng.normal(0.0, 40.0, 500)  # a sharp frame: at T = 1 a handful of particles carry the weight
    log_prior = np.zeros(500)
    K, frac, t_min = 500, 0.2, 1.0
    assert _ess(loglik / t_min) < frac * K
    T = adaptive_temperature(loglik, log_prior, t_min, frac)
    assert _ess(log_prior + loglik / T) >= frac * K
    assert _ess(log_prior + loglik / (T * (1 - 1e-6))) < frac * K  # and no smaller one does
    # a scan of the ESS over T finds the same crossing
    grid = np.exp(np.linspace(0.0, np.log(1e3), 20001))
    first = grid[np.argmax([_ess(loglik / t) >= frac * K for t in grid])]
    assert T == pytest.approx(first, rel=1e-3)


def test_no_tempering_when_the_frame_is_flat_and_dead_particles_stay_dead():
    loglik = np.linspace(0.0, 0.1, 100)
    assert adaptive_temperature(loglik, np.zeros(100), 2.0, 0.5) == 2.0
    ll = np.random.default_rng(1).normal(0, 30, 100)
    ll[:10] = -np.inf
    T = adaptive_temperature(ll, np.zeros(100), 1.0, 0.3)
    assert _ess(ll[10:] / T) >= 0.3 * 90 - 1e-9
    # fewer than two finite particles: nothing to temper
    assert adaptive_temperature(np.array([-np.inf, 0.0]), np.zeros(2), 1.5, 0.5) == 1.5


def test_the_target_is_capped_at_the_priors_ess():
    rng = np.random.default_rng(2)
    log_prior = rng.normal(0, 3, 300)  # an uneven prior: its ESS is far below 0.9 K
    T = adaptive_temperature(rng.normal(0, 5, 300), log_prior, 1.0, 0.9)
    assert np.isfinite(T) and T >= 1.0


def test_roughening_jitters_positions_by_k_E_K_to_the_minus_one_sixth():
    rng = np.random.default_rng(0)
    K = 20000
    pos = rng.uniform([0, 0, 0], [4.0, 2.0, 1.0], (K, 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (K, 1))
    ps = ParticleSet.uniform(pos, q)
    out = roughen(ps, 0.2, np.random.default_rng(1))
    d = out.positions - ps.positions
    want = 0.2 * np.ptp(pos, axis=0) * K ** (-1 / 6)
    assert np.std(d, axis=0) == pytest.approx(want, rel=0.03)
    assert np.allclose(out.quaternions, q)  # every orientation equal: no spread, no rotation jitter
    assert roughen(ps, 0.0, np.random.default_rng(1)) is ps


def test_roughening_is_the_numpy_formula_bit_for_bit():
    """The compiled ranges and wrap give the NumPy form's jitter: ``ptp`` of the positions and of
    the Euler angles' differences from the first particle's taken to ``(-pi, pi]`` by one turn,
    NumPy's draws in order; that wrap is ``np.angle(np.exp(1j * d))`` to rounding."""
    rng = np.random.default_rng(4)
    for K in (2, 7, 5000):
        q = rng.normal(size=(K, 4))
        ps = ParticleSet.uniform(rng.normal(0, 2, (K, 3)), q)
        out = roughen(ps, 0.3, np.random.default_rng(9))
        draws = np.random.default_rng(9)
        scale = 0.3 * K ** (-1.0 / 6.0)
        eul = np.stack(rotmat_to_euler(ps.rotations()), axis=-1)
        d = eul - eul[0]
        wrapped = np.where(d > np.pi, d - 2.0 * np.pi, np.where(d <= -np.pi, d + 2.0 * np.pi, d))
        np.testing.assert_allclose(wrapped, np.angle(np.exp(1j * d)), rtol=0, atol=1e-14)
        e_rot = np.ptp(wrapped, axis=0)
        d_pos = draws.normal(0.0, 1.0, (K, 3)) * (scale * np.ptp(ps.positions, axis=0))
        want = ps.perturbed(d_pos, draws.normal(0.0, 1.0, (K, 3)) * (scale * float(np.mean(e_rot))))
        np.testing.assert_array_equal(out.positions, want.positions)
        np.testing.assert_array_equal(out.quaternions, want.quaternions)
