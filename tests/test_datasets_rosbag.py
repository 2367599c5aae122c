"""ROS bags as a dataset layout: real bags written with rosbags' own writers (ROS 1, ROS 2 sqlite3 and MCAP)
from the procedural scene, read back by :func:`cimloc.datasets.rosbag.open_rosbag`; the CLI on a bag (its topic
options, cimloc.commands._bag_options); bad bags."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from cimloc.cli import main
from cimloc.datasets import DatasetError, kinect_noise, procedural_scene
from cimloc.datasets.depth_png import depth_to_units
from cimloc.datasets.rosbag import is_rosbag, open_rosbag
from cimloc.geometry import PinholeCamera, pose_compose, pose_inverse, pose_to_quat_trans

N_FRAMES = 12
T0_NS = 1_700_000_000_000_000_000


@pytest.fixture(scope="module")
def scene():
    return procedural_scene(3, n_frames=N_FRAMES, n_points=4000, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.1))


@pytest.fixture(scope="module")
def depths(scene):
    seq = scene.sequence(noise=kinect_noise, seed=0)  # with the sensor's dropouts (0 = no return)
    return np.stack([seq[i].depth_m for i in range(len(seq))])


def _ts(ros1: bool):
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # not in rosbags' Noetic store; its one-line definition
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    return ts


def _header(ts, ros1, t_ns, frame):
    T = ts.types["builtin_interfaces/msg/Time"]
    H = ts.types["std_msgs/msg/Header"]
    stamp = T(sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    return H(seq=0, stamp=stamp, frame_id=frame) if ros1 else H(stamp=stamp, frame_id=frame)


def _image(ts, ros1, t_ns, depth_m, encoding, frame="camera_optical"):
    h, w = depth_m.shape
    if encoding == "16UC1":
        data, step = depth_to_units(depth_m, 1000.0).astype("<u2").view(np.uint8).reshape(-1), 2 * w
    elif encoding == "32FC1":  # no return as NaN, as ROS drivers write it
        d = np.where(depth_m > 0, depth_m, np.float32(np.nan)).astype("<f4")
        data, step = d.view(np.uint8).reshape(-1), 4 * w
    else:  # rgb8: what a colour camera publishes
        data, step = np.zeros(3 * w * h, dtype=np.uint8), 3 * w
    Image = ts.types["sensor_msgs/msg/Image"]
    return Image(
        header=_header(ts, ros1, t_ns, frame),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=step,
        data=data,
    )


def _camera_info(ts, ros1, t_ns, cam: PinholeCamera):
    CI = ts.types["sensor_msgs/msg/CameraInfo"]
    ROI = ts.types["sensor_msgs/msg/RegionOfInterest"]
    K = np.array([cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1], dtype=np.float64)
    P = np.array([cam.fx, 0, cam.cx, 0, 0, cam.fy, cam.cy, 0, 0, 0, 1, 0], dtype=np.float64)
    arrays = {"D": np.zeros(5), "K": K, "R": np.eye(3).reshape(-1), "P": P}
    if not ros1:
        arrays = {k.lower(): v for k, v in arrays.items()}
    return CI(
        header=_header(ts, ros1, t_ns, "camera_optical"),
        height=cam.height,
        width=cam.width,
        distortion_model="plumb_bob",
        binning_x=0,
        binning_y=0,
        roi=ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
        **arrays,
    )


def _geometry(ts, T):
    q, t = pose_to_quat_trans(T)
    P = ts.types["geometry_msgs/msg/Point"](x=t[0], y=t[1], z=t[2])
    Q = ts.types["geometry_msgs/msg/Quaternion"](x=q[1], y=q[2], z=q[3], w=q[0])
    V = ts.types["geometry_msgs/msg/Vector3"](x=t[0], y=t[1], z=t[2])
    return ts.types["geometry_msgs/msg/Pose"](position=P, orientation=Q), ts.types["geometry_msgs/msg/Transform"](
        translation=V, rotation=Q
    )


def _pose_stamped(ts, ros1, t_ns, T):
    return ts.types["geometry_msgs/msg/PoseStamped"](header=_header(ts, ros1, t_ns, "world"), pose=_geometry(ts, T)[0])


def _tf(ts, ros1, t_ns, parent, child, T):
    TS = ts.types["geometry_msgs/msg/TransformStamped"]
    tr = TS(header=_header(ts, ros1, t_ns, parent), child_frame_id=child, transform=_geometry(ts, T)[1])
    return ts.types["tf2_msgs/msg/TFMessage"](transforms=[tr])


def _odometry(ts, ros1, t_ns, T, child):
    PWC = ts.types["geometry_msgs/msg/PoseWithCovariance"](pose=_geometry(ts, T)[0], covariance=np.zeros(36))
    V = ts.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    tw = ts.types["geometry_msgs/msg/Twist"](linear=V, angular=V)
    TWC = ts.types["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=np.zeros(36))
    return ts.types["nav_msgs/msg/Odometry"](
        header=_header(ts, ros1, t_ns, "odom"), child_frame_id=child, pose=PWC, twist=TWC
    )


#: camera_optical in base_link (a static extrinsic: the camera 10 cm ahead, optical axes of REP 103)
T_BASE_CAM = np.array([[0.0, 0.0, 1.0, 0.1], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.05], [0.0, 0.0, 0.0, 1.0]])


def write_bag(
    path,
    scene,
    depths,
    *,
    kind="ros2-sqlite3",
    encoding="16UC1",
    ground_truth="pose",
    camera_info=True,
    odometry=False,
    extra_depth_topic=False,
    frames=N_FRAMES,
):
    """A bag of the scene's frames (depth, CameraInfo, ground truth as a pose topic or /tf, odometry)."""
    ros1 = kind == "ros1"
    ts = _ts(ros1)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    if ros1:
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if kind == "ros2-mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    msgs = []  # (topic, msgtype, t_ns, msg)
    dt_ns = int(round(1e9 * (scene.timestamps[1] - scene.timestamps[0])))
    for i in range(frames):
        t = T0_NS + i * dt_ns
        msgs.append(("/camera/depth/image_raw", "sensor_msgs/msg/Image", t, _image(ts, ros1, t, depths[i], encoding)))
        if extra_depth_topic:
            msgs.append(("/camera2/depth", "sensor_msgs/msg/Image", t, _image(ts, ros1, t, depths[i], encoding)))
        if camera_info:
            msgs.append(
                ("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo", t, _camera_info(ts, ros1, t, scene.camera))
            )
        T = scene.poses[i]
        if ground_truth == "pose":
            msgs.append(("/mocap/pose", "geometry_msgs/msg/PoseStamped", t, _pose_stamped(ts, ros1, t, T)))
        elif ground_truth == "tf":  # world -> base_link dynamic, base_link -> camera_optical static
            T_wb = pose_compose(T, pose_inverse(T_BASE_CAM))
            msgs.append(
                ("/tf", "tf2_msgs/msg/TFMessage", t + 1000, _tf(ts, ros1, t + 1000, "world", "base_link", T_wb))
            )
        if odometry:  # the odometry of base_link in its own odom frame (world shifted by 1 m)
            T_ob = pose_compose(T, pose_inverse(T_BASE_CAM))
            T_ob[:3, 3] -= 1.0
            msgs.append(("/odom", "nav_msgs/msg/Odometry", t + 2000, _odometry(ts, ros1, t + 2000, T_ob, "base_link")))
    if ground_truth == "tf" or odometry:
        msgs.append(
            (
                "/tf_static",
                "tf2_msgs/msg/TFMessage",
                T0_NS,
                _tf(ts, ros1, T0_NS, "base_link", "camera_optical", T_BASE_CAM),
            )
        )
    with writer:
        conns = {}
        for topic, msgtype, _, _ in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
        for topic, msgtype, t, msg in sorted(msgs, key=lambda m: m[2]):
            writer.write(conns[topic], t, ser(msg, msgtype))
    return path


