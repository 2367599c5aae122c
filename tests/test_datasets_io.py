"""cimloc.datasets readers and writers: real files, round trips and every bad input."""

import numpy as np
import pytest
from PIL import Image

from cimloc.datasets import (
    DatasetError,
    MemorySequence,
    PointCloud,
    associate_timestamps,
    fuse_frames,
    open_sequence,
    read_depth_png,
    read_open3d_intrinsics,
    read_open3d_trajectory_log,
    read_point_cloud,
    read_rgbd_scenes_poses,
    read_scene_pair,
    read_tum_trajectory,
    voxel_downsample,
    write_depth_png,
    write_open3d_intrinsics,
    write_open3d_trajectory_log,
    write_ply,
    write_rgbd_scenes_poses,
    write_tum_sequence,
    write_tum_trajectory,
)
from cimloc.geometry import PinholeCamera, pose_from_quat_trans


def random_poses(n, seed=0):
    rng = np.random.default_rng(seed)
    return pose_from_quat_trans(rng.normal(size=(n, 4)), rng.normal(size=(n, 3)))


# ------------------------------------------------------------------ real data


def test_scene03_cloud_and_poses(scene03_ply, scene03_pose):
    cloud = read_point_cloud(scene03_ply)
    assert len(cloud) == 20510 and cloud.normals is not None
    assert np.allclose(np.linalg.norm(cloud.normals, axis=1), 1.0, atol=1e-3)
    poses = read_rgbd_scenes_poses(scene03_pose)
    assert poses.shape == (861, 4, 4)
    assert np.allclose(poses[0], np.eye(4))
    c2, p2 = read_scene_pair(scene03_ply)  # 03_ascii.ply -> 03.pose beside it
    assert len(c2) == 20510 and np.array_equal(p2, poses)


def test_tum_depth_png_decodes_to_metres(shared_data):
    d = read_depth_png(shared_data / "tum" / "TUM_depth.png", 5000)
    assert d.dtype == np.float32 and d.shape == (480, 640)
    assert d.max() == pytest.approx(9.33, abs=0.01)
    assert 0.5 < (d > 0).mean() < 1.0


# ------------------------------------------------------------------ round trips


@pytest.mark.parametrize("ascii", [True, False])
def test_ply_round_trip(tmp_path, ascii):
    rng = np.random.default_rng(0)
    n = rng.normal(size=(100, 3))
    cloud = PointCloud(rng.normal(size=(100, 3)), n / np.linalg.norm(n, axis=1, keepdims=True))
    path = write_ply(tmp_path / "c.ply", cloud, ascii=ascii)
    back = read_point_cloud(path)
    assert np.allclose(back.points, cloud.points) and np.allclose(back.normals, cloud.normals)


def test_binary_ply_float32_big_endian_without_normals(tmp_path):
    pts = np.arange(12, dtype=">f4").reshape(4, 3)
    head = (
        b"ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
        b"property float z\nend_header\n"
    )
    (tmp_path / "b.ply").write_bytes(head + pts.tobytes())
    c = read_point_cloud(tmp_path / "b.ply")
    assert c.normals is None and np.array_equal(c.points, pts.astype(np.float64))


def test_pcd_ascii_and_binary(tmp_path):
    head = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z normal_x normal_y normal_z\nSIZE 4 4 4 4 4 4\n"
        "TYPE F F F F F F\nCOUNT 1 1 1 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\n"
    )
    (tmp_path / "a.pcd").write_text(head + "DATA ascii\n0 0 1 0 0 1\n1 2 3 0 1 0\nnan nan nan 0 0 1\n")
    a = read_point_cloud(tmp_path / "a.pcd")
    assert len(a) == 2 and np.allclose(a.points[1], [1, 2, 3]) and np.allclose(a.normals[1], [0, 1, 0])
    rec = np.array([[0, 0, 1, 0, 0, 1], [1, 2, 3, 0, 1, 0], [4, 5, 6, 1, 0, 0]], "<f4")
    (tmp_path / "b.pcd").write_bytes((head + "DATA binary\n").encode() + rec.tobytes())
    b = read_point_cloud(tmp_path / "b.pcd")
    assert len(b) == 3 and np.allclose(b.points[2], [4, 5, 6])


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


def test_depth_png_round_trip_and_intrinsics(tmp_path):
    d = np.array([[0.0, 1.2345], [9.0, 20.0]], np.float32)
    write_depth_png(tmp_path / "d.png", d, 5000)
    back = read_depth_png(tmp_path / "d.png", 5000)
    assert back[0, 1] == pytest.approx(1.2345, abs=1e-4) and back[0, 0] == 0 and back[1, 1] == 0  # > 13.1 m
    cam = PinholeCamera.tum().scaled(0.5)
    write_open3d_intrinsics(tmp_path / "cam.json", cam)
    assert read_open3d_intrinsics(tmp_path / "cam.json", 5000.0) == cam


def make_sequence(n=4, camera=None):
    cam = camera or PinholeCamera.rgbd_scenes_v2().scaled(0.125)
    rng = np.random.default_rng(2)
    depths = rng.uniform(0.5, 4.0, size=(n,) + cam.shape).astype(np.float32)
    depths[:, 0, 0] = 0.0
    return MemorySequence(cam, np.arange(n) / 30.0, random_poses(n), depths)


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


