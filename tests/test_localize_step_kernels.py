"""The fused step's kernels against the NumPy forms they replace, bit for bit."""

import numpy as np
import pytest

from cimloc.localize.particles import ParticleSet
from cimloc.localize.resampling import systematic
from cimloc.localize.step_kernels import (
    bayes_shift_kernel,
    pairwise_sum,
    predict_kernel,
    systematic_take_kernel,
)
from cimloc.localize.weighting import bayesian_weights


def test_pairwise_sum_is_numpys_sum():
    rng = np.random.default_rng(0)
    sizes = list(range(1, 300)) + [1000, 4097, 19999, 20000, 123457]
    for n in sizes:
        a = rng.standard_normal(n) * np.exp(rng.normal(0.0, 5.0, n))  # magnitudes where the order shows
        assert pairwise_sum(a) == np.sum(a), n


def _particles(K, seed):
    rng = np.random.default_rng(seed)
    return ParticleSet(rng.normal(size=(K, 3)), rng.normal(size=(K, 4)), rng.normal(size=K)), rng


@pytest.mark.parametrize("K", [1, 7, 100, 3000])
def test_predict_kernel_is_perturbed(K):
    p, rng = _particles(K, K)
    d_pos, d_rot = rng.normal(0.0, 0.02, (K, 3)), rng.normal(0.0, 0.02, (K, 3))
    pos, q = np.empty((K, 3)), np.empty((K, 4))
    assert predict_kernel(p.positions, p.quaternions, d_pos, d_rot, pos, q)
    ref = p.perturbed(d_pos, d_rot)
    np.testing.assert_array_equal(pos, ref.positions)
    np.testing.assert_array_equal(q, ref.quaternions)
    d_pos[0, 1] = np.nan
    assert not predict_kernel(p.positions, p.quaternions, d_pos, d_rot, pos, q)


@pytest.mark.parametrize("K", [1, 100, 5000])
def test_systematic_take_kernel_is_systematic_then_take(K):
    p, rng = _particles(K, K + 1)
    w = p.weights
    u = np.random.default_rng(K).random()
    pos, q, lw = np.empty((K, 3)), np.empty((K, 4)), np.empty(K)
    assert systematic_take_kernel(w, u, p.positions, p.quaternions, np.log(K), pos, q, lw)
    ref = p.take(systematic(w, np.random.default_rng(K)))  # the same offset u: the generator's first draw
    np.testing.assert_array_equal(pos, ref.positions)
    np.testing.assert_array_equal(q, ref.quaternions)
    np.testing.assert_array_equal(lw, ref.log_weights)


def test_bayes_shift_kernel_gives_numpys_bayesian_weights():
    p, rng = _particles(200, 3)
    ll = rng.normal(-400.0, 30.0, 200)
    ll[5] = -np.inf
    shifted = np.empty(200)
    m = bayes_shift_kernel(ll, p.log_weights, 5.78125, shifted)
    assert np.isfinite(m)
    e = np.exp(shifted)
    np.testing.assert_array_equal(e / np.sum(e), bayesian_weights(ll, 5.78125, log_prior=p.log_weights))
    ll[7] = np.nan
    assert np.isnan(bayes_shift_kernel(ll, p.log_weights, 5.78125, shifted))  # the checked NumPy path then raises
