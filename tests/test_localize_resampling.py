"""Resamplers keep expected counts; ESS; KLD-adaptive counts; eq. 15 and Bayesian weights."""

import numpy as np
import pytest
from scipy import stats

from cimloc.localize.resampling import (
    RESAMPLERS,
    ResamplingError,
    effective_sample_size,
    get_resampler,
    kld_particle_count,
    kld_resample,
    occupied_bins,
)
from cimloc.localize.weighting import WeightingError, bayesian_weights, inverse_model_score_weights


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_resampler_keeps_expected_counts(name):
    rng = np.random.default_rng(1234)
    w = rng.random(20) ** 3
    w /= w.sum()
    K, trials = 20, 4000
    counts = np.zeros(K)
    counts_sq = np.zeros(K)
    fn = get_resampler(name)
    for _ in range(trials):
        c = np.bincount(fn(w, rng), minlength=K)
        assert c.sum() == K
        counts += c
        counts_sq += c * c
    mean = counts / trials
    var = counts_sq / trials - mean**2
    se = np.sqrt(np.maximum(var, 1e-12) / trials)
    z = (mean - K * w) / np.maximum(se, 1e-9)
    # every particle's mean copy count agrees with K w_i (|z| < 4.5 over 20 tests)
    assert np.all(np.abs(z) < 4.5), (name, z)


def test_low_variance_schemes_have_low_variance():
    rng = np.random.default_rng(0)
    w = np.full(10, 0.1)
    # with equal weights systematic resampling returns every particle exactly once
    for _ in range(50):
        assert np.array_equal(get_resampler("systematic")(w, rng), np.arange(10))
        assert np.array_equal(get_resampler("residual")(w, rng), np.arange(10))


def test_resampler_rejects_bad_weights():
    rng = np.random.default_rng(0)
    for bad in (np.zeros(3), np.array([1.0, np.nan]), np.array([-1.0, 2.0]), np.zeros((2, 2))):
        with pytest.raises(ResamplingError):
            get_resampler("systematic")(bad, rng)
    with pytest.raises(ResamplingError, match="unknown resampler"):
        get_resampler("nope")


def test_effective_sample_size():
    assert effective_sample_size(np.ones(8)) == pytest.approx(8)
    assert effective_sample_size(np.array([1.0, 0, 0, 0])) == pytest.approx(1)


def test_kld_count_grows_with_bins_and_matches_fox():
    # Fox (2003): k = 2 .. the bound is increasing in k; spot value from the formula
    ns = [kld_particle_count(k, 0.05, 0.01, n_min=1, n_max=10**9) for k in (2, 10, 100, 1000)]
    assert ns == sorted(ns) and ns[0] < ns[-1]
    k, eps, z = 100, 0.05, stats.norm.ppf(0.99)
    a = 2 / (9 * (k - 1))
    expected = (k - 1) / (2 * eps) * (1 - a + np.sqrt(a) * z) ** 3
    assert kld_particle_count(k, 0.05, 0.01, n_min=1, n_max=10**9) == int(np.ceil(expected))


def test_kld_resample_concentrated_vs_spread():
    rng = np.random.default_rng(5)
    states = rng.uniform(-5, 5, size=(2000, 3))
    bins = np.array([0.5, 0.5, 0.5])
    w_spread = np.ones(2000) / 2000
    w_peak = np.exp(-np.sum(states**2, axis=1) / 0.05)
    w_peak /= w_peak.sum()
    n_spread = kld_resample(w_spread, states, rng, bin_size=bins, n_min=50, n_max=3000).size
    idx = kld_resample(w_peak, states, rng, bin_size=bins, n_min=50, n_max=3000)
    assert n_spread > 5 * idx.size
    assert idx.size >= 50
    assert occupied_bins(states[idx], bins) <= 10


def test_eq15_follows_formula():
    ll = np.array([-100.0, -200.0, -400.0])
    w = inverse_model_score_weights(ll, n_pixels=100)
    inv = 1 / np.array([1.0, 2.0, 4.0])
    assert np.allclose(w, inv / inv.sum())
    # the unit offset shifts every model score
    w2 = inverse_model_score_weights(ll - 100 * 5.0, n_pixels=100, log_unit=5.0)
    assert np.allclose(w2, w)
    with pytest.raises(WeightingError, match="positive model scores"):
        inverse_model_score_weights(np.array([10.0, -5.0]), n_pixels=1)


def test_bayesian_weights_follow_formula_and_survive_underflow():
    ll = np.array([-1000.0, -1001.0, -1003.0])
    w = bayesian_weights(ll, temperature=2.0)
    e = np.exp((ll - ll.max()) / 2.0)
    assert np.allclose(w, e / e.sum())
    # every likelihood underflows exp(): weights stay finite and normalized
    w = bayesian_weights(np.array([-1e6, -1e6 - 5, -np.inf]))
    assert np.all(np.isfinite(w)) and w.sum() == pytest.approx(1) and w[2] == 0
    w = bayesian_weights(np.full(4, -np.inf))
    assert np.allclose(w, 0.25)
    assert np.allclose(inverse_model_score_weights(np.full(3, -np.inf), 10), 1 / 3)
    with pytest.raises(WeightingError):
        bayesian_weights(np.array([np.nan, 1.0]))
