"""cimloc.device.fit and cimloc.device.model: fits recover known parameters, eq. 6-9 hold together."""

from __future__ import annotations

import numpy as np
import pytest

from cimloc.device.errors import DeviceInputError
from cimloc.device.fit import fit_compact, fit_gaussian_like, fit_hmg, fitted_region, rms_log10_error, tail_slopes
from cimloc.device.model import (
    CompactParams,
    compact_current,
    drive_voltages,
    hmg_log_current,
    hmg_log_current_nb,
    near_peak_current,
    peak_voltage,
    saturation_currents,
    subthreshold_current,
    thermal_voltage,
    vout_saturation,
)
from cimloc.maps.hmg import log_gaussian_like, log_hmg


def test_eq10_fit_recovers_its_parameters():
    v = np.linspace(0, 1, 201)
    i = 2.5e-6 * np.exp(log_gaussian_like(v - 0.46, 0.017, 1.08))
    f = fit_gaussian_like(v, i)
    assert f.i0_A == pytest.approx(2.5e-6, rel=1e-6) and f.mu_V == pytest.approx(0.46, abs=1e-7)
    assert f.sigma_V == pytest.approx(0.017, rel=1e-5) and f.alpha_V == pytest.approx(1.08, rel=1e-4)
    assert f.rms_log10 < 1e-8 and f.n_points == fitted_region(i).sum()
    assert np.allclose(f.log_current(v), np.log(i))


def test_eq11_fit_recovers_its_parameters_on_a_3d_grid():
    g = np.linspace(0, 1, 11)
    pts = np.stack([x.ravel() for x in np.meshgrid(g, g, g, indexing="ij")], axis=1)
    mu = np.array([0.46, 0.49, 0.52])
    i = 8e-6 * np.exp(log_hmg(pts, mu, 0.04, 0.13))
    h = fit_hmg(pts, i)
    assert h.i0_A == pytest.approx(8e-6, rel=1e-5) and np.allclose(h.mu_V, mu, atol=1e-6)
    assert h.sigma_V == pytest.approx(0.04, rel=1e-5) and h.alpha_V == pytest.approx(0.13, rel=1e-4)
    assert h.rms_log10 < 1e-8
    with pytest.raises(DeviceInputError, match="field 'v_V'"):
        fit_hmg(pts[:, :2], i)


def test_rms_error_counts_only_the_region_above_the_floor():
    i = np.array([1.0, 1e-2, 1e-4])
    model = np.log(i) + np.array([0.0, np.log(10.0), 100.0])  # 1 decade off, then way off below floor
    assert rms_log10_error(model, i, rel_floor=1e-3) == pytest.approx(np.sqrt(0.5))


def test_tail_slopes_of_exponential_tails():
    vt = thermal_voltage(27.0)
    v = np.linspace(0, 1, 501)
    i = 1.0 / (np.exp(-(v - 0.5) / (1.5 * vt)) + np.exp((v - 0.5) / (1.7 * vt)))
    t = tail_slopes(v, i)
    assert t.n_left == pytest.approx(1.5, rel=1e-3) and t.n_right == pytest.approx(1.7, rel=1e-3)
    assert t.mV_per_decade_left == pytest.approx(1.5 * vt * np.log(10) * 1e3, rel=1e-3)
    assert t.nonlinearity_left < 1e-3 and t.nonlinearity_right < 1e-3


def test_eq6_eq7_eq8_are_consistent():
    vdd, vtn, vtp, beta, lam = 1.0, 0.3, 0.35, 2e-5, 0.2
    vin = np.linspace(0.4, 0.6, 21)
    vn, vp = drive_voltages(vin, vdd, vtn, vtp)
    vout = vout_saturation(vn, vp, vdd, beta, beta, lam, lam)  # eq. 7
    i_n, i_p = saturation_currents(vn, vp, vout, vdd, beta, beta, lam, lam)  # eq. 6
    assert np.allclose(i_n, i_p)
    # with lambda -> 0, eq. 6-7 give beta Vn Vp (2 + lambda VDD) / (Vn + Vp) -> 2 x eq. 8
    assert np.allclose(i_n, near_peak_current(vn, vp, beta) * (2 + lam * vdd))
    v = np.linspace(0.2, 0.8, 6001)
    vn, vp = drive_voltages(v, vdd, vtn, vtp)
    peak = v[np.argmax(near_peak_current(vn, vp, beta))]
    assert peak == pytest.approx(peak_voltage(vdd, vtn, vtp), abs=1e-4)


def test_compact_model_peak_moves_by_d_and_tails_follow_eq9():
    p = CompactParams(1.0, 0.29, 0.37, 2.6e-5, 1.6)
    v = np.linspace(0, 1, 100001)
    for d in (-0.1, 0.0, 0.07):
        q = p.programmed(d)
        assert v[np.argmax(compact_current(v, q))] == pytest.approx(peak_voltage(1.0, 0.29, 0.37) + d, abs=2e-5)
    vt = thermal_voltage(27.0)
    low = np.array([0.0, 0.05])
    vn, _ = drive_voltages(low, 1.0, p.vth_n_V, p.vth_p_V)
    eq9 = subthreshold_current(vn, p.beta_A_per_V * p.n_ideality * vt, p.n_ideality, vt)
    assert np.allclose(compact_current(low, p), eq9, rtol=0.02)


