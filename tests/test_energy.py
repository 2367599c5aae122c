"""Energy and latency of the FG-CIM from circuit parameters (Fig. 12b, 13) and ``cimloc energy``.

Every expected number here is a hand calculation from the preset's physical parameters
(C V^2, C V dV, V I t, C dV / I, tau ln 2^(b+1)), an enumeration, or ngspice; none is a
number the code took from the paper.
"""

import json
import math

import numpy as np
import pytest

from cimloc.cim import CimError, load_preset
from cimloc.cim import circuits as cc
from cimloc.cim.energy import (
    PAPER_REFERENCE,
    ArrayActivity,
    array_activity,
    estimate_energy,
    frame_time_s,
    pixel_latency_ns,
)
from cimloc.cim.energy_table import report_table
from cimloc.cim.loads import gate_charge_capacitance, output_node_capacitance
from cimloc.cli import main
from cimloc.device.card import load_card
from cimloc.studies.workload import localization_workload

K, N = 100, 185


@pytest.fixture(scope="module")
def card():
    return load_card(load_preset("fgcim45").device_card)


def _activity(**kw):
    base = dict(
        mean_current_A=4e-6,
        evaluations=K * N,
        bank_switch_fraction=0.0,
        physical_columns=100,
        n_banks=1,
        n_components=100,
        dac_rise_V=(0.05, 0.06, 0.07),
    )
    return ArrayActivity(**(base | kw))


def _term(rep, part, name):
    (t,) = [t for t in rep.terms if t.part == part and t.name == name]
    return t.energy_J


def test_circuit_formulas_against_enumeration():
    # charge-redistribution DAC: enumerate every code of a 4-bit array, E = V^2 C_u c (1 - c/M)
    m, cu, v = 16, 1e-15, 0.8
    e = [v * v * cu * c * (1 - c / m) for c in range(m)]
    assert cc.charge_redistribution_energy(4, cu, v) == pytest.approx(np.mean(e), rel=1e-12)
    # mean rise of two independent uniform voltages: a fine grid of all pairs
    g = np.linspace(0.0, 1.0, 801)
    assert cc.uniform_mean_rise(1.0) == pytest.approx(np.maximum(g[None] - g[:, None], 0).mean(), rel=1e-2)
    # single-pole settling to half an LSB: exp(-t / tau) = 2^-(b+1)
    assert math.exp(-cc.settling_time(1e-9, 8) / 1e-9) == pytest.approx(2.0**-9)
    # 1.5-bit stages: an 8-bit pipeline is 6 stages of 2 comparators and a 2-bit flash (3)
    assert cc.pipeline_layout(8) == (6, 15) and cc.pipeline_layout(2) == (0, 3) and cc.pipeline_layout(1) == (0, 1)
    # residue amplifier: C_L = C_next + C_f (1 - beta) = 1.5 C, beta = 1/2
    assert cc.residue_amp_time_constant(20e-15, 75e-6) == pytest.approx(1.5 * 20e-15 / (0.5 * 75e-6))


def test_dac_terms_by_hand(card):
    cfg = load_preset("fgcim45")
    rep = estimate_energy(cfg, card, _activity(), K, N)
    n = K * N
    # gate line: 100 columns x (0.2567 fF of gates + 1 um x 0.2 fF/um of wire) = 45.67 fF
    c_line = 100 * (0.2567e-15 + 1e-6 * 0.2e-9)
    # latency: slew 45.67 fF x 1 V / 20 uA, then settle tau = C / (15/V x 20 uA) over 9 ln 2
    t_dac = c_line * 1.0 / 20e-6 + c_line / (15 * 20e-6) * 9 * math.log(2)
    assert rep.latency_ns["dac"] == pytest.approx(t_dac * 1e9, rel=1e-9)
    assert 3.0 < rep.latency_ns["dac"] < 3.5
    # capacitor array: 1 V^2 x 1 fF x (256^2 - 1) / (6 x 256) per conversion, 3 DACs
    assert _term(rep, "dac", "capacitor arrays") == pytest.approx(n * 3 * 1e-15 * (256**2 - 1) / (6 * 256))
    # gate lines charged from VDD = 1 V by the inputs' mean rises 50, 60, 70 mV
    assert _term(rep, "dac", "gate lines") == pytest.approx(n * c_line * 1.0 * (0.05 + 0.06 + 0.07))
    # buffers: 1 V x 20 uA while converting
    assert _term(rep, "dac", "line buffers") == pytest.approx(n * 3 * 20e-6 * t_dac)


