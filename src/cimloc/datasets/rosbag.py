"""ROS 1 and ROS 2 bags as a dataset layout, read with the pure-Python ``rosbags`` library.

A bag is a ROS 1 ``.bag`` file, a rosbag2 folder (``metadata.yaml`` beside sqlite3 or
MCAP storage) or a single ``.db3`` / ``.mcap`` file.  It gives a :class:`RosbagSequence`:

- depth: a ``sensor_msgs/Image`` topic, ``16UC1`` (or ``mono16``) in millimetres or
  ``32FC1`` in metres (REP 118); NaN, infinite and non-positive depths are "no return".
  A frame's time is its header stamp (the bag's receive time where the stamp is unset).
- intrinsics: the first ``sensor_msgs/CameraInfo`` of a topic (``K``, width, height); the
  image is taken as rectified (a non-zero distortion is reported with a warning, not applied).
- ground truth: a ``geometry_msgs/PoseStamped`` (or ``PoseWithCovarianceStamped``) topic
  giving the depth camera's optical frame (x right, y down, z forward) in the world, or the
  transform tree of ``/tf`` + ``/tf_static`` between a parent and a child frame (default:
  the top of the tree and the depth image's ``frame_id``).  Depth frames without ground
  truth within ``max_diff_s`` are dropped, as in the TUM layout.
- odometry (optional): a ``nav_msgs/Odometry`` topic; its child frame is carried to the
  camera frame through the static transforms of the tree, and the camera's odometry pose at
  each frame is :attr:`RosbagSequence.odometry` (the control input of the motion model).

A topic left unnamed is found by its message type: a single topic of the type is taken, and
several give an error listing them.  Depth frames are read on access, a chunk at a time.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cimloc.datasets.errors import DatasetError
from cimloc.datasets.sequence import Sequence
from cimloc.datasets.tf_tree import TfTree, nearest_samples
from cimloc.datasets.trajectories import associate_timestamps
from cimloc.geometry import GeometryError, PinholeCamera, pose_from_quat_trans

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped")
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TF_TOPICS = ("/tf", "/tf_static")
#: Depth encodings: (sample dtype, units per metre).  16-bit depth is in millimetres (REP 118).
DEPTH_ENCODINGS = {"16UC1": ("u2", 1000.0), "mono16": ("u2", 1000.0), "32FC1": ("f4", 1.0)}
BAG_SUFFIXES = (".bag", ".db3", ".mcap")


def is_rosbag(path: str | os.PathLike) -> bool:
    """Whether ``path`` looks like a bag: a ``.bag``/``.db3``/``.mcap`` file or a folder with ``metadata.yaml``."""
    path = Path(path)
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.suffix in BAG_SUFFIXES


@contextlib.contextmanager
def _reader(path: Path) -> Iterator:
    """An open ``AnyReader`` on ``path``; every failure of the bag itself becomes a :class:`DatasetError`."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    if not path.exists():
        raise DatasetError("bag not found; expected a .bag file, a rosbag2 folder or a .db3/.mcap file", path=path)
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise DatasetError("not a rosbag2 folder: no metadata.yaml", path=path)
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except DatasetError:
        raise
    except Exception as exc:  # rosbags raises its own, struct, OS and decoding errors on a damaged bag
        raise DatasetError(f"cannot read the bag ({type(exc).__name__}: {_one_line(exc)})", path=path) from None
    try:
        yield reader
    except (DatasetError, GeometryError):
        raise
    except (AnyReaderError, Exception) as exc:
        raise DatasetError(f"cannot read the bag ({type(exc).__name__}: {_one_line(exc)})", path=path) from None
    finally:
        with contextlib.suppress(Exception):
            reader.close()


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or "no message"


def _stamp_s(header, t_bag_ns: int) -> float:
    s = header.stamp.sec + 1e-9 * header.stamp.nanosec
    return float(s) if s > 0 else 1e-9 * t_bag_ns


def _pose(p) -> np.ndarray:
    q = (p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z)
    return pose_from_quat_trans(np.array(q) / np.linalg.norm(q), (p.position.x, p.position.y, p.position.z))


def _transform(tr) -> np.ndarray:
    r, t = tr.rotation, tr.translation
    q = np.array((r.w, r.x, r.y, r.z))
    return pose_from_quat_trans(q / np.linalg.norm(q), (t.x, t.y, t.z))