KINDS = {"ros1": "flight.bag", "ros2-sqlite3": "flight_sqlite", "ros2-mcap": "flight_mcap"}


@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize("encoding", ["16UC1", "32FC1"])
def test_bag_reads_back_what_was_written(tmp_path, scene, depths, kind, encoding):
    bag = write_bag(tmp_path / KINDS[kind], scene, depths, kind=kind, encoding=encoding)
    assert is_rosbag(bag)
    seq = open_rosbag(bag)
    assert len(seq) == N_FRAMES
    assert seq.topics.depth == "/camera/depth/image_raw" and seq.topics.ground_truth == "/mocap/pose"
    cam = scene.camera
    assert (seq.camera.fx, seq.camera.fy, seq.camera.cx, seq.camera.cy) == (cam.fx, cam.fy, cam.cx, cam.cy)
    assert seq.camera.shape == cam.shape
    dt = scene.timestamps[1] - scene.timestamps[0]
    np.testing.assert_allclose(seq.timestamps, 1.7e9 + np.arange(N_FRAMES) * round(dt * 1e9) * 1e-9, rtol=0, atol=1e-6)
    np.testing.assert_allclose(seq.poses, scene.poses[:N_FRAMES], atol=1e-12)
    for i in (0, 5, N_FRAMES - 1):
        d = seq[i].depth_m
        assert d.dtype == np.float32
        if encoding == "16UC1":  # millimetres, as written
            expected = depth_to_units(depths[i], 1000.0).astype(np.float32) / np.float32(1000.0)
        else:
            expected = depths[i]
            assert np.any(expected == 0)  # the NaNs written for no return read back as 0
        np.testing.assert_array_equal(d, expected)
    if kind != "ros1":  # a rosbag2 storage file alone, without its metadata.yaml
        single = open_rosbag(next(p for p in bag.iterdir() if p.suffix in (".db3", ".mcap")))
        np.testing.assert_array_equal(single[3].depth_m, seq[3].depth_m)
        np.testing.assert_array_equal(single.poses, seq.poses)