def test_adc_tia_and_array_terms_by_hand(card):
    cfg = load_preset("fgcim45")
    act = _activity()
    rep = estimate_energy(cfg, card, act, K, N)
    n = K * N
    # residue amplifier: gm = 15/V x 5 uA, tau = 3 x 20 fF / gm, 9 ln 2 of settling + 0.3 ns decision
    t_stage = 0.3e-9 + 3 * 20e-15 / (15 * 5e-6) * 9 * math.log(2)
    assert rep.latency_ns["log_adc"] == pytest.approx((6 * t_stage + 0.3e-9) * 1e9)
    assert _term(rep, "log_adc", "residue amplifiers") == pytest.approx(n * 6 * 1.0 * 5e-6 * t_stage)
    assert _term(rep, "log_adc", "sampling capacitors") == pytest.approx(n * 6 * 20e-15 * 1.0**2)
    assert _term(rep, "log_adc", "comparators") == pytest.approx(n * 15 * 10e-15 * 1.0**2)
    # TIA: settles 20 fF over 9 ln 2 at gm = 15/V x 5 uA; 5 uA from 1 V through the frame
    assert rep.latency_ns["tia"] == pytest.approx(20e-15 / (15 * 5e-6) * 9 * math.log(2) * 1e9)
    t_frame = n * rep.latency_ns["total"] * 1e-9
    assert rep.frame_time_s == pytest.approx(t_frame)
    assert rep.latency_ns["total"] == pytest.approx(
        rep.latency_ns["dac"] + rep.latency_ns["array_settle"] + rep.latency_ns["tia"] + rep.latency_ns["log_adc"]
    )
    assert _term(rep, "tia", "op-amp bias") == pytest.approx(1.0 * 5e-6 * t_frame)
    # array: VDD x mean current x frame; the settling from the card's own sweep at 1 fF
    assert _term(rep, "array", "static column current") == pytest.approx(1.0 * 4e-6 * t_frame)
    assert rep.latency_ns["array_settle"] == card.settle_ns_at(1e-15)
    # output nodes: 0.5 rises x 100 columns x (1 fF + 0.2399 fF) x 1 V x the card's transient swing
    v = np.asarray(card.curves["transient"]["vout_V"])
    swing = v.max() - v.min()
    assert 0.85 < swing < 0.95
    assert _term(rep, "array", "column output nodes") == pytest.approx(n * 0.5 * 100 * 1.2399e-15 * swing)
    assert sum(rep.shares.values()) == pytest.approx(1.0)
    assert rep.total_energy_J == pytest.approx(sum(t.energy_J for t in rep.terms))
    # digital baseline: Horowitz's 45 nm per-operation energies x K N M tuples
    tuples = n * 100
    per = (7 * 0.03 + 6 * 0.2) * 1e-12
    assert rep.digital_arith_energy_J == pytest.approx(tuples * per)
    assert rep.digital_energy_J == pytest.approx(tuples * (per + 2 * 10e-12))


