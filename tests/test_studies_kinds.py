"""The paper's sweep kinds, cell by cell, on a tiny procedural run (real map, array and filter).

The kinds are cimloc.studies.kinds.precision, cimloc.studies.kinds.variability,
cimloc.studies.kinds.components and cimloc.studies.kinds.banks, over the shared
cimloc.studies.kinds.cells and their command-line options, cimloc.studies.kinds.options.
"""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from cimloc.studies import StudyError, Sweep, execute_cell
from cimloc.studies.kinds import get_kind

TINY = {
    "frames": 3,
    "image_scale": 0.1,
    "particles": 12,
    "global_particles": 40,
    "pixels": 24,
    "components": 16,
    "columns": 32,
    "map_iter": 5,
    "noise": "none",
}


TIMINGS = ("ms_per_frame", "run_s")


def _untimed(row):
    return {k: v for k, v in row.items() if k not in TIMINGS}


def _cells(kind, grid, **kw):
    return Sweep(kind=kind, grid=grid, scenes=("synthetic",), settings=TINY, **kw).cells()


def test_precision_cells_are_real_and_deterministic():
    cells = _cells("precision", {"param": ("adc",), "bits": (2, "fp")})
    rows = [execute_cell(c)[0] for c in cells]
    for r in rows:
        assert r["backend"] == "cim" and np.isfinite(r["ate_rmse_m"]) and r["frames"] == 3
        assert r["frame_time_ms"] > 0 and r["power_uW"] > 0
        shares = sum(v for k, v in r.items() if k.startswith("share_"))
        assert shares == pytest.approx(1.0)
    assert rows[0]["adc_bits"] == 2 and rows[1]["adc_bits"] == 16 and rows[0]["dac_bits"] == 16
    # fewer ADC bits, fewer pipeline stages: less energy per frame
    assert rows[0]["energy_per_frame_J"] < rows[1]["energy_per_frame_J"]
    again = execute_cell(cells[0])[0]  # same cell, same numbers (wall-clock timings aside)
    assert _untimed(again) == _untimed(rows[0])


def test_variability_cell_uses_the_sigma():
    c0, c1 = _cells("variability", {"vth_sigma_mV": (0.0, 40.0)})
    r0, r1 = execute_cell(c0)[0], execute_cell(c1)[0]
    assert np.isfinite(r0["ate_rmse_m"]) and np.isfinite(r1["ate_rmse_m"])
    assert c0.trial_seed == c1.trial_seed  # common random numbers across sigma
    assert r0["ate_rmse_m"] != r1["ate_rmse_m"] or r0["power_uW"] != r1["power_uW"]


def _parse(kind, argv):
    p = argparse.ArgumentParser()
    get_kind(kind).add_arguments(p)
    p.add_argument("--seed", type=int, default=0)
    return get_kind(kind).build(p.parse_args(argv))


def test_cli_grids_and_their_errors():
    grid, settings = _parse("precision", ["--param", "dac", "--bits", "2,8,fp"])
    assert grid == {"param": ("dac",), "bits": (2, 8, "fp")} and settings["frames"] > 0
    with pytest.raises(StudyError, match="--bits"):
        _parse("precision", ["--bits", "2,40"])
    with pytest.raises(StudyError, match="--param"):
        _parse("precision", ["--param", "dac,vdd"])
    assert _parse("variability", ["--vth-sigma-mv", "0,10"])[0] == {"vth_sigma_mV": (0.0, 10.0)}
    assert _parse("banks", ["--tile-m", "0.5,whole"])[0] == {"tile_m": (0.5, "whole")}
    with pytest.raises(StudyError, match="--tile-m"):
        _parse("banks", ["--tile-m", "-1"])
    g, s = _parse("components", ["--components", "16,32", "--models", "hmgm"])
    assert g == {"components": (16, 32)} and s["models"] == ["hmgm"]


def test_unknown_scene_is_refused():
    cell = Sweep(kind="variability", grid={"vth_sigma_mV": (0.0,)}, scenes=("no-such-scene",), settings=TINY).cells()[0]
    with pytest.raises(StudyError, match="no-such-scene"):
        execute_cell(cell)