def test_ground_truth_from_tf_chain_and_odometry_through_the_static_extrinsic(tmp_path, scene, depths):
    bag = write_bag(tmp_path / "tf_bag", scene, depths, ground_truth="tf", odometry=True)
    seq = open_rosbag(bag, odometry_topic="/odom")
    # default frames: the top of the tree (world) to the depth image's frame (camera_optical)
    assert seq.topics.ground_truth == "/tf:world->camera_optical"
    np.testing.assert_allclose(seq.poses, scene.poses[:N_FRAMES], atol=1e-9)
    # odometry of base_link carried to the camera: the camera's trajectory shifted by -1 m
    expected = scene.poses[:N_FRAMES].copy()
    expected[:, :3, 3] -= 1.0
    np.testing.assert_allclose(seq.odometry, expected, atol=1e-9)
    # explicit frames: base_link in world
    seq_b = open_rosbag(bag, tf_frames=("world", "base_link"))
    np.testing.assert_allclose(seq_b.poses, pose_compose(scene.poses[:N_FRAMES], pose_inverse(T_BASE_CAM)), atol=1e-9)


def test_topic_detection_lists_the_candidates(tmp_path, scene, depths):
    bag = write_bag(tmp_path / "two", scene, depths, extra_depth_topic=True, frames=3)
    with pytest.raises(DatasetError, match=r"several sensor_msgs/msg/Image topics.*/camera2/depth.*--depth-topic"):
        open_rosbag(bag)
    seq = open_rosbag(bag, depth_topic="/camera2/depth", camera_info_topic="/camera/depth/camera_info")
    assert len(seq) == 3 and seq.topics.depth == "/camera2/depth"


@pytest.mark.parametrize(
    "make, kwargs, pattern",
    [
        ({"encoding": "rgb8"}, {}, r"field 'encoding'.*'rgb8'"),
        ({"camera_info": False}, {}, r"field '--camera-info-topic'.*no sensor_msgs/msg/CameraInfo"),
        ({}, {"depth_topic": "/nope"}, r"field '--depth-topic'.*no topic '/nope'"),
        ({}, {"pose_topic": "/camera/depth/camera_info"}, r"field '--pose-topic'.*holds sensor_msgs/msg/CameraInfo"),
        ({"ground_truth": None}, {}, r"field '--pose-topic'.*no geometry_msgs/msg/PoseStamped"),
        ({"ground_truth": "tf"}, {"tf_frames": ("world", "map")}, r"field '--tf-frames'.*'map'"),
        ({}, {"odometry_topic": "/odom"}, r"field '--odometry-topic'.*no topic '/odom'"),
    ],
)
def test_bad_bags_name_the_file_and_field(tmp_path, scene, depths, make, kwargs, pattern):
    bag = write_bag(tmp_path / "bad.bag", scene, depths, kind="ros1", frames=3, **make)
    with pytest.raises(DatasetError, match=pattern) as info:
        open_rosbag(bag, **kwargs)
    assert str(bag) in str(info.value)


