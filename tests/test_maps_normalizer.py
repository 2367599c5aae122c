"""log Z of an HMG component: against adaptive 3-D quadrature, Monte Carlo and exact scaling."""

import numpy as np
import pytest
from scipy import integrate

from cimloc.maps import MapError
from cimloc.maps.hmg import gaussian_like_exponent, log_hmg
from cimloc.maps.normalizer import hmg_inverse_exponent, log_hmg_normalizer


def test_inverse_exponent_inverts_eq10():
    v = np.array([0.0, 0.1, 2.0, 50.0])
    d = hmg_inverse_exponent(v, 0.02, 0.3)
    np.testing.assert_allclose(gaussian_like_exponent(d, 0.02, 0.3), v, rtol=1e-12, atol=1e-15)


def test_laplace_like_case_matches_adaptive_cubature():
    # alpha = 0: integrand 1 / (e^|x| + e^|y| + e^|z|), integrated by scipy over the positive octant
    def f(z, y, x):
        return 1.0 / (np.exp(x) + np.exp(y) + np.exp(z))

    val, _ = integrate.tplquad(f, 0, 45, 0, 45, 0, 45, epsabs=1e-8, epsrel=1e-7)
    assert np.exp(log_hmg_normalizer(1.0, 0.0)) == pytest.approx(8 * val, rel=1e-6)


@pytest.mark.parametrize("sigma, alpha", [(0.02, 0.05), (0.017, 1.08), ((0.01, 0.02, 0.03), (0.05, 0.0, 0.3))])
def test_matches_monte_carlo(sigma, alpha):
    rng = np.random.default_rng(3)
    s = np.broadcast_to(np.asarray(sigma, float), (3,))
    a = np.broadcast_to(np.asarray(alpha, float), (3,))
    scale = 2 * np.sqrt(s * (a + s))
    n = 400_000
    x = rng.standard_cauchy((n, 3)) * scale
    log_q = np.sum(-np.log(np.pi * scale * (1 + (x / scale) ** 2)), axis=1)
    ratio = np.exp(log_hmg(x, np.zeros(3), s, a) - log_q)
    est, err = ratio.mean(), ratio.std() / np.sqrt(n)
    assert abs(np.exp(log_hmg_normalizer(s, a)) - est) < 4 * err


def test_exact_scaling_and_batches():
    base = log_hmg_normalizer([0.01, 0.02, 0.04], [0.1, 0.2, 0.0])
    scaled = log_hmg_normalizer([0.02, 0.06, 0.04], [0.2, 0.6, 0.0])
    assert scaled == pytest.approx(base + np.log(2 * 3 * 1), abs=1e-10)
    batch = log_hmg_normalizer(
        np.array([[0.01, 0.02, 0.04], [0.02, 0.06, 0.04]]), np.array([[0.1, 0.2, 0.0], [0.2, 0.6, 0.0]])
    )
    np.testing.assert_allclose(batch, [base, scaled], atol=1e-12)


def test_rejects_bad_widths():
    with pytest.raises(MapError, match="sigma"):
        log_hmg_normalizer(0.0, 1.0)
    with pytest.raises(MapError, match="alpha"):
        log_hmg_normalizer(1.0, -1.0)
    with pytest.raises(MapError, match="sigma"):
        log_hmg_normalizer(np.ones((2, 4)), 1.0)
    with pytest.raises(MapError, match="shape"):
        log_hmg_normalizer(np.ones((2, 4)), np.ones((2, 4)))