def test_cim_mode_banked_runs_the_physically_consistent_array():
    grid, settings = _parse("precision", ["--cim-mode", "banked", "--param", "dac", "--bits", "4"])
    assert settings["cim_mode"] == "banked"
    assert _parse("variability", [])[1]["cim_mode"] == "paper"
    s = dict(TINY, cim_mode="banked")
    prec = Sweep(kind="precision", grid={"param": ("dac",), "bits": (4,)}, scenes=("synthetic",), settings=s).cells()[0]
    var = Sweep(kind="variability", grid={"vth_sigma_mV": (20.0,)}, scenes=("synthetic",), settings=s).cells()[0]
    paper = _cells("precision", {"param": ("dac",), "bits": (4,)})[0]
    rb, rv, rp = execute_cell(prec)[0], execute_cell(var)[0], execute_cell(paper)[0]
    assert rb["cim_mode"] == "banked" and rb["n_banks"] > 1 and rb["dac_bits"] == 4
    assert rv["cim_mode"] == "banked" and rv["dac_bits"] == 6  # the banked mode's default DAC
    assert rp["cim_mode"] == "paper" and rp["n_banks"] == 1
    assert np.isfinite(rb["ate_rmse_m"]) and np.isfinite(rv["ate_rmse_m"])
    with pytest.raises(StudyError, match="cim_mode"):
        execute_cell(
            Sweep(
                kind="precision",
                grid={"param": ("dac",), "bits": (4,)},
                scenes=("synthetic",),
                settings=dict(TINY, cim_mode="digital"),
            ).cells()[0]
        )


def test_global_and_banks_cells_use_the_localize_layers_settings():
    g = Sweep(
        kind="precision",
        grid={"param": ("dac",), "bits": (6,)},
        scenes=("synthetic",),
        modes=("global",),
        settings=TINY,
    ).cells()[0]
    rg = execute_cell(g)[0]
    assert np.isfinite(rg["ate_rmse_m"]) and rg["frames"] == 3
    b = _cells("banks", {"tile_m": (0.5,)})[0]
    rb = execute_cell(b)[0]
    assert rb["dac_bits"] == 6 and rb["n_banks"] > 1 and rb["cim_mode"] == "banked"
    # no ground-truth odometry in the sweeps: the adaptive motion model alone
    assert rg["odometry"] == rb["odometry"] == 0.0
    assert rg["odometry_source"] == rb["odometry_source"] == "none" and rb["motion"] == "AdaptiveMotion"


@pytest.mark.parametrize("cim_mode", ["paper", "banked"])
def test_sweeps_and_cimloc_localize_build_the_same_array(cim_mode):
    """A sweep cell and `cimloc localize` (fit_map, then build_backend) give the same map,
    configuration and programmed columns for the same mode, seed and sigma(V_TH)."""
    from cimloc.cim.modes import fit_map
    from cimloc.localize.pipeline import build_backend
    from cimloc.studies.kinds.cells import cell_scene, cim_backend, cim_map_and_config

    # the column budget of `cimloc localize` follows the map (2 per component), so the
    # sweep's is set to the same
    s = dict(TINY, components=64, columns=128, map_iter=3, cim_mode=cim_mode)
    cell = Sweep(kind="variability", grid={"vth_sigma_mV": (20.0,)}, scenes=("synthetic",), settings=s).cells()[0]
    sd = cell_scene(cell)
    model, cfg = cim_map_and_config(cell, sd, vth_sigma_mV=20.0)
    study = cim_backend(cell, model, cfg)

    cli_map = fit_map(sd.map_points, "hmgm", n_components=64, cim_mode=cim_mode, max_iter=3, seed=0)
    np.testing.assert_array_equal(cli_map.means_, model.means_)
    np.testing.assert_array_equal(cli_map.sigma_, model.sigma_)
    cli = build_backend("cim", cli_map, vth_sigma_mV=20.0, seed=cell.trial_seed)

    assert cli.array.config == study.array.config == cfg
    assert cli.cim_mode == study.cim_mode == cim_mode
    assert cfg.min_columns_per_component == 1 and cfg.banking.enabled == (cim_mode == "banked")
    for name in ("mu_V", "sigma_V", "alpha_V", "i0_A", "bank_start", "component_of_column", "dvth_variability_V"):
        np.testing.assert_array_equal(getattr(cli.array, name), getattr(study.array, name), err_msg=name)
    pts = np.asarray(sd.map_points[:60], dtype=np.float32).reshape(3, 20, 3)
    np.testing.assert_array_equal(cli.log_likelihood(pts), study.log_likelihood(pts))


def test_sweep_cim_mode_flag_is_checked_against_the_modes():
    from cimloc.cim.modes import CIM_MODES

    for mode in CIM_MODES:
        assert _parse("variability", ["--cim-mode", mode])[1]["cim_mode"] == mode
    with pytest.raises(StudyError, match="digital") as e:
        _parse("precision", ["--cim-mode", "digital"])
    assert e.value.field == "--cim-mode"


def test_sweep_defaults_are_the_modes_defaults():
    """The sweeps' paper's-mode widths are those of cimloc map / localize (kept as literals: no numba at parse)."""
    from cimloc.cim import modes
    from cimloc.studies.kinds.cells import DEFAULTS

    assert (DEFAULTS["sigma_m"], DEFAULTS["alpha_m"]) == (modes.PAPER_SIGMA_M, modes.PAPER_ALPHA_M)
    assert DEFAULTS["cim_mode"] in modes.CIM_MODES