def test_fuse_frames_and_voxels():
    cam = PinholeCamera.rgbd_scenes_v2().scaled(0.125)
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    seq = MemorySequence(cam, np.arange(3.0), T, np.full((3,) + cam.shape, 2.0, np.float32))
    cloud = fuse_frames(seq, voxel_m=0.05, stride=1)
    assert np.allclose(cloud.points[:, 2], 2.0, atol=1e-6)
    # identical frames fuse to the voxels of one frame
    one = voxel_downsample(fuse_frames(seq, voxel_m=0.05, stride=1, max_frames=1).points, 0.05)
    assert len(cloud) == len(one)
    keys = np.floor(cloud.points / 0.05)
    assert len(np.unique(keys, axis=0)) == len(cloud)


# ------------------------------------------------------------------ bad input


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    return p


PLY_HEAD = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n"


@pytest.mark.parametrize(
    "text, match",
    [
        ("plx\n", "not a PLY file"),
        ("ply\nformat ascii 1.0\nelement vertex 2\n", "end_header"),
        ("ply\nformat weird 1.0\nend_header\n", "line 2.*format"),
        (PLY_HEAD + "0 0 0\n", "line 9.*file ends after 1 of 2 vertex lines"),
        (PLY_HEAD + "0 0 0\n1 2\n", "line 9.*2 values; expected 3"),
        (PLY_HEAD + "0 0 0\n1 2 zz\n", "line 9.*non-numeric"),
        (PLY_HEAD + "0 0 0\n1 2 inf\n", "line 9.*non-finite"),
        ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n", "lacks properties"),
    ],
)
def test_malformed_ply(tmp_path, text, match):
    p = write(tmp_path, "bad.ply", text)
    with pytest.raises(DatasetError, match=match) as exc:
        read_point_cloud(p)
    assert str(p) in str(exc.value)


def test_truncated_binary_ply(tmp_path):
    head = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
        b"property float z\nend_header\n"
    )
    p = write(tmp_path, "t.ply", head + b"\0" * 20)
    with pytest.raises(DatasetError, match="20 bytes; expected 48"):
        read_point_cloud(p)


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


def test_depth_png_that_is_not_16_bit(tmp_path):
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(tmp_path / "d8.png")
    with pytest.raises(DatasetError, match="8-bit grayscale PNG; expected a 16-bit") as exc:
        read_depth_png(tmp_path / "d8.png", 1000)
    assert "d8.png" in str(exc.value)
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(tmp_path / "rgb.png")
    with pytest.raises(DatasetError, match="RGB PNG"):
        read_depth_png(tmp_path / "rgb.png", 1000)
    write(tmp_path, "fake.png", b"GIF89a" + b"\0" * 40)
    with pytest.raises(DatasetError, match="not a PNG"):
        read_depth_png(tmp_path / "fake.png", 1000)


def test_tum_folder_without_matching_timestamps(tmp_path):
    seq = make_sequence(2)
    out = write_tum_sequence(tmp_path / "seq", seq)
    write_tum_trajectory(out / "groundtruth.txt", seq.timestamps + 100.0, seq.poses)
    with pytest.raises(DatasetError, match="found no matching timestamps"):
        open_sequence(out)


def test_point_cloud_extension_picks_the_reader(tmp_path):
    from cimloc.datasets.clouds import CLOUD_READERS

    assert set(CLOUD_READERS) == {".ply", ".pcd"}
    pts = np.arange(12, dtype=np.float64).reshape(4, 3)
    write_ply(tmp_path / "c.PLY", PointCloud(pts))
    assert np.array_equal(read_point_cloud(tmp_path / "c.PLY").points, pts)
    with pytest.raises(DatasetError, match="unknown point cloud extension '.xyz'") as exc:
        read_point_cloud(tmp_path / "c.xyz")
    assert "c.xyz" in str(exc.value)


# ------------------------------------------------------------------ layering


def _module_imports(package: str) -> dict[str, set[str]]:
    """Every module of ``package`` (its ``__init__`` included) and the cimloc modules it imports, lazily or not."""
    import ast
    import importlib
    from pathlib import Path

    root = Path(importlib.import_module(package).__file__).parent
    names = {}
    for f in root.glob("*.py"):
        names[package if f.stem == "__init__" else f"{package}.{f.stem}"] = f
    graph = {}
    for name, f in names.items():
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                cands = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                cands = [a.name for a in node.names]
            else:
                continue
            deps |= {c for c in cands if c in names and c != name}
        graph[name] = deps
    return graph


@pytest.mark.parametrize("package", ["cimloc.datasets", "cimloc.geometry"])
def test_no_module_imports_one_that_imports_it_back(package):
    """The package's import graph (function-level imports and the package itself included) has no cycle."""
    graph = _module_imports(package)
    assert len(graph) >= 5 and all(d.startswith(package) for deps in graph.values() for d in deps)
    done, path = set(), []

    def visit(m):
        assert m not in path, "import circle: " + " -> ".join(path[path.index(m) :] + [m])
        if m in done:
            return
        path.append(m)
        for d in sorted(graph[m]):
            visit(d)
        path.pop()
        done.add(m)

    for m in sorted(graph):
        visit(m)
