"""``cimloc demo``: every stage runs end to end and leaves the sequence, maps, runs and summaries."""

import json

import numpy as np

from cimloc.cli import main
from cimloc.commands.demo import STAGES
from cimloc.datasets import open_sequence, read_point_cloud
from cimloc.fileio import read_json


def test_demo_small_run(tmp_path, capsys):
    out = tmp_path / "demo"
    assert (
        main(
            [
                "demo",
                "-o",
                str(out),
                "--frames",
                "12",
                "--global-frames",
                "6",
                "--scale",
                "0.25",
                "--seed",
                "2",
                "--hmgm-components",
                "48",
                "--gmm-components",
                "16",
                "--global-particles",
                "300",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    for label in (
        "room (m)",
        "objects",
        "frames rendered",
        "valid pixels",
        "depth range (m)",
        "hmgm map",
        "hmgm_banked map",
        "gmm map",
        "device card",
        "array (paper)",
        "array (banked)",
        "gmm local",
        "hmgm local",
        "cim-paper local",
        "cim-banked local",
        "gmm global",
        "hmgm global",
        "cim-banked global",
        "3D view",
        "report",
        "time (s)",
    ):
        assert label in text, label
    seq = open_sequence(out / "sequence")
    assert len(seq) == 12 and seq.camera.width == 160
    assert (seq[5].depth_m > 0).mean() > 0.9
    cloud = read_point_cloud(out / "scene_cloud.ply")
    assert len(cloud) == 20000 and cloud.normals is not None
    assert read_point_cloud(out / "scene_mesh.ply").points.shape[1] == 3
    summary = read_json(out / "summary.json")
    assert summary["seed"] == 2 and set(summary["timings_s"]) == {name for name, _ in STAGES}
    # the scene is the seed's: the sequence's poses are the procedural flight
    from cimloc.datasets import procedural_scene

    assert np.allclose(seq.poses, procedural_scene(2, n_frames=12).poses, atol=1e-7)
    # every run has its files; metrics.json holds them side by side, cim runs name their mode
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {
        "gmm-local",
        "hmgm-local",
        "cim-paper-local",
        "cim-banked-local",
        "gmm-global",
        "hmgm-global",
        "cim-banked-global",
    }
    for run, m in metrics.items():
        for name in ("trajectory.tum", "groundtruth.tum", "metrics.json", "bounds.csv", "error.png", "trajectory.png"):
            assert (out / "localize" / run / name).is_file(), (run, name)
        assert np.isfinite(m["ate_rmse_m"])
    assert metrics["cim-paper-local"]["cim_mode"] == "paper" and metrics["cim-banked-local"]["cim_mode"] == "banked"
    assert metrics["cim-banked-local"]["chip"]["power_uW"] > 0
    assert metrics["hmgm-local"]["max_position_error_m"] < 0.3
    # the hmgm local run recorded for the rerun viewer, one particle set per frame
    from rerun.chunk import RrdReader

    chunks = RrdReader(out / "localize" / "hmgm-local.rrd").stream().to_chunks()
    assert sum(c.num_rows for c in chunks if c.entity_path == "/world/particles") == 12
    # the demo links to its report: one self-contained page with the runs' figures embedded
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 3
    assert "cim-banked-local" in html
    # its power, frame-time and energy rows come from the demo's own cim runs (their last frames)
    cim = [m["chip"]["last_frame"] for k, m in metrics.items() if k.startswith("cim-")]
    assert "energy model is not available" not in html and "last frame of 3 CIM localization run(s)" in html
    assert f"{1e6 * np.mean([f['power_W'] for f in cim]):.3g} uW" in html


def test_demo_rejects_bad_frame_count(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path / "d"), "--frames", "0"]) == 2
    err = capsys.readouterr().err
    assert "--frames" in err and len(err.strip().splitlines()) == 1
    assert main(["demo", "-o", str(tmp_path / "d"), "--global-particles", "0"]) == 2
    assert "--global-particles" in capsys.readouterr().err


def test_the_demo_maps_a_pass_of_its_own_noise_not_the_tracked_frames():
    from cimloc.commands.demo import stage_render, stage_scene

    ctx = {"seed": 1, "frames": 3, "scale": 0.1}
    stage_scene(ctx)
    stage_render(ctx)
    tracked, mapping = ctx["sequence"], ctx["mapping"]
    np.testing.assert_array_equal(tracked.poses, mapping.poses)  # the same flight
    a, b = tracked[1].depth_m, mapping[1].depth_m
    both = (a > 0) & (b > 0)
    assert both.mean() > 0.5 and np.mean(a[both] != b[both]) > 0.5  # another noise draw
    assert np.median(np.abs(a[both] - b[both])) < 0.05  # of the same surfaces