def _pick_topic(reader, path: Path, types: tuple[str, ...], name: str | None, flag: str, required: bool) -> str | None:
    """The topic named ``name`` (checked to be of one of ``types``), or the single topic of those types."""
    topics = {t: info.msgtype for t, info in reader.topics.items()}
    if name is not None:
        if name not in topics:
            raise DatasetError(f"no topic {name!r} in the bag; it holds {sorted(topics)}", path=path, field=flag)
        if topics[name] not in types:
            raise DatasetError(
                f"topic {name!r} holds {topics[name]}; expected {' or '.join(types)}", path=path, field=flag
            )
        return name
    found = sorted(t for t, m in topics.items() if m in types and t not in TF_TOPICS)
    if len(found) == 1:
        return found[0]
    if len(found) > 1:
        raise DatasetError(f"several {types[0]} topics {found}; choose one with {flag}", path=path, field=flag)
    if required:
        raise DatasetError(
            f"no {' or '.join(types)} topic in the bag; it holds {sorted(topics)}", path=path, field=flag
        )
    return None


def _messages(reader, topic: str, start: int | None = None, stop: int | None = None):
    conns = [c for c in reader.connections if c.topic == topic]
    for conn, t_ns, raw in reader.messages(connections=conns, start=start, stop=stop):
        yield t_ns, reader.deserialize(raw, conn.msgtype)


def decode_depth(msg, path: Path, topic: str) -> np.ndarray:
    """Depth in metres (float32 ``(H, W)``, 0 = no return) of a ``sensor_msgs/Image``."""
    enc = DEPTH_ENCODINGS.get(msg.encoding)
    if enc is None:
        raise DatasetError(
            f"image encoding {msg.encoding!r} on {topic}; expected a depth encoding {sorted(DEPTH_ENCODINGS)}",
            path=path,
            field="encoding",
        )
    kind, units_per_m = enc
    dtype = np.dtype(kind).newbyteorder(">" if msg.is_bigendian else "<")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < w * dtype.itemsize or data.size < step * h:
        raise DatasetError(
            f"{data.size} bytes for a {w}x{h} {msg.encoding} image with rows of {step} bytes on {topic}",
            path=path,
            field="data",
        )
    rows = data[: step * h].reshape(h, step)[:, : w * dtype.itemsize]
    raw = np.ascontiguousarray(rows).view(dtype).reshape(h, w)
    if kind == "u2":
        return (raw.astype(np.float32) / np.float32(units_per_m)).astype(np.float32)
    d = raw.astype(np.float32)
    return np.where(np.isfinite(d) & (d > 0), d, np.float32(0.0)).astype(np.float32)


@dataclass(frozen=True)
class BagTopics:
    """The topics and frames a :class:`RosbagSequence` was read from."""

    depth: str
    camera_info: str
    ground_truth: str  # a pose topic, or "/tf:PARENT->CHILD"
    odometry: str | None
    encoding: str
    frame_id: str


class RosbagSequence(Sequence):
    """The depth frames of a bag (see the module docstring), read a chunk at a time on access.

    Attributes
    ----------
    path : Path
    topics : BagTopics
    odometry : numpy.ndarray (F, 4, 4) or None
        The camera's odometry pose at each frame (its increments are the motion model's
        control input ``u_t``), when an odometry topic was read.
    """

    def __init__(self, path, camera, timestamps, poses, bag_times_ns, ordinals, topics, odometry=None, chunk=16):
        super().__init__(camera, timestamps, poses)
        self.path = Path(path)
        self.topics = topics
        self._t_ns = np.asarray(bag_times_ns, dtype=np.int64)
        self._ordinal = np.asarray(ordinals, dtype=np.int64)
        self.odometry = None if odometry is None else np.asarray(odometry, dtype=np.float64)
        self.chunk = int(chunk)
        self._cache: dict[int, np.ndarray] = {}

    def _load_depth(self, i: int) -> np.ndarray:
        if i not in self._cache:
            self._cache = self._read_chunk(i, min(i + self.chunk, len(self)))
        return self._cache[i]

    def _read_chunk(self, lo: int, hi: int) -> dict[int, np.ndarray]:
        want = {(int(self._t_ns[k]), int(self._ordinal[k])): k for k in range(lo, hi)}
        out: dict[int, np.ndarray] = {}
        seen: dict[int, int] = {}
        with _reader(self.path) as reader:
            for t_ns, msg in _messages(reader, self.topics.depth, int(self._t_ns[lo]), int(self._t_ns[hi - 1]) + 1):
                n = seen.get(t_ns, 0)
                seen[t_ns] = n + 1
                k = want.get((t_ns, n))
                if k is not None:
                    d = decode_depth(msg, self.path, self.topics.depth)
                    if d.shape != self.camera.shape:
                        raise DatasetError(
                            f"depth image {k} of {d.shape[1]}x{d.shape[0]} px on {self.topics.depth}; expected the "
                            f"camera's {self.camera.width}x{self.camera.height}",
                            path=self.path,
                            field="width",
                        )
                    out[k] = d
        if len(out) != hi - lo:
            raise DatasetError(f"depth frames {lo}-{hi - 1} changed since the bag was opened", path=self.path)
        return out


