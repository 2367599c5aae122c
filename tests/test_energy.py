"""Energy and latency model of the FG-CIM (Fig. 12b, 13) and the ``cimloc energy`` command."""

import json

import pytest

from cimloc.cim import CimError, load_preset
from cimloc.cim.array import load_card
from cimloc.cim.energy import (
    PAPER_REFERENCE,
    ArrayActivity,
    array_activity,
    array_settling,
    estimate_energy,
    frame_time_s,
    pixel_latency_ns,
)
from cimloc.cim.workload import localization_workload
from cimloc.cli import main


@pytest.fixture(scope="module")
def card():
    return load_card(load_preset("fgcim45").device_card)


@pytest.fixture(scope="module")
def workload(card):
    return localization_workload(load_preset("fgcim45"), particles=100, pixels=185, n_components=50, card=card, seed=0)


def test_frame_time_of_the_preset(card):
    cfg = load_preset("fgcim45")
    lat = pixel_latency_ns(cfg, card)
    # array settling from the shipped card's ngspice sweep at the preset's stated array load
    assert cfg.array_settle_ns is None and cfg.array_load_F == 17e-15
    assert lat["array_settle"] == card.settle_ns_at(cfg.array_load_F)
    assert lat["array_settle"] == pytest.approx(11.0, rel=0.02)  # the paper's Fig. 12a
    assert "Fig. 12a" in cfg.source_of("array_load_F") and "states no load" in cfg.source_of("array_load_F")
    st = array_settling(cfg, card)
    assert st["source"] == "card" and st["load_F"] == 17e-15 and st["card_settle_ns"] == card.settle_ns
    assert lat["total"] == pytest.approx(lat["dac"] + lat["array_settle"] + lat["log_adc"])
    t = frame_time_s(cfg, card, 100, 185)
    assert t == pytest.approx(100 * 185 * lat["total"] * 1e-9)
    assert frame_time_s(cfg, card, 200, 185) == pytest.approx(2 * t)
    assert t == pytest.approx(1.33e-3, rel=0.05)  # the paper's frame time
    # at the card's own 10 fF the column settles in settle_ns
    at_card = cfg.with_overrides({"array_load_F": 10e-15})
    assert pixel_latency_ns(at_card, card)["array_settle"] == card.settle_ns
    # the override still wins, and says so
    paper = cfg.with_overrides({"array_settle_ns": 11.0})
    assert pixel_latency_ns(paper, card)["total"] == pytest.approx(72.0)
    assert array_settling(paper, card)["source"] == "override"
    # a load outside the card's sweep, or not a load at all
    with pytest.raises(CimError, match=r"array_load_F.*outside the range"):
        pixel_latency_ns(cfg.with_overrides({"array_load_F": 50e-15}), card)
    for bad in (0.0, -1e-15, float("nan"), "17 fF"):
        with pytest.raises(CimError, match="array_load_F"):
            cfg.with_overrides({"array_load_F": bad})


def test_energy_breakdown_from_simulated_currents(card, workload):
    cfg = load_preset("fgcim45")
    act = array_activity(workload.array, workload.points)
    assert act.evaluations == 100 * 185 and act.physical_columns == 100
    # the array's power is computed from the currents: VDD x mean summed current
    ev = workload.array.evaluate(workload.points, path="direct")
    assert act.mean_current_A == pytest.approx(ev.currents_A.mean())
    rep = estimate_energy(cfg, card, act, 100, 185)
    assert rep.power_W["array"] == pytest.approx(card.vdd_V * act.mean_current_A)
    # converters: the paper's 74% / 19% of ~17 uW are what the preset was calibrated to
    assert rep.power_W["log_adc"] == pytest.approx(0.74 * 17e-6 * 1.33e-3 / rep.frame_time_s, rel=1e-3)
    assert rep.power_W["dac"] == pytest.approx(0.19 * 17e-6 * 1.33e-3 / rep.frame_time_s, rel=1e-3)
    assert sum(rep.shares.values()) == pytest.approx(1.0)
    # reported beside the paper's 7%
    d = rep.to_dict()
    assert d["paper"]["shares"]["array"] == 0.07 and 0.0 < d["shares"]["array"] < 1.0
    assert "array" in rep.table() and "7%" in rep.table()
    # digital baseline: per-tuple energy x K N M, same frame rate
    tuples = 100 * 185 * act.n_components
    assert rep.digital_tuples == tuples
    per = (7 * 0.03 + 6 * 0.2) * 1e-12
    assert rep.digital_arith_energy_J == pytest.approx(tuples * per)
    assert rep.digital_energy_J == pytest.approx(tuples * (per + 2 * 10e-12))
    assert rep.ratio_vs_digital > rep.ratio_vs_digital_arith > 1.0


def test_power_barely_grows_with_columns(card):
    cfg = load_preset("fgcim45")
    base = ArrayActivity(
        mean_current_A=1e-6,
        evaluations=18500,
        bank_switch_fraction=0.0,
        physical_columns=100,
        n_banks=1,
        n_components=100,
    )
    more = ArrayActivity(**{**vars(base), "mean_current_A": 2e-6, "physical_columns": 200})
    r1 = estimate_energy(cfg, card, base, 100, 185)
    r2 = estimate_energy(cfg, card, more, 100, 185)
    # only the array term grows; the converters do not depend on the column count
    assert r2.energy_J["log_adc"] == r1.energy_J["log_adc"] and r2.energy_J["dac"] == r1.energy_J["dac"]
    assert r2.total_power_W - r1.total_power_W == pytest.approx(card.vdd_V * 1e-6)


def test_banking_energy_is_counted(card):
    cfg = load_preset("fgcim45").with_overrides({"banking.enabled": True, "banking.tiles": [2, 2, 1]})
    act = ArrayActivity(
        mean_current_A=1e-6,
        evaluations=100,
        bank_switch_fraction=0.25,
        physical_columns=140,
        n_banks=4,
        n_components=100,
    )
    rep = estimate_energy(cfg, card, act, 100, 185)
    expect = 100 * 185 * (cfg.banking.decode_energy_J + 0.25 * cfg.banking.switch_capacitance_F * card.vdd_V**2)
    assert rep.energy_J["banking"] == pytest.approx(expect)
    with pytest.raises(CimError):
        estimate_energy(cfg, card, act, 0, 185)


def test_energy_cli_table_and_json(capsys):
    assert (
        main(
            [
                "energy",
                "--preset",
                "fgcim45",
                "--particles",
                "20",
                "--pixels",
                "50",
                "--columns",
                "20",
                "--width-mode",
                "metres",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "frame time" in out and "ratio digital / CIM" in out and "log_adc" in out and "metres" in out
    # the array's settling: its load and where it came from
    assert "array settling" in out and "at 17 fF (device card freepdk45 nom" in out
    assert main(["energy", "--particles", "20", "--pixels", "50", "--columns", "20", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["particles"] == 20 and d["pixels"] == 50 and d["preset"] == "fgcim45"
    assert d["frame_time_ms"] == pytest.approx(20 * 50 * d["latency_ns"]["total"] * 1e-6)
    assert set(d["shares"]) == {"log_adc", "dac", "array"}
    assert d["paper"] == PAPER_REFERENCE
    assert d["settling"]["source"] == "card" and d["settling"]["load_F"] == 17e-15
    assert d["latency_ns"]["array_settle"] == d["settling"]["settle_ns"]


def test_energy_cli_bad_input(capsys):
    assert main(["energy", "--particles", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--particles" in err
    assert main(["energy", "--preset", "nope"]) == 2
    assert "unknown preset" in capsys.readouterr().err
