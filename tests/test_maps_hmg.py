"""eq. 10 and eq. 11 in the log domain: values, finiteness, NumPy vs compiled kernels."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from cimloc.maps import MapError
from cimloc.maps.hmg import (
    gaussian_like_exponent,
    gaussian_like_exponent_inv_nb,
    gaussian_like_exponent_nb,
    log_gaussian_like,
    log_hmg,
    log_hmg3_nb,
    widths_from_device,
)


def test_eq10_values_quadratic_core_linear_tail():
    sigma, alpha = 0.02, 0.5
    d = np.array([0.0, 1e-3, -1e-3, 100.0])
    g = gaussian_like_exponent(d, sigma, alpha)
    assert g[0] == 0.0
    assert g[1] == pytest.approx(1e-6 / (sigma * (alpha + 1e-3)))
    assert g[1] == g[2]
    # far tail: g ~ |d| / sigma - alpha / sigma
    assert g[3] == pytest.approx(100.0 / sigma - alpha / sigma, rel=1e-4)
    assert np.array_equal(log_gaussian_like(d, sigma, alpha), -g)


def test_eq11_is_minus_logsumexp_of_eq10_exponents():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 3))
    mu = rng.normal(size=3)
    sigma = np.array([0.3, 0.5, 0.7])
    alpha = np.array([0.1, 1.0, 0.0])
    g = gaussian_like_exponent(x - mu, sigma, alpha)
    expected = -np.log(np.exp(g).sum(axis=1))
    np.testing.assert_allclose(log_hmg(x, mu, sigma, alpha), expected, rtol=1e-12)
    assert log_hmg(mu, mu, sigma, alpha) == pytest.approx(-np.log(3.0))


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1e300, 1e300, allow_nan=False), min_size=3, max_size=3),
    st.floats(1e-4, 10.0),
    st.floats(0.0, 10.0),
)
@example([0.0, 0.0, 5e-324], 0.5, 0.0)  # subnormal offset, alpha 0: sigma * |d| rounds to 0 (was 0 / 0)
@example([1e-160, -1e-151, 1e149], 1e-4, 0.0)
def test_log_domain_is_finite_and_kernels_agree(d, sigma, alpha):
    d = np.array(d)
    val = log_hmg(d, np.zeros(3), sigma, alpha)
    assert np.isfinite(val)
    nb = log_hmg3_nb(d[0], d[1], d[2], sigma, sigma, sigma, alpha, alpha, alpha)
    assert nb == pytest.approx(float(val), rel=1e-12)
    for a in range(3):
        expected = float(gaussian_like_exponent(d[a], sigma, alpha))
        assert gaussian_like_exponent_nb(d[a], sigma, alpha) == pytest.approx(expected, rel=1e-12)
        g, iden = gaussian_like_exponent_inv_nb(d[a], 1.0 / sigma, alpha)  # reciprocal-width form
        assert g == pytest.approx(expected, rel=1e-12)
        if alpha + abs(d[a]) >= 1e-300:
            assert iden == pytest.approx(1.0 / (alpha + abs(d[a])), rel=1e-15)


def test_widths_from_device_is_the_eq10_substitution():
    s = np.array([2.0, 4.0, 8.0])
    sm, am = widths_from_device(0.017, 1.08, s)
    d_m = np.array([0.01, 0.1, 1.0])
    np.testing.assert_allclose(
        gaussian_like_exponent(s * d_m, 0.017, 1.08), gaussian_like_exponent(d_m, sm, am), rtol=1e-12
    )
    with pytest.raises(MapError, match="scale_V_per_m"):
        widths_from_device(0.017, 1.08, [1.0, -1.0, 1.0])
    with pytest.raises(MapError, match="sigma_V"):
        widths_from_device(0.0, 1.08, s)
    with pytest.raises(MapError):
        log_hmg(np.zeros((4, 2)), np.zeros(2), 1.0, 1.0)
