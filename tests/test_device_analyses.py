"""cimloc.device.analyses: array layouts, peak finding, settling, Monte Carlo (ngspice runs for real)."""

from __future__ import annotations

import numpy as np
import pytest

from cimloc.device.analyses import dc_grid_3d, dc_sweep_1d, dc_sweep_2d, monte_carlo_vth, peak_of, settling_time
from cimloc.device.card import load_default_card
from cimloc.device.errors import DeviceInputError, SpiceError
from cimloc.device.spice import InverterSpec


def test_peak_of_refines_below_the_sweep_step():
    v = np.arange(0.0, 1.0001, 0.01)
    i = 2e-6 * np.exp(-((v - 0.4637) ** 2) / (2 * 0.08**2))
    mu, ip = peak_of(v, i)
    assert abs(mu - 0.4637) < 1e-9 and abs(ip / 2e-6 - 1) < 1e-9
    with pytest.raises(SpiceError, match="sweep's edge"):
        peak_of(v[:40], i[:40])


def test_settling_time_of_an_exponential():
    t = np.linspace(0, 50e-9, 5001)
    tau, t0 = 2e-9, 1e-9
    i = np.where(t < t0, 0.0, 1e-6 * (1 - np.exp(-(t - t0) / tau)))
    assert settling_time(t, i, 1e-6, t0, tol=0.01) == pytest.approx(tau * np.log(100), rel=1e-3)
    with pytest.raises(SpiceError, match="not settled"):
        settling_time(t[:500], i[:500], 1e-6, t0)


def test_2d_and_3d_grids_are_laid_out_as_documented():
    spec = InverterSpec()
    line = dc_sweep_1d(spec, "X", step_V=0.25)
    s2 = dc_sweep_2d(spec, step_V=0.25)
    g3 = dc_grid_3d(spec, step_V=0.25)
    assert s2.i_A.shape == (5, 5) and g3.i_A.shape == (5, 5, 5)
    # row V_Y = VDD/2 of the 2-D sweep and the (V_Y, V_Z) = VDD/2 line of the cube are the X sweep
    assert np.allclose(s2.i_A[2, :], line.i_A, rtol=1e-6)
    assert np.allclose(g3.i_A[:, 2, 2], line.i_A, rtol=1e-6)
    pts = s2.points()
    assert np.allclose(pts[7], [0.5, 0.25, 0.5])  # row-major over (V_Y, V_X)
    assert np.allclose(g3.points()[1 * 25 + 2 * 5 + 3], [0.25, 0.5, 0.75])
    # the current is small when any input is far from its peak (the harmonic mean)
    assert g3.i_A[0, 2, 2] < 1e-2 * g3.i_A.max() and g3.i_A[2, 2, 4] < 1e-2 * g3.i_A.max()


def test_1d_sweep_of_z_with_other_fixed_inputs():
    s = dc_sweep_1d(InverterSpec(), "z", step_V=0.02, fixed_V=[0.45, 0.47, 0.0])
    assert s.input == "Z" and s.v_V.shape == s.i_A.shape == (51,)
    assert np.all(s.i_A > 0) and 0.3 < s.peak[0] < 0.6
    with pytest.raises(DeviceInputError, match="field 'input'"):
        dc_sweep_1d(InverterSpec(), "W")


def test_monte_carlo_is_seeded_and_matches_the_linear_sensitivities():
    card = load_default_card("nom")
    sigma, n, seed = 0.02, 8, 7
    mc = monte_carlo_vth(sigma, n, seed=seed, step_V=0.01)
    assert np.array_equal(mc.delvto_V, np.random.default_rng(seed).normal(0.0, sigma, (n, 6)))
    assert mc.mu_V.shape == mc.i_peak_A.shape == (n, 3)
    # first-order prediction of every trial's peak shift from the card's sensitivities
    predicted = mc.delvto_V @ card.dmu_dvth.T
    assert np.sqrt(np.mean((mc.mu_V - mc.mu0_V - predicted) ** 2)) < 0.2 * sigma
    assert np.all(mc.std_mu_V > 0.3 * sigma) and np.all(mc.std_mu_V < 3 * sigma)
    with pytest.raises(DeviceInputError, match="n_trials"):
        monte_carlo_vth(sigma, 1, seed=1)
