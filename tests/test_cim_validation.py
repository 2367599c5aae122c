"""SPICE in the loop: a few programmed columns of the emulator against ngspice (real ngspice, < 60 s)."""

from __future__ import annotations

import numpy as np
import pytest

from cimloc.cim import load_preset
from cimloc.cim.validation import BOUNDS, TARGETS, validate_columns
from cimloc.device.card import load_default_card


@pytest.fixture(scope="module")
def result():
    return validate_columns(load_default_card("nom"), load_preset("fgcim45"), n_columns=3, points_per_column=40, seed=1)


def test_emulator_stays_within_the_stated_bounds(result):
    s = result.summary()
    # TARGETS are the goals, BOUNDS what the tests hold (the goals, and 0.1 decade near the peak too).
    # Peaks: the model's centre is the circuit's 3-D peak, moved by the coupled programming.
    # Currents: the card's 3-D column table read at V - D, quartic in the shifts; the separable
    # eq. 11 form of format 3 gave ~0.55 decade RMS over the DAC range.
    assert all(result.within(BOUNDS).values()), s
    assert result.within(TARGETS) == {"peak_max_mV": True, "current_rms_dec": True}
    assert s["points_unresolved"] == 0 and s["points_above"] > 10


def test_programming_tracks_the_circuit_to_a_few_millivolts(result):
    # the emulator's coupled programming moves the circuit's peak exactly as it moves its own
    # column, whose centre is the circuit's peak: the errors are those of the quadratic peak model
    # and of the ISPP errors' linear sensitivities, a few mV
    e = result.peak_error_mV
    assert np.abs(e).max() < 3.0, e
    card = load_default_card("nom")
    np.testing.assert_array_equal(card.column_mu0_V, card.peak0_V)
    # ngspice received exactly the emulator's programmed shifts, pairs within the ISPP window
    d = result.delvto_V
    assert np.abs(d[:, :3] - d[:, 3:]).max() <= 2 * load_preset("fgcim45").programming.verify_tol_V + 1e-12


def test_validate_command(tmp_path, capsys):
    import json

    from cimloc import cli

    assert cli.main(["validate", "--columns", "0"]) == 2
    assert "--columns" in capsys.readouterr().err
    out = tmp_path / "v.json"
    assert cli.main(["validate", "--columns", "1", "--points", "8", "--seed", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "peak position (mV)" in text and "current, all points (dec)" in text
    rows = {line.split("  ")[0]: line for line in text.splitlines()}
    assert "meets the goal" in rows["peak position (mV)"]
    d = json.loads(out.read_text())
    assert d["targets"] == TARGETS and d["bounds"] == BOUNDS
    assert np.asarray(d["peak_error_mV"]).shape == (1, 3) and np.asarray(d["current_error_dec"]).shape == (1, 8)
    assert d["summary"]["peak_max_mV"] == pytest.approx(np.abs(d["peak_error_mV"]).max())
