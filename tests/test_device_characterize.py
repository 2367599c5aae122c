"""``cimloc characterize`` (cimloc.device.characterize) for real with ngspice: the curves' physics, the fits, the card.

One module-scoped run of the command (no Monte Carlo, no load sweep, which the shipped
card's own tests cover, and the column table at four times the shipped grid step, every
fourth node of the same grid: 13 runs of 11 copies x 11^2 points, 106 s of ngspice CPU
measured at load ~10) feeds every test here.
"""

from __future__ import annotations

import numpy as np
import pytest

from cimloc import cli
from cimloc.device.analyses import dc_sweep_1d
from cimloc.device.card import DeviceCard, load_default_card
from cimloc.device.fit import tail_slopes
from cimloc.device.model import CompactParams, compact_current
from cimloc.device.plots import FIGURES
from cimloc.device.spice import INPUTS, InverterSpec


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("characterize")
    rc = cli.main(
        [
            "characterize",
            "--pdk",
            "freepdk45",
            "--corner",
            "nom",
            "-o",
            str(out / "card.json"),
            "--plots",
            str(out / "plots"),
            "--mc-trials",
            "0",
            "--no-load-sweep",
            "--table-step",
            "0.2",
        ]
    )
    assert rc == 0
    return DeviceCard.load(out / "card.json"), out / "plots"


def _sweep(card, a):
    c = card.curves["dc_1d"]
    return np.asarray(c["v_V"]), np.asarray(c[f"i_{a}_A"])


def test_writes_the_card_and_the_five_figures(run):
    card, plots = run
    figures = [p for p in plots.iterdir() if not p.name.startswith(".")]  # beside cimloc's hidden output marker
    assert sorted(p.name for p in figures) == sorted(FIGURES)
    for p in figures:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    assert card.meta["command"].startswith("cimloc characterize --pdk freepdk45 --corner nom")


def test_one_input_sweep_has_a_single_peak_near_half_vdd(run):
    card, _ = run
    for a in INPUTS:
        v, i = _sweep(card, a)
        region = i >= 1e-3 * i.max()
        inner = np.nonzero(region)[0][1:-1]
        maxima = [k for k in inner if i[k] > i[k - 1] and i[k] >= i[k + 1]]
        assert len(maxima) == 1
        assert abs(v[maxima[0]] - card.vdd_V / 2) < 0.1


def test_log_tails_are_straight_with_a_subthreshold_slope(run):
    card, _ = run
    for a in INPUTS:
        t = tail_slopes(*_sweep(card, a))
        assert t.nonlinearity_left < 0.10 and t.nonlinearity_right < 0.10
        assert 1.0 < t.n_left < 2.0 and 1.0 < t.n_right < 2.0


def test_new_user_orientation_numbers(run):
    # the stack peaks near 0.465 V at about 2.3 uA and falls about tenfold per 0.1 V in the tails
    card, _ = run
    pk = card.fits["peaks_1d"]["X"]
    assert pk["mu_V"] == pytest.approx(0.465, abs=0.02) and pk["i_peak_A"] == pytest.approx(2.3e-6, rel=0.15)
    t = card.fits["tails_X"]
    assert 70 < t["mV_per_decade_left"] < 130 and 70 < t["mV_per_decade_right"] < 130


def test_eq10_and_eq11_fit_errors(run):
    card, _ = run
    for a in INPUTS:
        f = card.fits[f"eq10_1d_{a}"]
        assert f["rms_log10"] < 0.15 and f["v_range_V"][1] - f["v_range_V"][0] > 0.5
    assert card.fits["eq11_3d"]["rms_log10"] == card.fit_rms_log10 < 0.25
    assert card.fits["eq11_3d_on_1d_X_rms_log10"] < 0.1


def test_mu_of_d_is_monotonic_with_unchanged_peak_current(run):
    card, _ = run
    p = card.curves["programming"]
    mu, ip = np.asarray(p["mu_V"]), np.asarray(p["i_peak_A"])
    assert np.all(np.diff(mu) > 0) and p["d_V"][0] == -0.1 and p["d_V"][-1] == 0.1
    assert 0.9 < card.dmu_dD < 1.3
    assert ip.max() / ip.min() < 1.1


def test_compact_model_approximates_spice(run):
    card, _ = run
    v, i = _sweep(card, "X")
    c = card.fits["compact"]
    assert c["rms_log10"] < 0.1
    params = CompactParams(c["vdd_V"], c["vth_n_V"], c["vth_p_V"], c["beta_A_per_V"], c["n_ideality"], c["temp_C"])
    fine = np.linspace(0, 1, 20001)
    spice_mu = np.asarray(card.curves["programming"]["mu_V"])
    for d, mu in zip(card.curves["programming"]["d_V"], spice_mu):
        compact_mu = fine[np.argmax(compact_current(fine, params.programmed(d)))]
        assert abs(compact_mu - mu) < 0.02  # the compact model moves by D, SPICE by ~1.1 D


