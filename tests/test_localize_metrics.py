"""Localization metrics: ATE and RPE against evo on the files a run writes; recall and convergence by hand.

The evo comparison runs the filter on a small procedural scene, writes the run with
:func:`cimloc.localize.outputs.write_run` and reads ``trajectory.tum`` / ``groundtruth.tum``
back with evo's own reader, so the numbers in ``metrics.json`` are checked against
``evo_ape`` / ``evo_rpe`` on exactly what a user would feed them.
"""

import json

import numpy as np
import pytest
from evo.core import metrics as evo_metrics
from evo.core import sync
from evo.tools import file_interface

from cimloc.cim.modes import fit_map
from cimloc.datasets import kinect_noise, procedural_scene, read_tum_trajectory
from cimloc.geometry import PinholeCamera, euler_to_rotmat
from cimloc.localize.metrics import (
    MetricsError,
    path_pairs,
    relative_pose_errors,
    relocalization_recall,
    rotation_errors_deg,
    time_to_converge,
    trajectory_metrics,
)
from cimloc.localize.outputs import COVARIANCE_AXES, write_run
from cimloc.localize.pipeline import build_backend
from cimloc.localize.run import RunSettings, localize_sequence

TOL = 1e-9
STATS = {
    "rmse": evo_metrics.StatisticsType.rmse,
    "mean": evo_metrics.StatisticsType.mean,
    "median": evo_metrics.StatisticsType.median,
    "max": evo_metrics.StatisticsType.max,
}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A 60-frame local run on the procedural scene (about 1.8 m of path), written to disk."""
    scene = procedural_scene(1, n_frames=60, n_points=8000, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.15))
    hmgm = fit_map(scene.cloud.points, "hmgm", n_components=256, max_iter=15, seed=0)
    run = localize_sequence(
        scene.sequence(noise=kinect_noise),
        build_backend("hmgm", hmgm),
        settings=RunSettings(n_particles=100, gravity_world=(0.0, 0.0, -1.0)),  # defaults: no odometry
        seed=1,
    )
    out = tmp_path_factory.mktemp("metrics") / "run"
    write_run(run, out)
    return run, out, json.loads((out / "metrics.json").read_text())


def _evo_pair(out):
    ref = file_interface.read_tum_trajectory_file(str(out / "groundtruth.tum"))
    est = file_interface.read_tum_trajectory_file(str(out / "trajectory.tum"))
    return sync.associate_trajectories(ref, est)


def _evo(metric, data):
    metric.process_data(data)
    return {name: metric.get_statistic(kind) for name, kind in STATS.items()}, np.asarray(metric.error)


def test_ate_and_rotation_errors_equal_evo_ape_on_the_written_files(written):
    run, out, m = written
    ref, est = _evo_pair(out)
    assert ref.num_poses == est.num_poses == m["frames"] == 60
    t, t_err = _evo(evo_metrics.APE(evo_metrics.PoseRelation.translation_part), (ref, est))
    r, r_err = _evo(evo_metrics.APE(evo_metrics.PoseRelation.rotation_angle_deg), (ref, est))
    assert m["ate_rmse_m"] == pytest.approx(t["rmse"], abs=TOL)
    assert m["mean_position_error_m"] == pytest.approx(t["mean"], abs=TOL)
    assert m["median_position_error_m"] == pytest.approx(t["median"], abs=TOL)
    assert m["max_position_error_m"] == pytest.approx(t["max"], abs=TOL)
    assert m["mean_rotation_error_deg"] == pytest.approx(r["mean"], abs=TOL)
    assert m["median_rotation_error_deg"] == pytest.approx(r["median"], abs=TOL)
    assert m["max_rotation_error_deg"] == pytest.approx(r["max"], abs=TOL)
    # the recall and the time to converge, recounted from evo's per-frame errors
    assert m["recall_5cm_5deg"] == np.mean((t_err < 0.05) & (r_err < 5.0))
    above = np.nonzero(t_err >= 0.1)[0]
    k = 0 if above.size == 0 else above[-1] + 1
    assert m["time_to_converge_frames"] == (None if k == t_err.size else k)
    if k < t_err.size:
        assert m["time_to_converge_s"] == pytest.approx(ref.timestamps[k] - ref.timestamps[0], abs=TOL)


@pytest.mark.parametrize(
    ("name", "delta", "unit"), [("frame", 1, evo_metrics.Unit.frames), ("metre", 1.0, evo_metrics.Unit.meters)]
)
def test_rpe_equals_evo_rpe_on_the_written_files(written, name, delta, unit):
    _, out, m = written
    ref, est = _evo_pair(out)
    kw = dict(delta=delta, delta_unit=unit, all_pairs=True, pairs_from_reference=True)
    t, t_err = _evo(evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, **kw), (ref, est))
    r, _ = _evo(evo_metrics.RPE(evo_metrics.PoseRelation.rotation_angle_deg, **kw), (ref, est))
    assert m[f"rpe_{name}_pairs"] == t_err.size
    assert t_err.size >= (59 if name == "frame" else 20)
    for s in STATS:
        assert m[f"rpe_{name}_trans_{s}_m"] == pytest.approx(t[s], abs=TOL), s
        assert m[f"rpe_{name}_rot_{s}_deg"] == pytest.approx(r[s], abs=TOL), s


def test_written_trajectories_and_covariance_hold_the_run_exactly(written):
    run, out, _ = written
    ts, T = read_tum_trajectory(out / "trajectory.tum")
    np.testing.assert_array_equal(ts, run.timestamps)  # full precision, so evo sees the estimate itself
    np.testing.assert_allclose(T, run.T_est, rtol=0, atol=1e-14)
    lines = (out / "covariance.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:2] == ["frame", "timestamp"] and len(header) == 2 + 21
    assert header[2] == "cov_x_x_m2" and header[5] == "cov_x_rx_m_rad" and header[-1] == "cov_rz_rz_rad2"
    tab = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    assert tab.shape == (60, 23)
    np.testing.assert_array_equal(tab[:, 0], np.arange(60))
    np.testing.assert_array_equal(tab[:, 1], run.timestamps)
    for f in (0, 17, 59):
        C = np.zeros((6, 6))
        for col, v in zip(header[2:], tab[f, 2:]):
            a, b = col.split("_")[1:3]
            i, j = COVARIANCE_AXES.index(a), COVARIANCE_AXES.index(b)
            C[i, j] = C[j, i] = v
        iu = np.triu_indices(6)
        np.testing.assert_array_equal(C[iu], run.covariance[f][iu])
        # the kernel sums w dev_i dev_j and w dev_j dev_i apart: the two triangles agree to rounding
        np.testing.assert_allclose(C, run.covariance[f], rtol=1e-12, atol=0)


def _line(n, step=0.125):
    """Ground truth moving ``step`` m per frame along x without turning; 10 Hz."""
    T = np.repeat(np.eye(4)[None], n, axis=0)
    T[:, 0, 3] = step * np.arange(n)
    return T, 0.1 * np.arange(n)


def test_recall_median_and_time_to_converge_by_hand():
    T_gt, ts = _line(10)
    T_est = T_gt.copy()
    offsets = [0.3, 0.12, 0.05, 0.11, 0.04, 0.03, 0.02, 0.01, 0.0, 0.0]
    T_est[:, 1, 3] += offsets
    T_est[5, :3, :3] = euler_to_rotmat(0.0, 0.0, np.deg2rad(6.0))
    m = trajectory_metrics(T_est, T_gt, timestamps=ts)
    # below 5 cm and 5 deg: frames 4, 6, 7, 8, 9 (frame 2 sits at 5 cm, frame 5 is turned by 6 deg)
    assert m["recall_5cm_5deg"] == pytest.approx(0.5)
    assert m["median_position_error_m"] == pytest.approx(0.035)
    assert m["median_rotation_error_deg"] == pytest.approx(0.0) and m["max_rotation_error_deg"] == pytest.approx(6.0)
    # the last frame at or above 10 cm is frame 3: converged from frame 4, 0.4 s after the first
    assert (m["time_to_converge_frames"], m["time_to_converge_s"]) == (4, pytest.approx(0.4))
    assert m["converged_frame"] == 1  # the 20 cm threshold of converged_frame: only frame 0 is above
    assert time_to_converge([0.3, 0.2, 0.15], [0.0, 1.0, 2.0]) == (None, None)
    assert time_to_converge([0.01, 0.02], [5.0, 6.0]) == (0, 0.0)
    assert relocalization_recall([0.01, 0.049, 0.05, 0.2, 0.01], [1.0, 4.9, 1.0, 1.0, 5.0]) == pytest.approx(0.4)
    with pytest.raises(MetricsError):
        relocalization_recall([0.1], [1.0, 2.0])
    with pytest.raises(MetricsError):
        time_to_converge([0.1, 0.2], [0.0])


def test_rpe_by_hand_translation_drift_and_a_turning_estimate():
    n = 20
    T_gt, _ = _line(n)
    # exact 0.125 m steps: pairs 8 frames (1 m) apart; 7 frames (0.875 m) are beyond the 0.1 m tolerance
    np.testing.assert_array_equal(path_pairs(T_gt[:, :3, 3]), np.stack([np.arange(12), np.arange(12) + 8], 1))
    drift = T_gt.copy()
    drift[:, 1, 3] += 0.01 * np.arange(n)  # 1 cm of sideways drift per frame
    m = trajectory_metrics(drift, T_gt)
    assert m["rpe_frame_pairs"] == n - 1 and m["rpe_metre_pairs"] == 12
    assert m["rpe_frame_trans_rmse_m"] == pytest.approx(0.01) and m["rpe_frame_trans_max_m"] == pytest.approx(0.01)
    assert m["rpe_metre_trans_mean_m"] == pytest.approx(0.08) and m["rpe_metre_rot_max_deg"] == pytest.approx(0.0)
    # an estimate at the right positions whose yaw grows by 1 deg per frame: E = (Rz(theta_j - theta_i),
    # Rz(-theta_i) d - d) for the ground-truth step d, so |t(E)| = 2 |d| sin(theta_i / 2)
    turn = T_gt.copy()
    theta = np.deg2rad(np.arange(n, dtype=float))
    turn[:, :3, :3] = [euler_to_rotmat(0.0, 0.0, a) for a in theta]
    pairs = np.stack([np.arange(n - 1), np.arange(1, n)], 1)
    t, r = relative_pose_errors(turn, T_gt, pairs)
    np.testing.assert_allclose(t, 2 * 0.125 * np.sin(theta[:-1] / 2), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(r, 1.0, rtol=1e-12)
    m = trajectory_metrics(turn, T_gt)
    assert m["rpe_metre_rot_mean_deg"] == pytest.approx(8.0)
    assert m["rpe_metre_trans_max_m"] == pytest.approx(2 * 1.0 * np.sin(theta[11] / 2))
    np.testing.assert_allclose(rotation_errors_deg(turn, T_gt), np.arange(n), atol=1e-12)


def test_one_frame_and_a_short_path_have_no_rpe_pairs():
    T_gt, ts = _line(1)
    m = trajectory_metrics(T_gt, T_gt, timestamps=ts)
    assert m["rpe_frame_pairs"] == 0 and m["rpe_frame_trans_rmse_m"] is None
    assert m["recall_5cm_5deg"] == 1.0 and m["time_to_converge_frames"] == 0
    T_gt, _ = _line(5, step=0.1)  # 0.4 m of path: no pair 1 m apart
    m = trajectory_metrics(T_gt, T_gt)
    assert m["rpe_metre_pairs"] == 0 and m["rpe_metre_rot_median_deg"] is None and m["rpe_frame_pairs"] == 4
