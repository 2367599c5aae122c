"""The rotated-world global study: its rigid transform, the moved scene, one run's row and the summary line."""

import numpy as np
import pytest

from cimloc.cim.modes import fit_map
from cimloc.datasets import procedural_scene
from cimloc.geometry import PinholeCamera
from cimloc.localize.metrics import convergence_frame
from cimloc.studies import rotated_global as rg


def test_random_rigid_is_a_seeded_tilted_rigid_transform():
    for seed in range(5):
        A = rg.random_rigid(seed)
        R = A[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert np.array_equal(A[3], [0, 0, 0, 1]) and np.all(np.abs(A[:3, 3]) <= 5.0)
        # the old z axis tilts away from the new one: gravity along no axis of the moved world
        assert np.degrees(np.arccos(R[2, 2])) > 10.0
        np.testing.assert_array_equal(A, rg.random_rigid(seed))
    assert not np.array_equal(rg.random_rigid(0), rg.random_rigid(1))


def test_rigidly_moved_moves_cloud_normals_mesh_and_flight():
    scene = procedural_scene(0, n_frames=4, n_points=500, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.1))
    A = rg.random_rigid(3)
    moved = rg.rigidly_moved(scene, A)
    R, t = A[:3, :3], A[:3, 3]
    np.testing.assert_allclose(moved.cloud.points, scene.cloud.points @ R.T + t)
    np.testing.assert_allclose(moved.mesh.vertices, scene.mesh.vertices @ R.T + t)
    if scene.cloud.normals is not None:
        np.testing.assert_allclose(moved.cloud.normals, scene.cloud.normals @ R.T)
    np.testing.assert_allclose(moved.poses, np.einsum("ij,fjk->fik", A, scene.poses))
    # the camera sees the same depth in the moved world
    d0, d1 = scene.sequence()[2].depth_m, moved.sequence()[2].depth_m
    assert np.mean(np.abs(d0 - d1) < 1e-3) > 0.99


def test_one_global_run_row_and_the_summary():
    scene = procedural_scene(1, n_frames=6, n_points=4000, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.1))
    seq = scene.sequence()
    hm = fit_map(scene.cloud.points, "hmgm", n_components=48, max_iter=5, seed=0).set_frame(
        np.eye(4), np.array([0.0, 0.0, -1.0])
    )
    row = rg.global_run(seq, hm, "hmgm", 0, frames=6, particles=500, odometry="none")
    assert (row["backend"], row["seed"], row["frames"], row["odometry"]) == ("hmgm", 0, 6, "none")
    assert row["target_met"] == (row["converged_frame"] is not None and row["converged_frame"] < rg.TARGET_FRAMES)
    assert 0.0 <= row["recall_5cm_5deg"] <= 1.0 and row["load_average"] >= 0.0
    assert row["handover_frame"] is None or 0 <= row["handover_frame"] < 6
    if row["converged_frame"] is None:
        assert row["time_to_converge_s"] is None and row["ate_after_convergence_m"] is None
    rows = [
        {"target_met": True, "converged_frame": 12, "recall_5cm_5deg": 0.5, "median_position_error_m": 0.04,
         "median_rotation_error_deg": 1.0},
        {"target_met": False, "converged_frame": 40, "recall_5cm_5deg": 0.1, "median_position_error_m": 0.2,
         "median_rotation_error_deg": 3.0},
        {"target_met": False, "converged_frame": None, "recall_5cm_5deg": 0.0, "median_position_error_m": 1.0,
         "median_rotation_error_deg": 90.0},
    ]  # fmt: skip
    line = rg.summarize(rows)
    assert "in 1 of 3 seeds" in line and "converged at all: 2, median frame 26.0" in line
    assert "recall at 5 cm / 5 deg 0.10" in line and "0.200 m / 3.0 deg" in line
    assert convergence_frame(np.array([0.3, 0.05, 0.2, 0.05, 0.04]), rg.TARGET_M) == 3  # the target's rule
