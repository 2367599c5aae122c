"""cimloc.datasets.folders: the RGB-D Scenes v2, TUM and Open3D folders read and written, missing files."""

import numpy as np
import pytest

from cimloc.datasets import (
    DatasetError,
    MemorySequence,
    open_sequence,
    read_depth_png,
    read_point_cloud,
    read_rgbd_scenes_poses,
    read_scene_pair,
    read_tum_trajectory,
    write_depth_png,
    write_open3d_intrinsics,
    write_open3d_trajectory_log,
    write_rgbd_scenes_poses,
    write_tum_sequence,
    write_tum_trajectory,
)
from cimloc.geometry import PinholeCamera, pose_from_quat_trans


def random_poses(n, seed=0):
    rng = np.random.default_rng(seed)
    return pose_from_quat_trans(rng.normal(size=(n, 4)), rng.normal(size=(n, 3)))


def make_sequence(n=4, camera=None):
    cam = camera or PinholeCamera.rgbd_scenes_v2().scaled(0.125)
    rng = np.random.default_rng(2)
    depths = rng.uniform(0.5, 4.0, size=(n,) + cam.shape).astype(np.float32)
    depths[:, 0, 0] = 0.0
    return MemorySequence(cam, np.arange(n) / 30.0, random_poses(n), depths)


def test_scene03_cloud_and_poses(scene03_ply, scene03_pose):
    cloud = read_point_cloud(scene03_ply)
    assert len(cloud) == 20510 and cloud.normals is not None
    assert np.allclose(np.linalg.norm(cloud.normals, axis=1), 1.0, atol=1e-3)
    poses = read_rgbd_scenes_poses(scene03_pose)
    assert poses.shape == (861, 4, 4)
    assert np.allclose(poses[0], np.eye(4))
    c2, p2 = read_scene_pair(scene03_ply)  # 03_ascii.ply -> 03.pose beside it
    assert len(c2) == 20510 and np.array_equal(p2, poses)


def test_tum_sequence_write_read_round_trip(tmp_path):
    seq = make_sequence()
    out = write_tum_sequence(tmp_path / "seq", seq)
    back = open_sequence(out)
    assert len(back) == 4 and back.camera.shape == seq.camera.shape and back.depth_scale == 5000
    for i in range(4):
        a, b = seq[i], back[i]
        assert a.timestamp == pytest.approx(b.timestamp, abs=1e-6)
        assert np.allclose(a.T_wc, b.T_wc, atol=1e-7)
        assert np.allclose(a.depth_m, b.depth_m, atol=1.0 / 5000)
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_open3d_layout(tmp_path):
    seq = make_sequence(3)
    (tmp_path / "depth").mkdir()
    for i in range(3):
        write_depth_png(tmp_path / "depth" / f"{i:06d}.png", seq[i].depth_m, 1000)
    write_open3d_trajectory_log(tmp_path / "trajectory.log", seq.poses)
    write_open3d_intrinsics(tmp_path / "camera_intrinsic.json", seq.camera)
    o = open_sequence(tmp_path, format="open3d")
    assert len(o) == 3 and o.depth_scale == 1000
    assert np.allclose(o[2].depth_m, seq[2].depth_m, atol=1e-3) and np.allclose(o.poses, seq.poses)
    (tmp_path / "depth" / "000002.png").unlink()
    with pytest.raises(DatasetError, match="2 depth images but 3 poses"):
        open_sequence(tmp_path)


def test_rgbd_scenes_layout(tmp_path):
    seq = make_sequence(3, PinholeCamera.rgbd_scenes_v2())
    (tmp_path / "pc").mkdir()
    img = tmp_path / "imgs" / "scene_05"
    img.mkdir(parents=True)
    write_rgbd_scenes_poses(tmp_path / "pc" / "05.pose", seq.poses)
    for i in range(3):
        write_depth_png(img / f"{i:05d}-depth.png", seq[i].depth_m, 1000)
    s = open_sequence(tmp_path, format="rgbd-scenes", scene=5)
    assert len(s) == 3 and s.camera == PinholeCamera.rgbd_scenes_v2()
    assert np.allclose(s[1].depth_m, seq[1].depth_m, atol=1e-3)
    write_rgbd_scenes_poses(tmp_path / "pc" / "05.pose", seq.poses[:2])
    with pytest.raises(DatasetError, match="3 depth images but 2 poses"):
        open_sequence(tmp_path, format="rgbd-scenes", scene=5)


def test_tum_folder_without_matching_timestamps(tmp_path):
    seq = make_sequence(2)
    out = write_tum_sequence(tmp_path / "seq", seq)
    write_tum_trajectory(out / "groundtruth.txt", seq.timestamps + 100.0, seq.poses)
    with pytest.raises(DatasetError, match="found no matching timestamps"):
        open_sequence(out)


def test_missing_files(tmp_path):
    for fn, name in [
        (read_point_cloud, "x.ply"),
        (read_rgbd_scenes_poses, "x.pose"),
        (read_tum_trajectory, "gt.txt"),
        (lambda p: read_depth_png(p, 1000), "d.png"),
    ]:
        with pytest.raises(DatasetError, match="file not found") as exc:
            fn(tmp_path / name)
        assert name in str(exc.value)
    with pytest.raises(DatasetError, match="cannot tell the layout"):
        open_sequence(tmp_path)
