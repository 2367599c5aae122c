"""The column model's scalar kernels against eq. 10 and eq. 11 written out by hand and against
:func:`cimloc.maps.hmg.log_hmg`: one input's factor ``exp(g)`` and a column's current ``I0 / sum_a exp(g_a)``."""

import math

import numpy as np
import pytest

from cimloc.cim.column_kernels import axis_factor_nb, column_axis_factor_nb, column_current_nb
from cimloc.maps.hmg import log_hmg


def _g(d, sigma, alpha):
    """Eq. 10's exponent by hand: d^2 / (sigma (alpha + |d|))."""
    return d * d / (sigma * (alpha + abs(d)))


@pytest.mark.parametrize("d", [-0.31, -0.05, 0.0, 0.002, 0.12, 0.7])
def test_axis_factor_is_exp_of_eq10_exponent_on_the_side_of_the_peak(d):
    mu = 0.4
    lo, hi = (0.05, 0.02), (0.09, 0.11)  # (sigma, alpha) below and above the peak, V
    got = axis_factor_nb(mu + d, mu, lo[0], hi[0], lo[1], hi[1])
    side = lo if (mu + d) - mu < 0 else hi
    assert got == pytest.approx(math.exp(_g((mu + d) - mu, *side)), rel=1e-13)
    # equal widths on both sides: eq. 10 itself, symmetric about the peak
    sym = axis_factor_nb(mu + d, mu, 0.05, 0.05, 0.02, 0.02)
    assert sym == pytest.approx(math.exp(_g(d, 0.05, 0.02)), rel=1e-12)
    assert sym == pytest.approx(axis_factor_nb(mu - d, mu, 0.05, 0.05, 0.02, 0.02), rel=1e-12)
    assert got >= 1.0  # the factor is 1 at the peak and grows away from it


def test_column_axis_factor_reads_the_centre_and_widths_of_its_column_and_input():
    rng = np.random.default_rng(0)
    mu, sig, sig_hi, alp, alp_hi = (rng.uniform(0.02, 0.5, (4, 3)) for _ in range(5))
    for c in range(4):
        for a in range(3):
            v = 0.3
            want = axis_factor_nb(v, mu[c, a], sig[c, a], sig_hi[c, a], alp[c, a], alp_hi[c, a])
            assert column_axis_factor_nb(v, c, a, mu, sig, sig_hi, alp, alp_hi) == want


def test_column_current_is_eq11_and_log_hmg_plus_the_leak():
    rng = np.random.default_rng(1)
    for _ in range(50):
        mu = rng.uniform(0.0, 1.0, 3)
        v = rng.uniform(0.0, 1.0, 3)
        sigma, alpha = rng.uniform(0.03, 0.3), rng.uniform(0.0, 0.2)
        i0, leak = rng.uniform(0.5, 2.0), rng.uniform(0.0, 1e-3)
        f = [axis_factor_nb(v[a], mu[a], sigma, sigma, alpha, alpha) for a in range(3)]
        cur = column_current_nb(i0, f[0], f[1], f[2], leak)
        by_hand = i0 / sum(math.exp(_g(v[a] - mu[a], sigma, alpha)) for a in range(3)) + leak
        assert cur == pytest.approx(by_hand, rel=1e-12)
        assert cur - leak == pytest.approx(i0 * math.exp(log_hmg(v, mu, sigma, alpha)), rel=1e-12)
    # at the peak every factor is 1: the current is I0 / 3 plus the floor
    assert column_current_nb(3.0, 1.0, 1.0, 1.0, 0.25) == 1.25


def test_column_current_keeps_float32_inputs_in_float32():
    f = np.float32
    cur = column_current_nb(f(1.0), f(1.5), f(2.25), f(4.0), f(0.0))
    assert isinstance(cur, np.float32 | float)
    assert np.float32(cur) == np.float32(1.0) / ((np.float32(1.5) + np.float32(2.25)) + np.float32(4.0))


def test_exp_nb_is_numpys_exp_to_float64_rounding_scale():
    from numba import njit

    from cimloc.cim.column_kernels import exp_nb, grid_cell_nb

    x = np.concatenate([np.linspace(-60.0, 5.0, 20001), [0.0, -700.0, 700.0]])
    got = njit(lambda a: np.array([exp_nb(v) for v in a]))(x)
    np.testing.assert_allclose(got, np.exp(x), rtol=1e-9, atol=0)
    # the grid cell: first node clamped into the grid, the weight extrapolates outside it
    cell = njit(lambda v: grid_cell_nb(v, 0.1, 20.0, 5))
    assert cell(0.1) == (0, 0.0) and cell(0.175)[0] == 1 and cell(0.175)[1] == pytest.approx(0.5)
    assert cell(0.0) == (0, pytest.approx(-2.0)) and cell(0.4)[0] == 3 and cell(0.4)[1] == pytest.approx(3.0)
