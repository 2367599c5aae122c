"""Evaluation without the inverse crime (map sources) and eq. 15 against the Bayesian rule (the weighting kind).

The weighting kind is cimloc.studies.kinds.weighting; its report section cimloc.studies.report.evaluation.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import cimloc
from cimloc.studies import StudyError, Sweep, execute_cell

TINY = {
    "frames": 3,
    "image_scale": 0.1,
    "particles": 12,
    "pixels": 24,
    "components": 16,
    "columns": 32,
    "map_iter": 5,
    "noise": "none",
}


def _card_i0_A() -> float:
    # the shipped nominal card, read as plain JSON (not through the card loader)
    path = Path(cimloc.__file__).parent / "data" / "cards" / "freepdk45_nom.json"
    return float(json.loads(path.read_text())["i0_A"])


def test_eq15_unit_of_a_float_map_is_the_cards_peak_current():
    from cimloc.localize.weighting import float_map_log_unit, inverse_model_score_weights

    i0 = _card_i0_A()
    peak = 7.3  # peak log-density of some map (log 1/m^3)
    unit = float_map_log_unit(peak)
    assert unit == pytest.approx(math.log(i0) - peak, rel=1e-12)
    # hand calculation of eq. 13 and 15 in amperes: a particle whose N pixels all sit on the
    # peak has MS = -ln(i0); one d nats lower per pixel has MS = -ln(i0) + d
    n, d = 5, 2.0
    loglik = np.array([n * peak, n * (peak - d)])
    ms = np.array([-math.log(i0), -math.log(i0) + d])
    want = (1 / ms) / np.sum(1 / ms)
    np.testing.assert_allclose(inverse_model_score_weights(loglik, n, unit), want, rtol=1e-12)


def test_map_likelihood_reports_the_card_unit():
    from cimloc.localize.backends import MapLikelihood
    from cimloc.maps import HMGM

    rng = np.random.default_rng(0)
    pts = rng.normal(size=(400, 3)) * [0.5, 0.3, 0.2]
    model = HMGM(n_components=4, max_iter=5, random_state=0).fit(pts)
    be = MapLikelihood(model, "hmgm")
    peak = float(np.max(model.score_samples(np.asarray(model.means_, dtype=np.float64))))
    assert be.eq15_log_unit == pytest.approx(math.log(_card_i0_A()) - peak, rel=1e-12)


def test_cloud_scene_map_sources(scene03_ply):
    from scipy.spatial import cKDTree

    from cimloc.datasets import read_point_cloud
    from cimloc.studies.scenes import MAP_SOURCES, cloud_scene

    assert MAP_SOURCES[0] == "fused-frames"
    cloud = np.asarray(read_point_cloud(scene03_ply).points, dtype=np.float64)
    old = cloud_scene(scene03_ply, 4, 0.1, "kinect", 0, map_source="cloud")
    assert old.map_source == "cloud"
    np.testing.assert_array_equal(old.map_points, cloud)
    new = cloud_scene(scene03_ply, 4, 0.1, "kinect", 0)
    assert new.map_source == "fused-frames"
    # the fused points lie on the cloud's surface (within the sensor noise and voxel size) ...
    dist, _ = cKDTree(cloud).query(new.map_points)
    assert np.median(dist) < 0.03
    # ... but are not the cloud's points: no fused point coincides with a cloud point
    assert np.mean(dist < 1e-6) < 0.01
    # the mapping pass spans the whole trajectory (the room), not only the 4 localization frames
    assert len(new.sequence) == 4
    np.testing.assert_array_less(0.8 * (cloud.max(axis=0) - cloud.min(axis=0)), np.ptp(new.map_points, axis=0))
    again = cloud_scene(scene03_ply, 4, 0.1, "kinect", 0)
    np.testing.assert_array_equal(again.map_points, new.map_points)  # seeds in, same numbers out


def test_map_source_is_checked():
    from cimloc.studies.scenes import check_map_source, load_scene

    with pytest.raises(StudyError, match="poisson"):
        check_map_source("poisson", "--map-source")
    with pytest.raises(StudyError):
        load_scene("synthetic", 3, 0.1, "none", 0, "poisson")


def test_weighting_cells_share_map_and_seeds_and_say_their_map_source():
    from cimloc.localize.weighting import float_map_log_unit
    from cimloc.studies.kinds.cells import cell_scene, cim_map_and_config
    from cimloc.studies.store import cell_frame

    settings = dict(TINY, cim_mode="banked", vth_sigma_mV=20.0)
    sweep = Sweep(
        kind="weighting",
        grid={"weighting": ("bayesian", "eq15"), "likelihood": ("hmgm",)},
        scenes=("synthetic",),
        settings=settings,
    )
    cells = sweep.cells()
    assert len(cells) == 2 and cells[0].trial_seed == cells[1].trial_seed  # common random numbers
    rows = [execute_cell(c)[0] for c in cells]
    frame = cell_frame(sweep, cells[1], [rows[1]])  # the rows fit the store's schema
    assert frame.loc[0, "weighting"] == "eq15" and frame.loc[0, "map_source"] == "fused-frames"
    for r in rows:
        assert r["map_source"] == "fused-frames" and r["backend"] == "hmgm" and np.isfinite(r["ate_rmse_m"])
    model, _ = cim_map_and_config(cells[0], cell_scene(cells[0]), vth_sigma_mV=20.0)
    peak = float(np.max(model.score_samples(np.asarray(model.means_, dtype=np.float64))))
    assert rows[0]["eq15_log_unit"] == pytest.approx(float_map_log_unit(peak))
    # same map, seeds and frames: the rule alone differs, and it changes the estimate
    assert rows[0]["ate_rmse_m"] != rows[1]["ate_rmse_m"]


def test_weighting_table_pairs_the_trials():
    from cimloc.studies.report.evaluation import map_source_note, weighting_table

    ate = {("bayesian", 0): 0.04, ("bayesian", 1): 0.06, ("eq15", 0): 0.10, ("eq15", 1): 0.05}
    df = pd.DataFrame(
        [
            {"scene": "s", "mode": "local", "backend": "hmgm", "weighting": w, "trial": t, "ate_rmse_m": v}
            for (w, t), v in ate.items()
        ]
    )
    df["map_source"] = "fused-frames"
    t = weighting_table(df).set_index("weighting")
    assert t.loc["bayesian", "ate_mean_m"] == pytest.approx(0.05)
    assert t.loc["eq15", "ate_mean_m"] == pytest.approx(0.075)
    assert t.loc["eq15", "ate_std_m"] == pytest.approx(np.std([0.10, 0.05], ddof=1))
    # paired: (0.10 - 0.04 + 0.05 - 0.06) / 2, the Bayesian rule better in one trial of two
    assert t.loc["eq15", "eq15_minus_bayesian_m"] == pytest.approx(0.025)
    assert t.loc["eq15", "bayesian_better_trials"] == 1
    note = map_source_note(df)
    assert "fused-frames" in note and "4 rows" in note
    assert "not recorded" in map_source_note(df.drop(columns="map_source"))
