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
    assert np.allclose(card.programming_for(mu), [0.05, -0.02, 0.0])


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
