"""cimloc.device.card: the shipped cards, JSON round trip, validation, the card's current model."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cimloc.device.card import DeviceCard, default_card_path, load_default_card
from cimloc.device.errors import DeviceInputError
from cimloc.device.fit import rms_log10_error
from cimloc.device.spice import TRANSISTORS
from cimloc.errors import FormatError


@pytest.fixture(scope="module")
def cards():
    return {c: load_default_card(c) for c in ("nom", "ff", "ss")}


def test_shipped_cards_are_package_data_with_every_field(cards):
    for corner, card in cards.items():
        assert default_card_path(corner).parent.name == "cards"
        assert card.pdk == "freepdk45" and card.corner == corner
        assert (card.vdd_V, card.w_m, card.l_m, card.c_load_F) == (1.0, 90e-9, 50e-9, 10e-15)
        assert card.dmu_dvth.shape == (3, 6) and card.dlnI0_dvth.shape == (6,)
        assert card.mu0_xyz_V.shape == (3,) and card.mu0_V == pytest.approx(card.mu0_xyz_V.mean())
        assert card.transistors == TRANSISTORS
        assert card.meta["ngspice"].startswith("ngspice-") and "characterize" in card.meta["command"]
        assert 0 < card.settle_ns < 50 and 0 < card.fit_rms_log10 < 0.25
        # format 4: the column table, measured at the card's own design point
        assert card.column_table is not None and card.to_dict()["format_version"] == 4
        assert card.column_table.shifts_V.shape == (13, 3) and card.meta["column_table"]


def test_the_three_corners_give_distinct_cards(cards):
    ip = {c: cards[c].fits["peaks_1d"]["X"]["i_peak_A"] for c in cards}
    assert ip["ff"] > 1.2 * ip["nom"] and ip["nom"] > 1.2 * ip["ss"]
    for a, b in (("nom", "ff"), ("nom", "ss"), ("ff", "ss")):
        assert abs(cards[a].i0_A / cards[b].i0_A - 1) > 0.1
        assert abs(cards[a].settle_ns / cards[b].settle_ns - 1) > 0.1
    assert cards["ff"].settle_ns < cards["nom"].settle_ns < cards["ss"].settle_ns


def test_round_trip_and_validation(tmp_path, cards):
    card = cards["nom"]
    p = card.save(tmp_path / "c.json")
    back = DeviceCard.load(p)
    assert back.to_dict() == card.to_dict()
    d = json.loads(p.read_text())
    for field, value, msg in [
        ("dmu_dvth", [[0.0] * 6] * 2, "shape \\(3, 6\\)"),
        ("sigma_V", -0.01, "> 0"),
        ("i0_A", "big", "finite number"),
        ("kind", "cimloc.maps.HMGM", "expected a 'cimloc.device.DeviceCard'"),
        ("transistors", list(reversed(TRANSISTORS)), "transistor order"),
    ]:
        bad = dict(d, **{field: value})
        q = tmp_path / f"bad_{field}.json"
        q.write_text(json.dumps(bad))
        with pytest.raises(FormatError, match=f"bad_{field}.json.*field '{field}'.*{msg}"):
            DeviceCard.load(q)
    missing = {k: v for k, v in d.items() if k != "settle_ns"}
    (tmp_path / "m.json").write_text(json.dumps(missing))
    with pytest.raises(FormatError, match="field 'settle_ns': missing"):
        DeviceCard.load(tmp_path / "m.json")
    with pytest.raises(DeviceInputError, match="shipped: freepdk45_ff, freepdk45_nom, freepdk45_ss"):
        load_default_card("tt")


def test_card_model_reproduces_its_own_simulated_curves(cards):
    card = cards["nom"]
    c = card.curves["grid_3d"]
    v = np.asarray(c["v_V"])
    pts = np.stack([x.ravel() for x in np.meshgrid(v, v, v, indexing="ij")], axis=1)
    i = np.asarray(c["i_A"]).ravel()
    assert rms_log10_error(card.log_current(pts), i) == pytest.approx(card.fit_rms_log10, abs=1e-6)
    line = np.asarray(card.curves["dc_1d"]["v_V"])
    pts1 = np.stack([line, np.full_like(line, 0.5), np.full_like(line, 0.5)], axis=1)
    assert rms_log10_error(card.log_current(pts1), card.curves["dc_1d"]["i_X_A"]) < 0.1
    # the peak of the model is I0 / 3 at the programmed means
    mu = card.programmed_mu([0.05, -0.02, 0.0])
    assert card.current(mu, mu) == pytest.approx(card.i0_A / 3)
    D, residual = card.programming_for(mu)
    assert np.allclose(D, [0.05, -0.02, 0.0], atol=1e-9) and np.abs(residual).max() < 1e-9
    # the column model (per-input, per-side widths, floor) is centred at the circuit's 3-D peak and
    # reproduces its fit over the samples it was fitted to (the grid and the programmed columns)
    np.testing.assert_array_equal(card.column_mu0_V, card.peak0_V)
    cs = card.curves["column_samples"]
    P = np.asarray(cs["v_V"]).shape[1]
    ln_fit = np.concatenate(
        [
            card.column_fit_log_current(pts, card.column_mu0_V),
            card.column_fit_log_current(
                np.asarray(cs["v_V"]).reshape(-1, 3),
                np.repeat(np.asarray(cs["peak_V"]), P, axis=0),
                np.repeat(np.asarray(cs["ln_ipeak_shift"]), P),
            ),
        ]
    )
    i_fit = np.concatenate([i, np.asarray(cs["i_A"]).ravel()])
    ok = i_fit > 0  # the fit leaves out the samples at ngspice's absolute tolerance that came out <= 0
    assert rms_log10_error(ln_fit[ok], i_fit[ok], rel_floor=0.0) == pytest.approx(card.column_fit_rms_log10, abs=1e-4)
    assert ok.sum() == card.fits["column"]["n_points"]
    # over the whole grid (every sample, not only those near the peak) better than the tied eq. 11 fit
    assert rms_log10_error(card.column_fit_log_current(pts, card.column_mu0_V), i, rel_floor=0.0) < rms_log10_error(
        card.log_current(pts), i, rel_floor=0.0
    )


def test_the_3d_peak_moves_with_its_own_pair_only(cards):
    for card in cards.values():
        g = card.curves["programming_3d"]
        D, peak = np.asarray(g["d_V"]), np.asarray(g["peak_V"])
        # the quadratic reproduces the ngspice grid within its stated residual (0.6-3.1 mV at worst)
        err_mV = 1e3 * np.abs(card.peak_at(D) - peak)
        assert err_mV.max() <= card.peak_poly["max_mV"] + 1e-3 and card.peak_poly["max_mV"] < 5
        J = card.dpeak_dD
        # own pair ~1.1 V/V; the other pairs move the 3-D peak by under 5 % of that, while the
        # 1-D peaks at VDD/2 (dmu_dvth, Fig. 3c's quantity) see 0.25-1.1 V/V from them
        assert np.all((np.diag(J) > 1.0) & (np.diag(J) < 1.2))
        off = J[~np.eye(3, dtype=bool)]
        assert np.abs(off).max() < 0.05
        pair_1d = card.dmu_dvth[:, :3] + card.dmu_dvth[:, 3:]
        assert pair_1d[~np.eye(3, dtype=bool)].min() > 0.25
        # the per-transistor central differences (+-50 mV, separate ngspice runs) add up to the
        # grid's slope
        own = np.array([card.dpeak_dvth[a, a] + card.dpeak_dvth[a, 3 + a] for a in range(3)])
        np.testing.assert_allclose(own, np.diag(J), rtol=0.02)


def test_programming_solves_the_coupled_nonlinear_peak(cards):
    card = cards["nom"]
    rng = np.random.default_rng(2)
    D0 = rng.uniform(-0.4, 0.4, (50, 3))
    target = card.programmed_mu(D0)
    D, residual = card.programming_for(target)
    np.testing.assert_allclose(D, D0, atol=1e-8)
    assert np.abs(residual).max() < 1e-9
    # the linear solve alone leaves the quadratic part (mV at these shifts)
    _, lin_res = card.programming_for(target, iterations=0)
    assert 5e-4 < np.abs(lin_res).max() < 0.05


def test_a_format_2_card_is_one_line_naming_the_file_and_field(tmp_path, cards):
    d = cards["nom"].to_dict()
    d["format_version"] = 2
    d["column_sigma_V"] = [0.025, 0.03, 0.018]
    p = tmp_path / "v2.json"
    p.write_text(json.dumps(d))
    with pytest.raises(FormatError) as exc:
        DeviceCard.load(p)
    msg = str(exc.value)
    assert "\n" not in msg and "v2.json" in msg and "field 'column_sigma_V'" in msg and "cimloc characterize" in msg


def test_a_format_3_card_is_read_without_a_column_table(tmp_path, cards):
    d = cards["nom"].to_dict()
    d["format_version"] = 3
    del d["column_table"]
    p = tmp_path / "v3.json"
    p.write_text(json.dumps(d))
    card = DeviceCard.load(p)
    assert card.column_table is None and card.to_dict()["format_version"] == 3
    with pytest.raises(DeviceInputError, match="column table"):
        card.column_log_current(np.zeros((1, 1, 3)), np.zeros((1, 3)))
    d["format_version"] = 4  # a format 4 card must have one
    p.write_text(json.dumps(d))
    with pytest.raises(FormatError) as exc:
        DeviceCard.load(p)
    assert "field 'column_table'" in str(exc.value) and "v3.json" in str(exc.value)


def test_an_old_card_is_one_line_naming_the_file_and_field(tmp_path, cards):
    d = cards["nom"].to_dict()
    old = {k: v for k, v in d.items() if k not in ("column_i0_A", "column_sigma_V", "leak_A")}
    old["format_version"] = 1
    p = tmp_path / "old.json"
    p.write_text(json.dumps(old))
    with pytest.raises(FormatError) as exc:
        DeviceCard.load(p)
    msg = str(exc.value)
    assert "\n" not in msg and "old.json" in msg and "field 'column_i0_A'" in msg and "cimloc characterize" in msg


def test_shipped_variability_and_load_summaries(cards):
    card = cards["nom"]
    sv = card.curves["settle_vs_load"]
    assert np.all(np.diff(sv["settle_ns"]) > 0) and card.c_load_F in sv["c_load_F"]
    mc = card.curves["monte_carlo"]
    assert mc["sigma_vth_V"] == [0.01, 0.03, 0.05] and mc["n_trials"] == 30
    ratio = np.asarray(mc["std_mu_V"]) / np.asarray(mc["std_mu_linear_V"])
    assert np.all((ratio > 0.6) & (ratio < 1.4))
    # each input's peak is most sensitive to its own two transistors; the pair adds up to dmu/dD
    for a in range(3):
        own = card.dmu_dvth[a, a] + card.dmu_dvth[a, 3 + a]
        assert own == pytest.approx(card.dmu_dD, rel=0.05)


def test_settling_at_a_load_interpolates_the_ngspice_sweep(cards):
    from dataclasses import replace

    from cimloc.device.analyses import transient_step
    from cimloc.device.characterize import DEFAULT_SPEC, SETTLE_LOADS_F

    for card in cards.values():
        sv = card.curves["settle_vs_load"]
        assert sv["c_load_F"] == list(SETTLE_LOADS_F)  # every shipped card has the whole sweep
        assert card.settle_ns_at(card.c_load_F) == card.settle_ns
        assert card.settle_ns_at(10e-15) == card.settle_ns
        for c, t in zip(sv["c_load_F"], sv["settle_ns"]):
            assert card.settle_ns_at(c) == t  # exact at the simulated loads
    nom = cards["nom"]
    # between the simulated loads: a power law, within 1% of a fresh ngspice run
    sim = transient_step(replace(DEFAULT_SPEC, c_load_F=12.5e-15)).settle_ns
    assert nom.settle_ns_at(12.5e-15) == pytest.approx(sim, rel=0.01)
    assert nom.settle_ns_at(10e-15) < nom.settle_ns_at(12.5e-15) < nom.settle_ns_at(15e-15)
    for bad in (0.5e-15, 31e-15, 1e-12):
        with pytest.raises(DeviceInputError, match=r"outside the range.*1, 3, 5, 10, 15, 20, 30 fF"):
            nom.settle_ns_at(bad)
    for bad in (0.0, -1e-15, float("nan"), "ten"):
        with pytest.raises(DeviceInputError, match="c_load_F"):
            nom.settle_ns_at(bad)
    # a card without the sweep knows its own load only
    bare = replace(nom, curves={k: v for k, v in nom.curves.items() if k != "settle_vs_load"})
    assert bare.settle_ns_at(nom.c_load_F) == nom.settle_ns
    with pytest.raises(DeviceInputError, match="outside the range"):
        bare.settle_ns_at(17e-15)


def test_one_parser_for_card_specs(tmp_path, cards):
    from cimloc.device.card import load_card
    from cimloc.errors import InputError

    def same(a, b):
        return json.dumps(a.to_dict(), sort_keys=True) == json.dumps(b.to_dict(), sort_keys=True)

    # a config's "default:<corner>", a bare corner (cimloc fit --device-card) and a card path
    for spec in ("default:nom", "nom", "NOM", str(default_card_path("nom"))):
        assert same(load_card(spec), cards["nom"]), spec
    assert same(load_card("default:ss"), cards["ss"]) and same(load_card("ss"), cards["ss"])
    copy = tmp_path / "mycard.json"
    cards["ff"].save(copy)
    assert same(load_card(copy), cards["ff"])
    with pytest.raises(DeviceInputError, match="no shipped device card"):
        load_card("tt")
    with pytest.raises(InputError, match="file not found"):
        load_card(tmp_path / "missing.json")
