"""cimloc.device.sided: eq. 10 with one width pair per side of the peak, against a hand calculation and eq. 10."""

from __future__ import annotations

import numpy as np
import pytest

from cimloc.device.sided import log_sided_hmg, sided_exponent, sided_exponent_nb
from cimloc.maps.hmg import gaussian_like_exponent, log_hmg

SIG = np.array([[0.073, 0.020], [0.060, 0.031], [0.055, 0.024]])
ALP = np.array([[0.0, 0.67], [0.0, 0.36], [0.012, 0.86]])


def test_each_side_takes_its_own_widths():
    # by hand: 30 mV below the X peak, g = d^2 / (sigma_lo (alpha_lo + |d|)) = 0.03 / 0.073 with alpha 0;
    # 30 mV above it, 0.03^2 / (0.020 (0.67 + 0.03))
    assert sided_exponent(-0.03, SIG[0], ALP[0]) == pytest.approx(0.03 / 0.073, rel=1e-12)
    assert sided_exponent(0.03, SIG[0], ALP[0]) == pytest.approx(0.03**2 / (0.020 * 0.70), rel=1e-12)
    assert sided_exponent(0.0, SIG[0], ALP[0]) == 0.0
    d = np.random.default_rng(0).uniform(-0.5, 0.5, 500)
    for a in range(3):
        ref = np.array([sided_exponent_nb(x, SIG[a, 0], SIG[a, 1], ALP[a, 0], ALP[a, 1]) for x in d])
        np.testing.assert_allclose(sided_exponent(d, SIG[a], ALP[a]), ref, rtol=1e-15, atol=0)


def test_equal_sides_are_eq_10_and_the_model_peaks_at_its_centre():
    rng = np.random.default_rng(1)
    v = rng.uniform(0, 1, (400, 3))
    mu = np.array([0.49, 0.47, 0.47])
    sym_s, sym_a = np.repeat(SIG[:, :1], 2, axis=1), np.repeat(ALP[:, 1:], 2, axis=1)
    np.testing.assert_array_equal(
        sided_exponent(v - mu, sym_s, sym_a), gaussian_like_exponent(v - mu, SIG[:, 0], ALP[:, 1])
    )
    np.testing.assert_array_equal(log_sided_hmg(v, mu, sym_s, sym_a), log_hmg(v, mu, SIG[:, 0], ALP[:, 1]))
    # the sided model's maximum is at mu (-ln 3), not moved by the unequal sides
    ln = log_sided_hmg(v, mu, SIG, ALP)
    assert ln.max() < log_sided_hmg(mu, mu, SIG, ALP) == pytest.approx(-np.log(3))
    # and it is asymmetric: the same distance below and above the peak gives different currents
    assert log_sided_hmg(mu - [0.1, 0, 0], mu, SIG, ALP) != pytest.approx(log_sided_hmg(mu + [0.1, 0, 0], mu, SIG, ALP))
