"""Odometry sources: TUM association by timestamp, ICP from the depth, and ``cimloc localize --odometry``."""

import json

import numpy as np
import pytest

from cimloc.cli import main
from cimloc.datasets import procedural_scene, write_tum_trajectory
from cimloc.geometry import PinholeCamera, pose_from_quat_trans, quat_from_rotvec, quat_to_rotvec
from cimloc.geometry.poses import pose_inverse, pose_to_quat_trans
from cimloc.localize.odometry import OdometryError, associate_odometry, increments, tum_controls

FRAMES = 6


def _pose(rotvec, t):
    return pose_from_quat_trans(quat_from_rotvec(np.asarray(rotvec, float)), np.asarray(t, float))


def test_association_interpolates_between_samples_and_takes_the_nearest_at_the_ends():
    t_odo = np.array([0.0, 0.1, 0.2])
    poses = np.stack([_pose([0, 0, 0.0], [0, 0, 0]), _pose([0, 0, 0.2], [1, 0, 0]), _pose([0, 0, 0.4], [2, 0, 0])])
    frames = np.array([0.05, 0.21, 0.5, 0.1])
    P, found = associate_odometry(frames, t_odo, poses, max_gap_s=0.06)
    assert found.tolist() == [True, True, False, True]
    # 0.05 s: halfway between the first two samples: x = 0.5 m, yaw = 0.1 rad
    np.testing.assert_allclose(P[0][:3, 3], [0.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(quat_to_rotvec(pose_to_quat_trans(P[0])[0]), [0, 0, 0.1], atol=1e-12)
    # 0.21 s: past the last sample, 10 ms from it: that sample
    np.testing.assert_allclose(P[1], poses[2], atol=1e-12)
    np.testing.assert_allclose(P[3], poses[1], atol=1e-12)  # on a sample
    assert np.isnan(P[2]).all()
    # a gap wider than max_gap: only the nearest sample within it
    P2, found2 = associate_odometry(np.array([0.05]), t_odo, poses, max_gap_s=0.04)
    assert not found2[0]
    u = increments(P, found)
    assert u[0] is None and u[2] is None and u[3] is None  # no pose at frame 2
    np.testing.assert_allclose(u[1], pose_inverse(P[0]) @ P[1], atol=1e-12)


def test_tum_file_controls_and_their_errors(tmp_path):
    T = np.stack([_pose([0, 0, 0.05 * i], [0.1 * i, 0, 0]) for i in range(5)])
    path = write_tum_trajectory(tmp_path / "odo.tum", 100.0 + 0.1 * np.arange(5), T)
    u = tum_controls(path, 100.0 + 0.1 * np.arange(5) + 0.001)
    # frames 1 ms after the samples, the next sample 99 ms away (beyond the 20 ms gap): each frame
    # takes its nearest sample, O_k = (Rz(0.05 k), (0.1 k, 0, 0)), so u_3 = (Rz(0.05), Rz(-0.1) (0.1, 0, 0))
    a = 0.1
    np.testing.assert_allclose(u[3], _pose([0, 0, 0.05], [0.1 * np.cos(a), -0.1 * np.sin(a), 0]), atol=1e-9)
    with pytest.raises(OdometryError, match="no depth frame") as e:
        tum_controls(path, np.arange(5) * 0.1)
    assert str(path) in str(e.value)
    with pytest.raises(OdometryError, match="not found"):
        tum_controls(tmp_path / "missing.tum", np.arange(3.0))


@pytest.mark.parametrize("method", ["icp", "icp-open3d"])
def test_icp_recovers_the_relative_pose_of_two_rendered_frames(method):
    from cimloc.localize.odometry import icp_odometry, open3d_icp_odometry

    if method == "icp-open3d":
        pytest.importorskip("open3d", reason="Open3D's ICP needs the cimloc[open3d] extra")
    icp = icp_odometry if method == "icp" else open3d_icp_odometry

    scene = procedural_scene(0, n_frames=8, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.5))
    seq = scene.sequence(slice(0, 8, 6))  # frames 0 and 6: about 10 cm apart
    u = icp(seq, 2)[1]
    truth = pose_inverse(seq.poses[0]) @ seq.poses[1]
    assert np.linalg.norm(truth[:3, 3]) > 0.05
    err = pose_inverse(truth) @ u
    assert np.linalg.norm(err[:3, 3]) < 0.005
    assert np.rad2deg(np.linalg.norm(quat_to_rotvec(pose_to_quat_trans(err)[0]))) < 0.5


@pytest.fixture(scope="module")
def synthetic_truth(tmp_path_factory):
    """The synthetic sequence's ground truth as a TUM file (an odometry stream in the map frame)."""
    scene = procedural_scene(0, n_frames=FRAMES)
    path = tmp_path_factory.mktemp("odo") / "odometry.tum"
    write_tum_trajectory(path, scene.timestamps, scene.poses)
    return path


ARGV = ["localize", "--dataset", "synthetic", "--frames", str(FRAMES), "--components", "24", "--pixels", "32"]


@pytest.mark.parametrize("source", ["none", "simulated", "icp", "icp-open3d", "file"])
def test_cli_runs_with_each_odometry_source(tmp_path, capsys, synthetic_truth, source):
    if source == "icp-open3d":
        pytest.importorskip("open3d", reason="Open3D's ICP needs the cimloc[open3d] extra")
    value = str(synthetic_truth) if source == "file" else source
    rc = main(ARGV + ["--particles", "20", "--odometry", value, "-o", str(tmp_path / "run")])
    assert rc == 0, capsys.readouterr().err
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["odometry_source"] == (f"file:{synthetic_truth}" if source == "file" else source)
    # the adaptive model either way: with a control input it takes the odometry model's noise
    assert m["motion"] == "AdaptiveMotion"
    assert m["odometry_missed_frames"] == (None if source == "none" else 0)
    assert m["settings"]["odometry"] == value and m["settings"]["motion"] == "adaptive"
    assert f"odometry {m['odometry_source']}" in capsys.readouterr().out


@pytest.mark.parametrize("mode", ["local", "global"])
def test_cli_default_odometry_is_icp_in_both_modes_and_never_the_ground_truth(tmp_path, mode):
    extra = ["--particles", "20"] if mode == "local" else ["--particles", "200"]
    assert main(ARGV + extra + ["--mode", mode, "-o", str(tmp_path / "run")]) == 0
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["odometry_source"] == m["settings"]["odometry"] == "icp"


def test_cli_bad_odometry_exits_2_with_one_line(tmp_path, capsys):
    rc = main(ARGV + ["--odometry", str(tmp_path / "nope.tum"), "-o", str(tmp_path / "r1")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--odometry" in err[0] and "nope.tum" in err[0]
    far = write_tum_trajectory(tmp_path / "far.tum", [1000.0, 1001.0], np.stack([np.eye(4)] * 2))
    rc = main(ARGV + ["--odometry", str(far), "-o", str(tmp_path / "r2")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "far.tum" in err[0] and "no depth frame" in err[0]
    assert not (tmp_path / "r1").exists() and not (tmp_path / "r2").exists()


def _numeric_constraint(points, normals):
    """pose_constraint by finite differences of the point-to-plane residuals under SciPy rotations."""
    from scipy.spatial.transform import Rotation

    c = points.mean(axis=0)
    L = np.sqrt(np.mean(np.sum((points - c) ** 2, axis=1)))
    h = 1e-6
    cols = []
    for k in range(6):
        x = np.zeros(6)
        x[k] = h
        moved = Rotation.from_rotvec(x[:3] / L).apply(points - c) + c + x[3:]
        cols.append(np.sum(normals * (moved - points), axis=1) / h)
    J = np.column_stack(cols)
    H = J.T @ J / len(J)
    return np.linalg.eigvalsh(H)[0] / np.trace(H)


def test_pose_constraint_is_the_weakest_share_of_the_point_to_plane_information():
    from scipy.spatial.transform import Rotation

    from cimloc.localize.odometry import pose_constraint

    rng = np.random.default_rng(0)
    g = rng.uniform(-1, 1, (300, 2))
    plane = np.column_stack([g, np.full(300, 2.0)])
    assert pose_constraint(plane, np.tile([0.0, 0, 1], (300, 1))) == pytest.approx(0.0, abs=1e-12)
    u = rng.normal(size=(400, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)  # a sphere: turning about its centre moves nothing
    assert pose_constraint(1.5 * u + [0, 0, 3], u) == pytest.approx(0.0, abs=1e-12)
    a = rng.uniform(0, 2 * np.pi, 400)  # a cylinder: sliding along and turning about its axis
    radial = np.column_stack([np.cos(a), np.sin(a), np.zeros(400)])
    assert pose_constraint(radial + np.column_stack([0 * a, 0 * a, rng.uniform(-1, 1, 400)]), radial) == pytest.approx(
        0.0, abs=1e-12
    )
    # a box room's corner seen at a slant: three walls, against SciPy's rotations by finite differences
    walls = [np.column_stack([np.zeros(100), rng.uniform(0, 3, (100, 2))]), None, None]
    walls[1] = np.column_stack([rng.uniform(0, 3, 80), np.zeros(80), rng.uniform(0, 3, 80)])
    walls[2] = np.column_stack([rng.uniform(0, 3, (60, 2)), np.zeros(60)])
    pts = np.vstack(walls)
    nrm = np.repeat(np.eye(3), [100, 80, 60], axis=0)
    value = pose_constraint(pts, nrm)
    assert value > 0.01
    assert value == pytest.approx(_numeric_constraint(pts, nrm), rel=1e-5)
    R = Rotation.random(random_state=1)  # no dependence on the frame or the unit of the points
    assert pose_constraint(R.apply(pts) * 100 + [5, -2, 7], R.apply(nrm)) == pytest.approx(value, rel=1e-9)
    assert pose_constraint(np.zeros((3, 3)), np.zeros((3, 3))) == 0.0


def test_pixel_stride_keeps_half_a_voxel_at_the_median_depth():
    from cimloc.localize.odometry import pixel_stride

    cam = PinholeCamera(100.0, 120.0, 31.5, 23.5, 64, 48, 5000.0)
    depth = np.full((48, 64), 2.0, np.float32)  # footprint 2 m / 100 px = 2 cm
    assert pixel_stride(depth, cam, 0.09) == 2 and pixel_stride(depth, cam, 0.03) == 1
    depth[:, :40] = 0.5  # median 0.5 m: 0.5 cm per pixel
    assert pixel_stride(depth, cam, 0.085) == 8
    assert pixel_stride(np.zeros((48, 64), np.float32), cam, 0.03) == 1


def test_icp_rejects_a_registration_that_one_wall_cannot_fix():
    import open3d as o3d

    from cimloc.localize.odometry import ICP_MIN_CONSTRAINT, icp_increment

    g = np.stack(np.meshgrid(np.linspace(-1, 1, 40), np.linspace(-1, 1, 40)), -1).reshape(-1, 2)
    wall = np.column_stack([g, np.full(len(g), 2.0)])  # the plane z = 2 m: x and y slide freely

    def cloud(points):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.2, max_nn=30))
        return pc

    src, dst = cloud(wall + [0.03, 0.0, 0.0]), cloud(wall)
    assert icp_increment(o3d, src, dst, np.eye(4), 0.03, min_constraint=0.0) is not None
    assert icp_increment(o3d, src, dst, np.eye(4), 0.03, min_constraint=ICP_MIN_CONSTRAINT) is None