def test_settles_to_the_dc_current(run):
    card, _ = run
    tr = card.curves["transient"]
    i = np.asarray(tr["i_A"])
    assert abs(i[-1] / tr["i_final_A"] - 1) < 0.01 and i[0] < 1e-2 * tr["i_final_A"]
    assert 1.0 < card.settle_ns < 30.0


def test_matches_the_shipped_card(run):
    """Regenerated with ngspice, the card matches the shipped one within the stated tolerances."""
    new, _ = run
    old = load_default_card("nom")
    assert new.i0_A == pytest.approx(old.i0_A, rel=0.02)
    assert new.sigma_V == pytest.approx(old.sigma_V, rel=0.03)
    assert new.alpha_V == pytest.approx(old.alpha_V, rel=0.05)
    assert np.allclose(new.mu0_xyz_V, old.mu0_xyz_V, atol=0.003)
    assert new.dmu_dD == pytest.approx(old.dmu_dD, rel=0.01)
    assert np.allclose(new.dmu_dvth, old.dmu_dvth, atol=0.02)
    assert np.allclose(new.dlnI0_dvth, old.dlnI0_dvth, atol=0.1)
    assert new.settle_ns == pytest.approx(old.settle_ns, rel=0.05)
    assert new.fit_rms_log10 == pytest.approx(old.fit_rms_log10, abs=0.01)
    # the column model (format version 3) and the programmed columns' 3-D peaks (format version 2)
    np.testing.assert_allclose(new.peak0_V, old.peak0_V, atol=0.002)
    np.testing.assert_allclose(new.dpeak_dD, old.dpeak_dD, atol=0.01)
    np.testing.assert_allclose(new.dpeak_dvth, old.dpeak_dvth, atol=0.02)
    np.testing.assert_allclose(new.column_mu0_V, old.column_mu0_V, atol=0.003)
    np.testing.assert_allclose(new.column_sigma_V, old.column_sigma_V, rtol=0.05)
    assert new.leak_A == pytest.approx(old.leak_A, rel=0.1)
    assert new.column_fit_rms_log10 == pytest.approx(old.column_fit_rms_log10, abs=0.01)
    # the 3-D column table (format version 4), sampled at every fourth node of the shipped grid: the same
    # currents where ngspice resolves them (the stored quantum is 0.004 nat; measured 2026-12-25: within
    # 0.008 nat, 68 % of the samples); within a few ABSTOL of the 1 pA floor the DC sweep's continuation from
    # the previous point (0.2 V away instead of 0.05 V) lands on another unresolved value, so there the
    # currents agree only within ABSTOL (measured: within 0.94 ABSTOL)
    nt, ot = new.column_table, old.column_table
    np.testing.assert_array_equal(nt.shifts_V, ot.shifts_V)
    assert (nt.lo_V, nt.step_V, nt.n) == (ot.lo_V, 4 * ot.step_V, (ot.n - 1) // 4 + 1)
    a, b = nt.ln_i, ot.ln_i[:, ::4, ::4, ::4]
    resolved = np.minimum(a, b) > np.log(100 * ot.floor_A)
    assert resolved.mean() > 0.6  # 69 % of the shipped samples are above 100 pA
    np.testing.assert_allclose(a[resolved], b[resolved], atol=0.02)
    np.testing.assert_allclose(np.exp(a[~resolved]), np.exp(b[~resolved]), atol=3 * ot.floor_A)
    for a in INPUTS:
        f, g = new.fits[f"eq10_1d_{a}"], old.fits[f"eq10_1d_{a}"]
        assert f["i0_A"] == pytest.approx(g["i0_A"], rel=0.02) and f["mu_V"] == pytest.approx(g["mu_V"], abs=0.002)
        assert f["sigma_V"] == pytest.approx(g["sigma_V"], rel=0.03)
        assert f["alpha_V"] == pytest.approx(g["alpha_V"], rel=0.05)
        assert np.max(np.abs(np.log10(_sweep(new, a)[1] / _sweep(old, a)[1]))) < 0.01


@pytest.mark.parametrize("corner", ["ff", "ss"])
def test_shipped_corner_cards_match_ngspice(corner):
    card = load_default_card(corner)
    s = dc_sweep_1d(InverterSpec(corner=corner))
    mu, ip = s.peak
    assert mu == pytest.approx(card.fits["peaks_1d"]["X"]["mu_V"], abs=0.002)
    assert ip == pytest.approx(card.fits["peaks_1d"]["X"]["i_peak_A"], rel=0.01)