def test_dac_load_grows_with_the_columns_driven(card):
    cfg = load_preset("fgcim45")
    r1 = estimate_energy(cfg, card, _activity(physical_columns=100), K, N)
    r11 = estimate_energy(cfg, card, _activity(physical_columns=1100), K, N)
    # the gate lines are 11 times the load, the capacitor arrays do not change
    assert _term(r11, "dac", "gate lines") == pytest.approx(11 * _term(r1, "dac", "gate lines"))
    assert _term(r11, "dac", "capacitor arrays") == _term(r1, "dac", "capacitor arrays")
    c11 = 1100 * (0.2567e-15 + 0.2e-15)
    t11 = c11 / 20e-6 + c11 / 300e-6 * 9 * math.log(2)
    assert r11.latency_ns["dac"] == pytest.approx(t11 * 1e9)
    assert pixel_latency_ns(cfg, card, 1100)["dac"] == pytest.approx(t11 * 1e9)
    assert frame_time_s(cfg, card, K, N, 1100) == pytest.approx(K * N * r11.latency_ns["total"] * 1e-9)
    # per conversion the log-ADC does not see the columns
    for name in ("sampling capacitors", "comparators", "residue amplifiers"):
        assert _term(r11, "log_adc", name) == _term(r1, "log_adc", name)


def test_preset_capacitances_are_ngspice_measurements():
    cfg = load_preset("fgcim45")
    gates = [gate_charge_capacitance(a) for a in "XYZ"]
    assert np.mean(gates) == pytest.approx(cfg.gate_capacitance_F, rel=0.01)
    # hand estimate from the FreePDK45 BSIM4 cards: Cox W L + 2 C_ov W for the NMOS
    # (toxe 1.14 nm) and the PMOS (toxe 1.26 nm), cgso = cgdo = 1.1e-10 F/m, W 90 nm, L 50 nm
    eps_ox = 3.9 * 8.854e-12
    hand = sum(eps_ox / tox * 90e-9 * 50e-9 + 2 * 1.1e-10 * 90e-9 for tox in (1.14e-9, 1.26e-9))
    assert np.mean(gates) == pytest.approx(hand, rel=0.3)
    nodes = [output_node_capacitance(v) for v in (0.3, 0.5, 0.7)]
    assert np.mean(nodes) == pytest.approx(cfg.output_node_capacitance_F, rel=0.01)
    assert all(0.1e-15 < c < 0.5e-15 for c in nodes)


def test_activity_from_a_simulated_localization(card):
    cfg = load_preset("fgcim45")
    wl = localization_workload(cfg, particles=12, pixels=40, n_components=20, card=card, seed=0)
    act = array_activity(wl.array, wl.points)
    assert act.evaluations == 12 * 40 and act.physical_columns == wl.array.n_columns
    ev = wl.array.evaluate(wl.points, path="direct")
    assert act.mean_current_A == pytest.approx(ev.currents_A.mean())
    # the DACs' mean rises, by hand from the codes of the flat (one-tile) mapping
    m = wl.array.mapping
    p = wl.points.reshape(-1, 3).astype(np.float64)
    for a in range(3):
        u = np.clip((p[:, a] - m.lo_m[a]) / m.tile_m[a], 0.0, 1.0)
        v = m.v_lo_V + np.floor(u * 255 + 0.5) * (m.v_hi_V - m.v_lo_V) / 255
        assert act.dac_rise_V[a] == pytest.approx(np.maximum(np.diff(v), 0).mean(), rel=1e-9, abs=1e-12)
    rep = estimate_energy(cfg, card, act, 12, 40)
    assert rep.power_W["array"] == pytest.approx(
        card.vdd_V * act.mean_current_A + _term(rep, "array", "column output nodes") / rep.frame_time_s
    )


def test_paper_calibrated_preset_is_labelled_as_such(card):
    cal = load_preset("paper-calibrated")
    rep = estimate_energy(cal, card, _activity(), K, N)
    # its converter energies and latencies are inputs, and the report says which
    assert {"dac.energy_fom_J_per_step", "adc.energy_fom_J_per_step", "dac.latency_ns", "adc.latency_ns"} <= set(
        rep.from_paper
    )
    assert rep.energy_calibrated and rep.latency_calibrated
    assert [t.name for t in rep.terms if t.part in ("dac", "log_adc")] == ["conversions", "conversions"]
    assert rep.latency_ns["dac"] == cal.dac.latency_ns and rep.latency_ns["tia"] == 0.0
    assert _term(rep, "dac", "conversions") == pytest.approx(K * N * 3 * cal.dac.energy_fom_J_per_step * 256)
    assert "calibrated" in report_table(rep)
    # the physical default takes nothing from the paper
    phys = estimate_energy(load_preset("fgcim45"), card, _activity(), K, N)
    assert phys.from_paper == {} and not phys.energy_calibrated and not phys.latency_calibrated
    assert "calibrated" not in " ".join(t.source for t in phys.terms)


