"""The fused step's kernels against the NumPy forms they replace, bit for bit."""

import numpy as np
import pytest

from cimloc.localize.fused_step import _eigvecs, _log_k, _logsumexp
from cimloc.localize.particles import ParticleSet
from cimloc.localize.resampling import systematic
from cimloc.localize.step_kernels import (
    bayes_shift_kernel,
    outer_kernel,
    pairwise_sum,
    predict_kernel,
    shift_max_kernel,
    systematic_take_kernel,
    weights_kernel,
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
    pos, q, lw = np.empty((K, 3)), np.empty((K, 4)), np.empty(K)
    ok, uniform = predict_kernel(p.positions, p.quaternions, d_pos, d_rot, pos, q, p.log_weights, _log_k(K), lw)
    assert ok and uniform == (K == 1)
    ref = p.perturbed(d_pos, d_rot)
    np.testing.assert_array_equal(pos, ref.positions)
    np.testing.assert_array_equal(q, ref.quaternions)
    d_pos[0, 1] = np.nan
    assert not predict_kernel(p.positions, p.quaternions, d_pos, d_rot, pos, q, p.log_weights, _log_k(K), lw)[0]


@pytest.mark.parametrize("K", [1, 2, 100, 20000])
@pytest.mark.parametrize("value", [0.0, -0.0, -4.605170185988091, -123.456, 7.0])
def test_uniform_log_weights_are_normalized_as_logsumexp_does(K, value):
    """Equal log-weights (a resampled set) normalized by the predict kernel: ``lw - logsumexp(lw)``."""
    p, rng = _particles(K, 5)
    lw_in = np.full(K, value)
    pos, q, lw = np.empty((K, 3)), np.empty((K, 4)), np.empty(K)
    zeros = np.zeros((K, 3))
    ok, uniform = predict_kernel(p.positions, p.quaternions, zeros, zeros, pos, q, lw_in, _log_k(K), lw)
    assert ok and uniform
    np.testing.assert_array_equal(lw, lw_in - _logsumexp(lw_in))
    lw_in[-1] = np.nextafter(value, 1.0)
    assert not predict_kernel(p.positions, p.quaternions, zeros, zeros, pos, q, lw_in, _log_k(K), lw)[1] or K == 1


def test_weighing_kernels_are_numpys_steps():
    """The reductions of the fused weighing and the quaternion mean's matrix and eigenvectors,
    against the NumPy calls they replace, bit for bit."""
    rng = np.random.default_rng(4)
    for trial in range(300):
        K = int(rng.integers(1, 400)) if trial % 3 else 100
        x = -np.abs(rng.normal(0.0, 1.0 + trial % 7, K)) * 100.0  # the shifted exponents: <= 0, max 0
        e = np.exp(x - x.max())
        w = np.empty(K)
        assert weights_kernel(e, w) == np.min(e / np.sum(e))
        np.testing.assert_array_equal(w, e / np.add.reduce(e))
        with np.errstate(divide="ignore"):
            lw = np.log(w)
        out = np.empty(K)
        m = shift_max_kernel(lw, out)
        assert m == np.maximum.reduce(lw)
        if np.isfinite(m):
            np.testing.assert_array_equal(out, lw - m)
            assert m + np.log(np.add.reduce(np.exp(out))) == _logsumexp(lw)
        q = rng.normal(size=(K, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        M = np.empty((4, 4))
        outer_kernel(w, q, M)
        np.testing.assert_array_equal(M, np.einsum("k,ki,kj->ij", w, q, q))
        np.testing.assert_array_equal(_eigvecs(M), np.linalg.eigh(M)[1])
    lw[0] = np.nan
    assert np.isnan(shift_max_kernel(lw, out))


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
