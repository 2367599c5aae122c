"""``cimloc render``: render depth frames of a scene along a trajectory into a TUM-layout folder.

Examples::

    cimloc render --scene synthetic -o outputs/synthetic
    cimloc render --scene ../shared/data/rgbd-scenes-v2/03_ascii.ply \\
        --trajectory ../shared/data/rgbd-scenes-v2/03.pose --noise kinect -o /tmp/s03
"""

from __future__ import annotations

import time
from pathlib import Path

#: ``--camera`` name -> the :class:`~cimloc.geometry.PinholeCamera` constructor's name.
CAMERAS = {"rgbd-scenes": "rgbd_scenes_v2", "tum": "tum"}


def parse_frames(text: str | None, n: int) -> slice:
    """``START:STOP[:STEP]`` (Python slice syntax, any part optional) or a count ``N`` -> slice."""
    from cimloc.datasets import DatasetError

    if text is None:
        return slice(None)
    try:
        parts = [int(p) if p.strip() else None for p in text.split(":")]
    except ValueError:
        raise DatasetError(f"{text!r}; expected START:STOP[:STEP] or a frame count", field="--frames") from None
    if len(parts) == 1:
        parts = [0, parts[0]]
    if len(parts) > 3 or (len(parts) == 3 and parts[2] is not None and parts[2] < 1):
        raise DatasetError(f"{text!r}; expected START:STOP[:STEP] with STEP >= 1", field="--frames")
    sl = slice(*parts)
    if len(range(n)[sl]) == 0:
        raise DatasetError(f"{text!r} selects no frame of a {n}-frame trajectory", field="--frames")
    return sl


def read_trajectory(path: Path, fps: float = 30.0):
    """Timestamps (F,) and ``T_wc`` (F, 4, 4) from ``.pose`` (RGB-D Scenes v2), ``.log`` (Open3D) or TUM text."""
    from cimloc.datasets import (
        frame_timestamps,
        read_open3d_trajectory_log,
        read_rgbd_scenes_poses,
        read_tum_trajectory,
    )

    if path.suffix == ".pose":
        T = read_rgbd_scenes_poses(path)
        return frame_timestamps(T.shape[0], fps), T
    if path.suffix == ".log":
        T = read_open3d_trajectory_log(path)
        return frame_timestamps(T.shape[0], fps), T
    return read_tum_trajectory(path)


def _noise(kind: str):
    if kind == "none":
        return None
    from cimloc.datasets import kinect_noise

    return kinect_noise


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "render",
        help="render depth frames along a trajectory (TUM layout)",
        description="Render depth frames of a scene along a trajectory and write a TUM-layout "
        "sequence (depth/*.png, depth.txt, groundtruth.txt, intrinsics.json).",
    )
    p.add_argument(
        "--scene",
        default="synthetic",
        help="'synthetic' (the procedural room, ray cast) or a point cloud with normals (.ply/.pcd, surfel splatting)",
    )
    p.add_argument(
        "--trajectory",
        type=Path,
        default=None,
        help="poses: RGB-D Scenes v2 .pose, Open3D .log or TUM .txt (default: the synthetic flight, or "
        "the NN.pose beside an NN*.ply)",
    )
    p.add_argument("--frames", default=None, help="frames to render: START:STOP[:STEP] or a count (default all)")
    p.add_argument("--noise", choices=["none", "kinect"], default="none", help="sensor noise model")
    p.add_argument("--seed", type=int, default=0, help="seed of the synthetic scene and of the noise")
    p.add_argument("--camera", choices=sorted(CAMERAS), default="rgbd-scenes", help="intrinsics (640x480)")
    p.add_argument("--scale", type=float, default=1.0, help="image scale factor (0.5 = 320x240)")
    p.add_argument("-o", "--output", type=Path, required=True, help="output folder (replaced atomically)")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write into a folder holding files cimloc did not write (they are kept; only cimloc's own are replaced)",
    )
    p.set_defaults(func=run)


def build_sequence(args):
    """The lazily rendered sequence (a :class:`~cimloc.datasets.RenderedSequence`) the arguments describe."""
    from cimloc.datasets import (
        DatasetError,
        RenderedSequence,
        SurfelSplatter,
        frame_timestamps,
        procedural_scene,
        read_point_cloud,
    )
    from cimloc.geometry import PinholeCamera

    camera = getattr(PinholeCamera, CAMERAS[args.camera])().scaled(args.scale)
    if args.scene == "synthetic":
        scene = procedural_scene(args.seed, camera=camera)
        if args.trajectory is not None:
            ts, T = read_trajectory(args.trajectory)
        else:
            ts, T = scene.trajectory
        sl = parse_frames(args.frames, T.shape[0])
        from cimloc.datasets import MeshRaycaster

        return RenderedSequence(
            camera, ts[sl], T[sl], MeshRaycaster(scene.mesh, camera).render, noise=_noise(args.noise), seed=args.seed
        )
    cloud_path = Path(args.scene)
    cloud = read_point_cloud(cloud_path)
    if args.trajectory is None:
        from cimloc.datasets import read_scene_pair

        _, T = read_scene_pair(cloud_path)
        ts = frame_timestamps(T.shape[0])
    else:
        ts, T = read_trajectory(args.trajectory)
    if cloud.normals is None:
        raise DatasetError("the cloud has no normals (nx ny nz); surfel rendering needs them", path=cloud_path)
    sl = parse_frames(args.frames, T.shape[0])
    return RenderedSequence(
        camera, ts[sl], T[sl], SurfelSplatter(cloud, camera).render, noise=_noise(args.noise), seed=args.seed
    )


def run(args) -> int:
    from cimloc.datasets import write_tum_sequence
    from cimloc.outdirs import check_output_dir

    t0 = time.perf_counter()
    seq = build_sequence(args)
    check_output_dir(args.output, overwrite=args.overwrite)
    write_tum_sequence(args.output, seq, desc="rendering", overwrite=args.overwrite)
    dt = time.perf_counter() - t0
    print(
        f"wrote {len(seq)} depth frames ({seq.camera.width}x{seq.camera.height}, noise {args.noise}) to "
        f"{args.output} in {dt:.1f} s ({len(seq) / dt:.1f} frames/s)"
    )
    return 0
