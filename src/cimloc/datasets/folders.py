"""The folder layouts' readers -- RGB-D Scenes v2, TUM RGB-D, Open3D/Redwood -- and the TUM writer.

:data:`cimloc.datasets.layouts.LAYOUTS` lists them beside the ROS bag reader
(:mod:`cimloc.datasets.rosbag`) and picks one by a folder's files.

- RGB-D Scenes v2: ``pc/NN.ply``, ``pc/NN.pose``, ``imgs/scene_NN/NNNNN-depth.png``
  (uint16 mm, f = 570.3 px); a loose ``NN*.ply`` + ``NN.pose`` pair is read with
  :func:`read_scene_pair`.
- TUM RGB-D: ``depth.txt`` (``timestamp path``), ``groundtruth.txt``, depth PNGs with
  5000 units/m; frames are associated to ground truth by nearest timestamp.
- Open3D/Redwood: ``depth/*.png`` (1000 units/m), ``trajectory.log``, an intrinsics JSON.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from cimloc.datasets.clouds import read_point_cloud
from cimloc.datasets.depth_png import write_depth_png
from cimloc.datasets.errors import DatasetError
from cimloc.datasets.intrinsics import read_open3d_intrinsics, write_open3d_intrinsics
from cimloc.datasets.pointcloud import PointCloud
from cimloc.datasets.sequence import FileSequence, Sequence
from cimloc.datasets.trajectories import (
    associate_timestamps,
    read_open3d_trajectory_log,
    read_rgbd_scenes_poses,
    read_tum_trajectory,
    write_tum_trajectory,
)
from cimloc.fileio import write_text
from cimloc.geometry import PinholeCamera
from cimloc.outdirs import atomic_dir
from cimloc.progress import progress

#: Frame rate of the Kinect sequences without timestamps (RGB-D Scenes v2, Redwood), Hz.
KINECT_FPS = 30.0
INTRINSICS_FILE = "intrinsics.json"


def frame_timestamps(n: int, fps: float = KINECT_FPS, t0: float = 0.0) -> np.ndarray:
    """Timestamps ``t0 + i / fps`` in seconds for ``n`` frames."""
    return t0 + np.arange(n, dtype=np.float64) / fps


def read_scene_pair(
    ply_path: str | os.PathLike, pose_path: str | os.PathLike | None = None
) -> tuple[PointCloud, np.ndarray]:
    """Read an RGB-D Scenes v2 cloud and its trajectory (``03_ascii.ply`` + ``03.pose``).

    Without ``pose_path``, the ``.pose`` beside the cloud with the same leading scene
    number is used.
    """
    ply_path = Path(ply_path)
    if pose_path is None:
        m = re.match(r"(\d+)", ply_path.stem)
        if not m:
            raise DatasetError(
                "cannot infer the .pose file: the cloud's name does not start with a scene number", path=ply_path
            )
        pose_path = ply_path.with_name(f"{m.group(1)}.pose")
    return read_point_cloud(ply_path), read_rgbd_scenes_poses(pose_path)


def _depth_images(folder: Path, pattern: str, expected: str, n_poses: int, pose_file: str) -> list[Path]:
    """The sorted depth PNGs in ``folder``, checked to be one per pose of ``pose_file``."""
    if not folder.is_dir():
        raise DatasetError(f"folder not found; expected {expected}", path=folder)
    depth = sorted(folder.glob(pattern))
    if len(depth) != n_poses:
        raise DatasetError(
            f"{len(depth)} depth images but {n_poses} poses in {pose_file}; expected one pose per frame", path=folder
        )
    return depth


def open_rgbd_scenes(root: str | os.PathLike, scene: int | str, camera: PinholeCamera | None = None) -> FileSequence:
    """Open scene ``scene`` of an RGB-D Scenes v2 tree (``root/pc``, ``root/imgs``)."""
    root = Path(root)
    nn = f"{int(scene):02d}"
    poses = read_rgbd_scenes_poses(root / "pc" / f"{nn}.pose")
    img_dir = root / "imgs" / f"scene_{nn}"
    depth = _depth_images(img_dir, "*-depth.png", "the scene's depth images", poses.shape[0], f"pc/{nn}.pose")
    return FileSequence(camera or PinholeCamera.rgbd_scenes_v2(), frame_timestamps(len(depth)), poses, depth)


def _read_depth_list(path: Path) -> tuple[np.ndarray, list[str]]:
    if not path.is_file():
        raise DatasetError("file not found; expected TUM 'timestamp filename' lines", path=path)
    ts, names = [], []
    for i, ln in enumerate(path.read_text().splitlines(), start=1):
        s = ln.strip()
        if not s or s.startswith("#"):
            continue
        tok = s.split()
        if len(tok) != 2:
            raise DatasetError(f"{len(tok)} columns; expected 2 ('timestamp filename')", path=path, line=i)
        try:
            t = float(tok[0])
        except ValueError:
            raise DatasetError(f"timestamp {tok[0]!r} is not a number", path=path, line=i) from None
        if not np.isfinite(t):
            raise DatasetError(f"non-finite timestamp {tok[0]!r}", path=path, line=i)
        ts.append(t)
        names.append(tok[1])
    if not ts:
        raise DatasetError("no data lines; expected 'timestamp filename'", path=path)
    return np.array(ts), names


def open_tum(root: str | os.PathLike, camera: PinholeCamera | None = None, max_diff_s: float = 0.02) -> FileSequence:
    """Open a TUM RGB-D folder; depth frames without ground truth within ``max_diff_s`` are dropped.

    The camera is read from ``intrinsics.json`` (written by :func:`write_tum_sequence`) when
    present, else TUM's default (fr1-3 ROS default intrinsics, 5000 units/m).
    """
    root = Path(root)
    t_depth, names = _read_depth_list(root / "depth.txt")
    t_gt, poses = read_tum_trajectory(root / "groundtruth.txt")
    iq, ir = associate_timestamps(
        t_depth, t_gt, max_diff_s=max_diff_s, query_name=str(root / "depth.txt"), ref_name=str(root / "groundtruth.txt")
    )
    if camera is None:
        cam_file = root / INTRINSICS_FILE
        camera = read_open3d_intrinsics(cam_file, 5000.0) if cam_file.is_file() else PinholeCamera.tum()
    return FileSequence(camera, t_depth[iq], poses[ir], [root / names[i] for i in iq])


def _find_intrinsics(root: Path) -> Path | None:
    for name in ("camera_intrinsic.json", INTRINSICS_FILE, "intrinsic.json"):
        if (root / name).is_file():
            return root / name
    found = [p for p in sorted(root.glob("*.json")) if "intrinsic_matrix" in p.read_text(errors="replace")]
    return found[0] if found else None


def open_open3d(
    root: str | os.PathLike, camera: PinholeCamera | None = None, depth_scale: float = 1000.0, fps: float = KINECT_FPS
) -> FileSequence:
    """Open an Open3D/Redwood folder: ``depth/*.png``, ``trajectory.log``, intrinsics JSON."""
    root = Path(root)
    poses = read_open3d_trajectory_log(root / "trajectory.log")
    depth_dir = root / "depth"
    depth = _depth_images(depth_dir, "*.png", "depth/*.png", poses.shape[0], "trajectory.log")
    if camera is None:
        cam_file = _find_intrinsics(root)
        if cam_file is None:
            raise DatasetError("no intrinsics JSON (Open3D PinholeCameraIntrinsic) in the folder", path=root)
        camera = read_open3d_intrinsics(cam_file, depth_scale)
    return FileSequence(camera, frame_timestamps(len(depth), fps), poses, depth)


def write_tum_sequence(
    root: str | os.PathLike,
    sequence: Sequence,
    *,
    depth_scale: float = 5000.0,
    desc: str = "writing frames",
    overwrite: bool = False,
) -> Path:
    """Write ``sequence`` as a TUM RGB-D folder, built aside and moved into place at the end.

    Writes ``depth/<timestamp>.png`` (16-bit, ``depth_scale`` units per metre, 5000 by TUM's
    convention), ``depth.txt``, ``groundtruth.txt`` (``evo_traj tum`` reads it) and
    ``intrinsics.json`` (Open3D format, the camera with ``depth_scale``).  ``overwrite`` as in
    :func:`cimloc.outdirs.atomic_dir`.
    """
    root = Path(root)
    with atomic_dir(root, overwrite=overwrite) as tmp:
        (tmp / "depth").mkdir()
        lines = ["# depth maps", "# written by cimloc", "# timestamp filename"]
        for i in progress(range(len(sequence)), desc=desc, total=len(sequence)):
            fr = sequence[i]
            name = f"depth/{fr.timestamp:.6f}.png"
            write_depth_png(tmp / name, fr.depth_m, depth_scale)
            lines.append(f"{fr.timestamp:.6f} {name}")
        write_text(tmp / "depth.txt", "\n".join(lines) + "\n")
        write_tum_trajectory(tmp / "groundtruth.txt", sequence.timestamps, sequence.poses)
        cam = sequence.camera
        write_open3d_intrinsics(
            tmp / INTRINSICS_FILE, PinholeCamera(cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height, depth_scale)
        )
    return root