def _camera(reader, path: Path, topic: str, flag: str) -> tuple[PinholeCamera, str]:
    for _, msg in _messages(reader, topic):
        K = np.asarray(getattr(msg, "k", getattr(msg, "K", None)), dtype=np.float64).reshape(-1)
        D = np.asarray(getattr(msg, "d", getattr(msg, "D", ())), dtype=np.float64).reshape(-1)
        if K.size != 9 or not np.isfinite(K).all() or not (K[0] > 0 and K[4] > 0):
            raise DatasetError(f"camera matrix K = {K.tolist()} on {topic}; expected fx, fy > 0", path=path, field="K")
        if np.any(D != 0):
            warnings.warn(f"{path}: {topic} has distortion {D.tolist()}; cimloc's camera is a pinhole", stacklevel=3)
        try:
            return PinholeCamera(K[0], K[4], K[2], K[5], int(msg.width), int(msg.height)), msg.header.frame_id
        except GeometryError as exc:
            raise DatasetError(f"{topic}: {exc}", path=path, field="width") from None
    raise DatasetError(f"no CameraInfo message on {topic}", path=path, field=flag)


def _tf_tree(reader) -> TfTree | None:
    tree = TfTree()
    topics = [t for t in TF_TOPICS if t in reader.topics and reader.topics[t].msgtype == TF_MESSAGE]
    if not topics:
        return None
    for topic in topics:
        for t_ns, msg in _messages(reader, topic):
            for tr in msg.transforms:
                tree.add(
                    tr.header.frame_id,
                    tr.child_frame_id,
                    _stamp_s(tr.header, t_ns),
                    _transform(tr.transform),
                    topic == "/tf_static",
                )
    return tree