def test_banking_energy_is_counted(card):
    cfg = load_preset("fgcim45").with_overrides({"banking.enabled": True, "banking.tiles": [2, 2, 1]})
    act = _activity(evaluations=100, bank_switch_fraction=0.25, physical_columns=140, n_banks=4)
    rep = estimate_energy(cfg, card, act, K, N)
    expect = K * N * (cfg.banking.decode_energy_J + 0.25 * cfg.banking.switch_capacitance_F * 1.0**2)
    assert rep.energy_J["banking"] == pytest.approx(expect)
    with pytest.raises(CimError):
        estimate_energy(cfg, card, act, 0, N)
    # a load outside the card's settling sweep, or not a load at all
    with pytest.raises(CimError, match=r"array_load_F.*outside the range"):
        pixel_latency_ns(cfg.with_overrides({"array_load_F": 50e-15}), card)
    for bad in (0.0, -1e-15, float("nan"), "17 fF"):
        with pytest.raises(CimError, match="array_load_F"):
            cfg.with_overrides({"array_load_F": bad})


def test_energy_cli_table_and_json(capsys):
    args = ["energy", "--particles", "10", "--pixels", "30", "--columns", "20", "--components", "20"]
    assert main([*args, "--width-mode", "metres"]) == 0
    out = capsys.readouterr().out
    for s in ("energy per frame, term by term", "gate lines", "residue amplifiers", "op-amp bias", "ratio digital"):
        assert s in out
    # every term with its source, the paper only beside it
    assert out.count("    source: ") == 9 and "the paper's numbers are comparisons, not inputs" in out
    assert main([*args, "--json", "--preset", "paper-calibrated"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["particles"] == 10 and d["pixels"] == 30 and d["preset"] == "paper-calibrated"
    assert d["frame_time_ms"] == pytest.approx(10 * 30 * d["latency_ns"]["total"] * 1e-6)
    assert set(d["shares"]) == {"log_adc", "dac", "array"} and d["paper"] == PAPER_REFERENCE
    assert "adc.energy_fom_J_per_step" in d["from_paper"]
    assert sum(t["energy_nJ"] for t in d["terms"]) == pytest.approx(d["total_energy_nJ"])


def test_energy_cli_cim_modes_and_bits(capsys):
    args = ["energy", "--particles", "10", "--pixels", "30", "--components", "20", "--json"]
    assert main([*args, "--cim-mode", "banked", "--adc-bits", "6"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["array"]["banks"] > 1 and d["array"]["width_mode"] == "device" and "banking" in d["shares"]
    terms = {(t["part"], t["name"]): t["energy_nJ"] for t in d["terms"]}
    # a 6-bit pipeline: 4 stages of 2 comparators and a 2-bit flash, 10 fF at 1 V each
    assert terms[("log_adc", "comparators")] == pytest.approx(10 * 30 * (2 * 4 + 3) * 10e-15 * 1e9)
    assert terms[("log_adc", "sampling capacitors")] == pytest.approx(10 * 30 * 4 * 20e-15 * 1e9)
    # the banked mode's 6-bit DACs: 1 fF x (64^2 - 1) / (6 x 64) per conversion
    assert terms[("dac", "capacitor arrays")] == pytest.approx(10 * 30 * 3 * 1e-15 * (64**2 - 1) / (6 * 64) * 1e9)
    assert main([*args, "--cim-mode", "paper"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["array"]["banks"] == 1 and d["array"]["width_mode"] == "metres"
    assert main(["energy", "--dac-bits", "0"]) == 2
    assert "dac.bits" in capsys.readouterr().err


def test_energy_cli_bad_input(capsys):
    assert main(["energy", "--particles", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--particles" in err
    assert main(["energy", "--preset", "nope"]) == 2
    assert "unknown preset" in capsys.readouterr().err
