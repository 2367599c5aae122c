"""The report's energy rows: calibrated inputs are said to be calibrated, computed ones agree only within tolerance."""

from pathlib import Path

import pytest

from cimloc.studies.report.chip import chip_numbers
from cimloc.studies.report.claims import PAPER, energy_claims
from cimloc.studies.report.inputs import Inputs, RunInput


def _chip(**kw):
    d = {
        "source": "test",
        "power_uW": 30.0,
        "frame_ms": 0.7,
        "pixel_ns": 37.8,
        "workload": "100 x 185",
        "energy_nJ": 21.0,
        "shares": {"adc": 53.0, "dac": 28.0, "array": 19.0},
        "ratio_vs_digital": 1800.0,
        "ratio_vs_digital_arith": 120.0,
        "from_paper": [],
    }
    return d | kw


def _status(claims):
    return {c.quantity.split(" (")[0]: c.status for c in claims}


def test_computed_quantities_agree_only_within_tolerance():
    s = _status(energy_claims(_chip()))
    assert s == {
        "power while processing a frame": "computed",  # 30 uW against ~17 uW
        "frame time": "computed",  # 37.8 ns per pixel against 72 ns
        "power split log-ADC / DAC / array": "computed",
        "energy efficiency against 8-bit digital GMM": "computed",
    }
    near = _chip(
        power_uW=PAPER["power_uW"] * 1.1,
        pixel_ns=70.0,
        shares={"adc": 72.0, "dac": 21.0, "array": 7.0},
        ratio_vs_digital_arith=30.0,
    )
    assert set(_status(energy_claims(near)).values()) == {"agrees"}


def test_inputs_from_the_paper_are_calibrated_never_agree():
    cal = _chip(
        power_uW=PAPER["power_uW"],
        pixel_ns=72.0,
        from_paper=["adc.energy_fom_J_per_step", "dac.energy_fom_J_per_step", "dac.latency_ns", "adc.latency_ns"],
    )
    claims = energy_claims(cal)
    assert {c.status for c in claims} == {"calibrated"}
    assert "adc.energy_fom_J_per_step" in claims[0].explanation
    assert {c.status for c in energy_claims(None)} == {"not measured"}


def _run(name, power_W, frame_s, parts, from_paper=(), calibrated=None):
    last = {
        "paper_calibrated": calibrated,
        "frame_time_s": frame_s,
        "power_W": power_W,
        "energy_J": power_W * frame_s,
        "particles": 100,
        "pixels": 64,
        "energy_J_by_part": parts,
        "ratio_vs_digital": 900.0,
        "ratio_vs_digital_arith": 60.0,
        "preset": "fgcim45",
        "from_paper": list(from_paper),
    }
    return RunInput(Path(name), {"backend": "cim", "chip": {"last_frame": last}})


def test_chip_numbers_from_localization_runs():
    runs = [
        _run("cim-a", 30e-6, 2e-4, {"log_adc": 2.0, "tia": 1.0, "dac": 1.0, "array": 0.0}),
        _run("cim-b", 20e-6, 4e-4, {"log_adc": 1.0, "tia": 0.0, "dac": 1.0, "array": 2.0}),
        RunInput(Path("hmgm"), {"backend": "hmgm"}),
    ]
    c = chip_numbers(Inputs(runs=runs))
    assert c["power_uW"] == pytest.approx(25.0) and c["frame_ms"] == pytest.approx(0.3)
    assert c["pixel_ns"] == pytest.approx(1e9 * (2e-4 + 4e-4) / 2 / 6400)
    assert c["energy_nJ"] == pytest.approx(1e9 * (30e-6 * 2e-4 + 20e-6 * 4e-4) / 2)
    # shares: mean over runs of each part's fraction, the TIA counted with the log-ADC
    assert c["shares"]["adc"] == pytest.approx(100 * (3 / 4 + 1 / 4) / 2)
    assert c["shares"]["dac"] == pytest.approx(100 * (1 / 4 + 1 / 4) / 2)
    assert c["shares"]["array"] == pytest.approx(100 * (0 + 2 / 4) / 2)
    assert "2 CIM localization run(s)" in c["source"] and c["workload"] == "100 x 64"
    assert chip_numbers(Inputs(runs=runs[2:])) is None


def test_runs_show_the_paper_calibrated_numbers_beside_ours():
    cal = {
        "frame_time_s": 8e-4,
        "power_W": 20e-6,
        "energy_J": 16e-9,
        "energy_J_by_part": {"log_adc": 10e-9, "dac": 4e-9, "array": 2e-9},
        "latency_ns": {"dac": 15.0, "array_settle": 10.96, "tia": 0.0, "log_adc": 46.0, "total": 71.96},
    }
    parts = {"log_adc": 2e-9, "tia": 1e-9, "dac": 2e-9, "array": 1e-9}
    runs = [_run("cim-a", 30e-6, 2e-4, parts, calibrated=cal)]
    c = chip_numbers(Inputs(runs=runs))
    old = c["paper_calibrated"]
    assert old["power_uW"] == pytest.approx(20.0) and old["pixel_ns"] == pytest.approx(8e-4 / 6400 * 1e9)
    assert old["per_eval_fJ"]["dac"] == pytest.approx(4e-9 / 6400 * 1e15)
    assert old["shares"]["adc"] == pytest.approx(100 * 10 / 16)
    claims = energy_claims(c)
    assert all("paper-calibrated preset on the same inputs" in x.ours for x in claims)
    assert "log_adc 46 ns" not in claims[1].explanation and "(calibrated 46)" in claims[1].explanation
    # the new ratio scales with the energy: same digital cost over 6 nJ instead of 16 nJ
    assert "22.5x arithmetic only" in claims[3].ours  # 60 x 6 / 16