def test_compact_fit_recovers_its_parameters():
    p = CompactParams(1.0, 0.29, 0.37, 2.6e-5, 1.6)
    v = np.linspace(0, 1, 201)
    q = fit_compact(v, compact_current(v, p), 1.0)
    assert q.vth_n_V == pytest.approx(0.29, abs=1e-5) and q.vth_p_V == pytest.approx(0.37, abs=1e-5)
    assert q.beta_A_per_V == pytest.approx(2.6e-5, rel=1e-4) and q.n_ideality == pytest.approx(1.6, rel=1e-4)


def test_card_current_model_numba_equals_numpy():
    rng = np.random.default_rng(0)
    v = rng.uniform(0, 1, (200, 3))
    mu = rng.uniform(0.3, 0.7, (200, 3))
    a = hmg_log_current(v, mu, 8e-6, 0.04, 0.13)
    b = hmg_log_current_nb(v, mu, np.log(8e-6), 0.04, 0.13)
    assert np.allclose(a, b, rtol=1e-12, atol=1e-12)
    assert hmg_log_current(mu[:1], mu[:1], 8e-6, 0.04, 0.13)[0] == pytest.approx(np.log(8e-6 / 3))
    with pytest.raises(DeviceInputError):
        hmg_log_current(v, mu, -1.0, 0.04, 0.13)


def test_column_fit_recovers_per_side_widths_and_the_floor():
    from cimloc.device.column_fit import fit_column

    g = np.linspace(0, 1, 11)
    pts = np.stack([x.ravel() for x in np.meshgrid(g, g, g, indexing="ij")], axis=1)
    mu = np.array([0.46, 0.49, 0.53])
    sig = np.array([[0.05, 0.022], [0.05, 0.033], [0.045, 0.026]])
    alp = np.array([[0.08, 0.45], [0.1, 0.23], [0.05, 0.7]])
    # the sided model written out by hand: eq. 10's exponent with the widths of each side
    d = pts - mu
    s, a = np.where(d < 0, sig[:, 0], sig[:, 1]), np.where(d < 0, alp[:, 0], alp[:, 1])
    i = 6e-6 / np.exp(d * d / (s * (a + np.abs(d)))).sum(axis=1) + 2e-9
    f = fit_column(pts, i, peak_V=mu)
    assert f.i0_A == pytest.approx(6e-6, rel=1e-4) and f.leak_A == pytest.approx(2e-9, rel=1e-3)
    np.testing.assert_array_equal(f.mu_V, mu)  # the centre is the given peak, not fitted
    np.testing.assert_allclose(f.sigma_V, sig, rtol=1e-3)
    np.testing.assert_allclose(f.alpha_V, alp, rtol=1e-2)
    assert f.rms_log10 < 1e-5 and f.rms_log10_all < 1e-5 and f.n_points == len(i)
    np.testing.assert_allclose(f.log_current(pts), np.log(i), atol=1e-4)
    # equal widths on both sides: the paper's eq. 10 / 11 (log_hmg) exactly
    from cimloc.device.sided import log_sided_hmg

    w = np.stack([sig[:, 0], sig[:, 0]], axis=1), np.stack([alp[:, 0], alp[:, 0]], axis=1)
    np.testing.assert_array_equal(log_sided_hmg(pts, mu, *w), log_hmg(pts, mu, sig[:, 0], alp[:, 0]))


def test_peak_polynomial_and_its_jacobian():
    from cimloc.device.column_fit import fit_peak_poly, peak_poly_features, peak_poly_jacobian

    rng = np.random.default_rng(1)
    D = rng.uniform(-0.4, 0.4, (30, 3))
    coef = rng.normal(0, 1, (3, 10))
    lncoef = rng.normal(0, 1, 10)
    F = peak_poly_features(D)
    assert F.shape == (30, 10) and np.allclose(F[:, 0], 1) and np.allclose(F[:, 7], D[:, 0] * D[:, 1])
    p = fit_peak_poly(D, F @ coef.T, F @ lncoef)
    np.testing.assert_allclose(p["peak_coef"], coef, atol=1e-10)
    np.testing.assert_allclose(p["ln_ipeak_coef"], lncoef, atol=1e-10)
    assert p["rms_mV"] < 1e-9
    # Jacobian against central differences
    h = 1e-6
    J = np.einsum("at,tb->ab", coef, peak_poly_jacobian(D[0]))
    for b in range(3):
        e = np.zeros(3)
        e[b] = h
        num = (peak_poly_features(D[0] + e) - peak_poly_features(D[0] - e)) @ coef.T / (2 * h)
        np.testing.assert_allclose(J[:, b], num, rtol=1e-6, atol=1e-8)