def test_empty_and_truncated_bags(tmp_path, scene, depths):
    empty = tmp_path / "empty.bag"
    with Writer1(empty):
        pass
    with pytest.raises(DatasetError, match="no messages") as info:
        open_rosbag(empty)
    assert str(empty) in str(info.value)
    for kind, name in (("ros1", "t.bag"), ("ros2-mcap", "t_mcap"), ("ros2-sqlite3", "t_sql")):
        bag = write_bag(tmp_path / name, scene, depths, kind=kind, frames=4)
        f = bag if kind == "ros1" else next(p for p in bag.iterdir() if p.suffix in (".db3", ".mcap"))
        data = f.read_bytes()
        f.write_bytes(data[: len(data) // 2])
        with pytest.raises(DatasetError) as info:
            open_rosbag(bag)
        assert str(bag) in str(info.value)


def test_cli_map_and_localize_on_a_bag(tmp_path, scene, depths, capsys):
    import json

    bag = write_bag(tmp_path / "flight.bag", scene, depths, kind="ros1", odometry=True, ground_truth="tf")
    out = tmp_path / "map.npz"
    common = ["--odometry-topic", "/odom"]
    rc = main(["map", "--dataset", str(bag), "-o", str(out), "--components", "24", "--voxel-m", "0.08"])
    assert rc == 0, capsys.readouterr().err
    assert "map: hmgm" in capsys.readouterr().out
    run = tmp_path / "run"
    argv = ["localize", "--dataset", str(bag), "--format", "rosbag", "--map", str(out), "--particles", "30"]
    rc = main(argv + ["--pixels", "64", "--odometry", "-o", str(run)] + common)
    assert rc == 0, capsys.readouterr().err
    m = json.loads((run / "metrics.json").read_text())
    assert m["format"] == "rosbag" and m["odometry_source"] == "recorded"
    assert len((run / "trajectory.tum").read_text().splitlines()) == N_FRAMES + 1
    assert m["ate_rmse_m"] < 0.3
    # bad bag through the CLI: one line on stderr naming the file and field, exit 2
    rc = main(["map", "--dataset", str(bag), "-o", str(tmp_path / "m2.npz"), "--depth-topic", "/missing"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and str(bag) in err and "--depth-topic" in err
    assert not (tmp_path / "m2.npz").exists()
    rc = main(["map", "--dataset", str(tmp_path), "-o", str(tmp_path / "m3.npz"), "--depth-topic", "/d"])
    err = capsys.readouterr().err
    assert rc == 2 and "field '--depth-topic': only for ROS bags" in err


def test_decode_depth_big_endian_with_row_padding(tmp_path):
    from types import SimpleNamespace

    from cimloc.datasets.rosbag import decode_depth

    mm = np.array([[1000, 0, 2500], [65535, 42, 7]], dtype=">u2")
    rows = np.zeros((2, 8), dtype=np.uint8)  # 6 bytes of pixels + 2 bytes of padding per row
    rows[:, :6] = mm.view(np.uint8).reshape(2, 6)
    msg = SimpleNamespace(encoding="16UC1", is_bigendian=1, height=2, width=3, step=8, data=rows.reshape(-1))
    np.testing.assert_array_equal(decode_depth(msg, tmp_path, "/d"), mm.astype(np.float32) / np.float32(1000))
    msg.data = rows.reshape(-1)[:10]  # shorter than height x step
    with pytest.raises(DatasetError, match="field 'data'"):
        decode_depth(msg, tmp_path, "/d")


def test_tf_tree_lookup_both_ways_and_unconnected():
    from cimloc.datasets.tf_tree import TfTree
    from cimloc.geometry import euler_to_rotmat

    def pose(yaw, t):
        T = np.eye(4)
        T[:3, :3] = euler_to_rotmat(0.0, 0.0, yaw)
        T[:3, 3] = t
        return T

    tree = TfTree()
    A = pose(0.3, [1.0, 2.0, 0.0])  # world -> base at t = 0 and t = 1 (moving)
    B = pose(-0.2, [1.5, 2.0, 0.5])
    S = pose(1.0, [0.1, 0.0, 0.2])  # base -> cam, static
    tree.add("world", "base", 0.0, A, static=False)
    tree.add("world", "base", 1.0, B, static=False)
    tree.add("/base", "cam", 0.0, S, static=True)
    tree.add("world", "other", 0.0, pose(0.0, [0.0, 0.0, 0.0]), static=True)
    ok, T = tree.lookup("world", "cam", np.array([0.004, 0.99, 5.0]), max_diff_s=0.02, what="f")
    assert ok.tolist() == [True, True, False]
    np.testing.assert_allclose(T[0], A @ S, atol=1e-12)
    np.testing.assert_allclose(T[1], B @ S, atol=1e-12)
    ok, T = tree.lookup("cam", "world", np.array([1.0]), max_diff_s=0.02, what="f")
    np.testing.assert_allclose(T[0], np.linalg.inv(B @ S), atol=1e-12)
    ok, T = tree.lookup("cam", "other", np.array([0.0]), max_diff_s=0.02, what="f")  # across the root
    np.testing.assert_allclose(T[0], np.linalg.inv(A @ S), atol=1e-12)
    assert (
        tree.root("cam") == "world" and tree.is_static_path("base", "cam") and not tree.is_static_path("world", "cam")
    )
    with pytest.raises(DatasetError, match="field 'f'.*'nowhere'"):
        tree.lookup("world", "nowhere", np.zeros(1), max_diff_s=1.0, what="f")