def open_rosbag(
    path: str | os.PathLike,
    *,
    depth_topic: str | None = None,
    camera_info_topic: str | None = None,
    pose_topic: str | None = None,
    odometry_topic: str | None = None,
    tf_frames: tuple[str, str] | None = None,
    max_diff_s: float = 0.02,
    camera: PinholeCamera | None = None,
) -> RosbagSequence:
    """Open a bag as a depth sequence with ground truth (topics and frames as in the module docstring).

    ``tf_frames=(parent, child)`` takes the ground truth from ``/tf`` instead of a pose
    topic; ``camera`` overrides the CameraInfo intrinsics.  Everything is checked here (topics,
    encodings, image sizes, the intrinsics, the transforms), before any frame is used.
    """
    path = Path(path)
    if pose_topic is not None and tf_frames is not None:
        raise DatasetError("give a pose topic or tf frames for the ground truth, not both", field="--tf-frames")
    with _reader(path) as reader:
        if not reader.topics or reader.message_count == 0:
            raise DatasetError("the bag holds no messages", path=path)
        depth_topic = _pick_topic(reader, path, (IMAGE,), depth_topic, "--depth-topic", True)
        stamps, t_ns, ordinals, shapes, enc, frame_id = [], [], [], set(), None, ""
        seen: dict[int, int] = {}
        for t, msg in _messages(reader, depth_topic):
            if msg.encoding not in DEPTH_ENCODINGS or (enc is not None and msg.encoding != enc):
                expected = sorted(DEPTH_ENCODINGS) if enc is None else [enc]
                raise DatasetError(
                    f"image encoding {msg.encoding!r} on {depth_topic}; expected {expected}",
                    path=path,
                    field="encoding",
                )
            enc, frame_id = msg.encoding, frame_id or msg.header.frame_id
            shapes.add((int(msg.height), int(msg.width)))
            stamps.append(_stamp_s(msg.header, t))
            t_ns.append(t)
            ordinals.append(seen.get(t, 0))
            seen[t] = ordinals[-1] + 1
        if not stamps:
            raise DatasetError(f"no messages on the depth topic {depth_topic}", path=path, field="--depth-topic")
        if camera is None:
            if camera_info_topic is None:
                sibling = depth_topic.rsplit("/", 1)[0] + "/camera_info"
                if reader.topics.get(sibling) is not None and reader.topics[sibling].msgtype == CAMERA_INFO:
                    camera_info_topic = sibling
            camera_info_topic = _pick_topic(
                reader, path, (CAMERA_INFO,), camera_info_topic, "--camera-info-topic", True
            )
            camera, info_frame = _camera(reader, path, camera_info_topic, "--camera-info-topic")
            frame_id = frame_id or info_frame
        if shapes != {camera.shape}:
            raise DatasetError(
                f"depth images of {sorted(shapes)} (height, width) px on {depth_topic}; expected the "
                f"camera's {camera.shape}",
                path=path,
                field="width",
            )
        camera = PinholeCamera(
            camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height, DEPTH_ENCODINGS[enc][1]
        )
        stamps = np.array(stamps)
        tree = _tf_tree(reader)
        if tf_frames is None:
            pose_topic = _pick_topic(reader, path, POSE_TYPES, pose_topic, "--pose-topic", tree is None)
        if pose_topic is not None:
            t_gt, T_gt = [], []
            for t, msg in _messages(reader, pose_topic):
                t_gt.append(_stamp_s(msg.header, t))
                T_gt.append(_pose(msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose))
            if not t_gt:
                raise DatasetError(f"no messages on the pose topic {pose_topic}", path=path, field="--pose-topic")
            iq, ir = associate_timestamps(
                stamps, t_gt, max_diff_s=max_diff_s, query_name=f"{path}:{depth_topic}", ref_name=f"{path}:{pose_topic}"
            )
            keep, poses, gt_name = iq, np.asarray(T_gt)[ir], pose_topic
        else:
            parent, child = tf_frames or (tree.root(frame_id), frame_id)
            ok, T = tree.lookup(parent, child, stamps, max_diff_s=max_diff_s, what="--tf-frames", path=path)
            if not ok.any():
                raise DatasetError(
                    f"no /tf transform {parent} -> {child} within {max_diff_s} s of any depth frame",
                    path=path,
                    field="--tf-frames",
                )
            keep, poses, gt_name = np.nonzero(ok)[0], T[ok], f"/tf:{parent}->{child}"
        odometry = None
        if odometry_topic is not None:
            keep, poses, odometry = _odometry(
                reader, path, odometry_topic, tree, frame_id, stamps, keep, poses, max_diff_s
            )
    topics = BagTopics(depth_topic, camera_info_topic or "", gt_name, odometry_topic, enc, frame_id)
    return RosbagSequence(
        path, camera, stamps[keep], poses, np.asarray(t_ns)[keep], np.asarray(ordinals)[keep], topics, odometry
    )


def _odometry(reader, path, topic, tree, frame_id, stamps, keep, poses, max_diff_s):
    """Keep the frames with an odometry message within ``max_diff_s``; the camera's odometry pose at each."""
    topic = _pick_topic(reader, path, (ODOMETRY,), topic, "--odometry-topic", True)
    t_od, T_od, child = [], [], ""
    for t, msg in _messages(reader, topic):
        t_od.append(_stamp_s(msg.header, t))
        T_od.append(_pose(msg.pose.pose))
        child = child or msg.child_frame_id.lstrip("/")
    if not t_od:
        raise DatasetError(f"no messages on the odometry topic {topic}", path=path, field="--odometry-topic")
    T_body_cam = np.eye(4)
    if child and frame_id and child != frame_id.lstrip("/"):
        if tree is None or not tree.is_static_path(child, frame_id):
            raise DatasetError(
                f"no static transform from the odometry's child frame {child!r} to the camera frame {frame_id!r} "
                "in /tf_static",
                path=path,
                field="child_frame_id",
            )
        T_body_cam = tree.lookup(child, frame_id, np.zeros(1), max_diff_s=np.inf, what="child_frame_id", path=path)[1][
            0
        ]
    ok, j = nearest_samples(t_od, stamps[keep], max_diff_s)
    if not ok.any():
        raise DatasetError(f"no odometry within {max_diff_s} s of any depth frame", path=path, field="--odometry-topic")
    T_cam = np.asarray(T_od)[j[ok]] @ T_body_cam
    return keep[ok], poses[ok], T_cam


__all__ = [
    "BagTopics",
    "RosbagSequence",
    "open_rosbag",
    "is_rosbag",
    "decode_depth",
    "DEPTH_ENCODINGS",
]
