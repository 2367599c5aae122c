"""cimloc.datasets.trajectories: .pose, TUM and trajectory.log files, timestamp association, bad files."""

import numpy as np
import pytest

from cimloc.datasets import (
    DatasetError,
    associate_timestamps,
    read_open3d_trajectory_log,
    read_rgbd_scenes_poses,
    read_tum_trajectory,
    write_open3d_trajectory_log,
    write_rgbd_scenes_poses,
    write_tum_trajectory,
)
from cimloc.geometry import pose_from_quat_trans


def random_poses(n, seed=0):
    rng = np.random.default_rng(seed)
    return pose_from_quat_trans(rng.normal(size=(n, 4)), rng.normal(size=(n, 3)))


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    return p


def test_trajectory_round_trips(tmp_path):
    T = random_poses(5)
    write_rgbd_scenes_poses(tmp_path / "x.pose", T)
    assert np.allclose(read_rgbd_scenes_poses(tmp_path / "x.pose"), T, atol=1e-8)
    ts = np.arange(5) * 0.1 + 1e9
    write_tum_trajectory(tmp_path / "gt.txt", ts, T)
    ts2, T2 = read_tum_trajectory(tmp_path / "gt.txt")
    assert np.allclose(ts2, ts) and np.allclose(T2, T, atol=1e-8)
    write_open3d_trajectory_log(tmp_path / "trajectory.log", T)
    assert np.allclose(read_open3d_trajectory_log(tmp_path / "trajectory.log"), T, atol=1e-10)


def test_tum_quaternion_order_is_converted(tmp_path):
    # 90 degrees about z, written in TUM order (qx qy qz qw)
    s = np.sqrt(0.5)
    (tmp_path / "gt.txt").write_text(f"# t tx ty tz qx qy qz qw\n1.0 1 2 3 0 0 {s} {s}\n")
    _, T = read_tum_trajectory(tmp_path / "gt.txt")
    assert np.allclose(T[0, :3, :3] @ [1, 0, 0], [0, 1, 0]) and np.allclose(T[0, :3, 3], [1, 2, 3])


def test_associate_timestamps():
    iq, ir = associate_timestamps([0.0, 0.1, 0.2, 5.0], [0.005, 0.095, 0.3])
    assert iq.tolist() == [0, 1] and ir.tolist() == [0, 1]
    with pytest.raises(DatasetError, match="found no matching timestamps.*max. time diff 0.02"):
        associate_timestamps([0.0, 1.0], [10.0, 11.0])


@pytest.mark.parametrize(
    "text, match",
    [
        ("1 0 0 0 0 0 0\n1 0 0 0 0 0\n", "line 2.*6 columns; expected 7"),
        ("1 0 0 0 0 0 0\n1 0 0 nan 0 0 0\n", "line 2.*non-finite"),
        ("1 0 0 0 0 0 0\n0 0 0 0 1 2 3\n", "line 2.*quaternion.*zero-norm"),
        ("1 0 0 0 0 0 x\n", "line 1.*non-numeric"),
        ("", "no data lines"),
    ],
)
def test_bad_pose_files(tmp_path, text, match):
    p = write(tmp_path, "bad.pose", text)
    with pytest.raises(DatasetError, match=match) as exc:
        read_rgbd_scenes_poses(p)
    assert str(p) in str(exc.value)


def test_bad_tum_and_log(tmp_path):
    p = write(tmp_path, "gt.txt", "# c\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match="line 3.*7 columns; expected 8"):
        read_tum_trajectory(p)
    p = write(tmp_path, "t.log", "0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n1 1 2\n1 0 0\n")
    with pytest.raises(DatasetError, match="multiple of 5"):
        read_open3d_trajectory_log(p)
