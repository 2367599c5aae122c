"""The motion study program: a tiny run through its command line (three frames of one procedural
flight, an 8-component map, two backends) whose summary rows are recomputed by hand from the flight and
the targets, the flight's frame rate and speed, scene 03's strided trajectory, and argument errors."""

import json

import numpy as np
import pytest

from cimloc.datasets import read_scene_pair
from cimloc.localize.odometry import default_odometry
from cimloc.studies.motion_study import FLIGHT_MEAN_SPEED, TARGETS_M, _row_text, flight, main, scene03_strided
from cimloc.studies.scenes import rgbd_scenes_cloud


def test_a_tiny_run_writes_the_rows_it_prints_with_steps_targets_and_verdicts_by_hand(tmp_path, capsys):
    out = tmp_path / "study"
    argv = [str(out), "--frames", "3", "--strides", "", "--speeds", "1.0", "--backends", "gmm,cim-paper"]
    assert main(argv + ["--components", "8"]) == 0
    rows = json.loads((out / "summary.json").read_text())
    assert [r["backend"] for r in rows] == ["gmm", "cim (paper's mode, 20 mV)"]
    poses = np.asarray(flight(1.0, 3).poses)  # the same flight (seed 0), rebuilt
    step_cm = 100 * np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1).mean()
    for r, target in zip(rows, (TARGETS_M["gmm"], TARGETS_M["cim"])):
        assert r["sequence"] == "procedural" and r["speed_m_s"] == 1.0 and r["frames"] == 3
        assert r["step_cm_mean"] == pytest.approx(step_cm, rel=1e-12)
        assert r["motion"] == "adaptive" and r["odometry_source"] == default_odometry()  # never the ground truth
        assert r["target_m"] == target
        assert np.isfinite(r["ate_m"]) and 0 <= r["ate_m"] < 1.0
        assert r["met"] == (r["ate_m"] <= target)
    printed = capsys.readouterr().out.splitlines()
    assert printed == [_row_text(r) for r in rows]


def test_the_map_comes_from_a_mapping_pass_with_noise_of_its_own(tmp_path, monkeypatch):
    from cimloc.studies import motion_study

    seen = []
    real = motion_study.fused_maps

    def spy(sequence, *a, **k):
        seen.append(sequence)
        return real(sequence, *a, **k)

    monkeypatch.setattr(motion_study, "fused_maps", spy)
    argv = [str(tmp_path / "s"), "--frames", "3", "--strides", "", "--speeds", "1.0", "--backends", "gmm"]
    assert main(argv + ["--components", "8"]) == 0
    (mapping,) = seen
    tracked = flight(1.0, 3)
    np.testing.assert_array_equal(mapping.poses, tracked.poses)  # the same route
    a, b = mapping[1].depth_m, tracked[1].depth_m
    both = (a > 0) & (b > 0)
    assert both.mean() > 0.5 and np.mean(a[both] != b[both]) > 0.5  # another noise draw


def test_row_text_by_hand():
    row = {"sequence": "scene03", "stride": 2, "step_cm_mean": 1.234, "backend": "gmm", "ate_m": 0.0456}
    row |= {"target_m": 0.05, "met": True}
    assert _row_text(row) == "| scene03 | stride 2 (1.2 cm/frame) | gmm | 0.046 | <= 0.05 | yes |"
    row = {"sequence": "procedural", "speed_m_s": 2.0, "step_cm_mean": 6.66, "backend": "cim", "ate_m": None}
    row |= {"target_m": 0.08, "met": False}
    assert _row_text(row) == "| procedural | 2.0 m/s (6.7 cm/frame) | cim | n/a | <= 0.08 | no |"


@pytest.mark.parametrize("speed", [0.5, 2.0])
def test_a_flight_is_resampled_so_its_mean_speed_per_30hz_step_is_the_asked_one(speed):
    seq = flight(speed, 200, scale=0.1)
    fps = 30 * FLIGHT_MEAN_SPEED / speed
    np.testing.assert_allclose(np.diff(seq.timestamps), 1 / fps, rtol=1e-9)
    p = np.asarray(seq.poses)[:, :3, 3]
    step = np.linalg.norm(np.diff(p, axis=0), axis=1).mean()  # metres per frame step = speed / 30
    assert step == pytest.approx(speed / 30, rel=0.3)  # the flight's mean speed is a design mean, not exact


def test_scene03_strided_takes_every_strideth_pose(scene03_ply):
    folder = scene03_ply.parent
    _, poses = read_scene_pair(rgbd_scenes_cloud(3, folder))
    seq = scene03_strided(3, 4, scale=0.1, data_dir=folder)
    np.testing.assert_array_equal(np.asarray(seq.poses), poses[::3][:4])
    assert len(scene03_strided(4, None, scale=0.1, data_dir=folder)) == -(-len(poses) // 4)
    assert len(scene03_strided(1, 10**6, scale=0.1, data_dir=folder)) == len(poses)


def test_bad_arguments_exit_2_naming_the_option(tmp_path, capsys):
    for argv, needle in (
        ([str(tmp_path), "--motion", "teleport"], "--motion"),
        ([str(tmp_path), "--odometry", "gps"], "--odometry"),
        ([str(tmp_path), "--backends", "gmm,tpu"], "--backends"),
        ([str(tmp_path), "--frames", "many"], "--frames"),
        ([], "out"),
    ):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2 and needle in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # nothing written
