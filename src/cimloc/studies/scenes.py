"""The scenes a sweep runs on: the procedural default, scene 03 of RGB-D Scenes v2, or any dataset.

A scene spec is a string:

- ``synthetic`` or ``synthetic:SEED`` -- the procedural room (:func:`cimloc.datasets.procedural_scene`),
  depth ray cast from its mesh along its flight;
- ``scene03`` (or ``sceneNN``) -- ``../shared/data/rgbd-scenes-v2/NN_ascii.ply`` with its real
  trajectory ``NN.pose``, depth splatted from the reconstructed cloud;
- a ``.ply`` path (with the ``.pose`` beside it), rendered the same way;
- a dataset folder (RGB-D Scenes v2 / TUM / Open3D layout): its own depth frames, the map
  cloud fused from them with their ground-truth poses.

Rendered depth gets Kinect-like noise (:func:`cimloc.datasets.kinect_noise`) seeded by the
sweep's base seed, so every cell of a sweep sees the same sensor data.  Scenes are cached
per process (each Dask worker loads a scene once for all its cells).

Where the map's points come from (``map_source``, :data:`MAP_SOURCES`), for rendered scenes:

- ``"fused-frames"`` (the default) -- as ``cimloc map`` makes a map: a mapping pass renders
  depth along the trajectory with its own, independent sensor noise (seed
  ``noise_seed + MAP_NOISE_SEED_OFFSET``), back-projects it with the poses and fuses it
  (:func:`cimloc.datasets.fuse_frames`).  The map never sees the surface the localization
  frames are rendered from, only noisy depth of it;
- ``"cloud"`` -- the old behaviour, the inverse crime: the map is fitted on the very points
  (the reconstructed cloud, or the procedural mesh's samples) the depth is rendered from.

A dataset folder's map is always fused from its own frames (``"fused-frames"``).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cimloc.studies.errors import StudyError

#: Where a rendered scene's map points come from (see the module docstring); the first is the default.
MAP_SOURCES = ("fused-frames", "cloud")
#: Offset of the mapping pass's sensor-noise seed from the localization frames' (independent noise).
MAP_NOISE_SEED_OFFSET = 1_000_003
#: Frames of the mapping pass (evenly spread over the trajectory) and its pixel grid step (its voxel
#: side is a fused map cloud's, :data:`cimloc.datasets.fusion.MAP_VOXEL_M`).
MAP_FRAMES, MAP_PIXEL_STRIDE = 120, 4

#: Where this process reads a scene's files instead of its spec's path: copies shipped to a
#: Dask worker that does not share the client's files (:mod:`cimloc.studies.shipping`).
LOCAL_COPIES: dict[str, Path] = {}


@dataclass
class SceneData:
    """What a localization cell needs from a scene.

    Attributes
    ----------
    name : str
    sequence : cimloc.datasets.Sequence
        Depth frames with ground-truth poses (camera of reduced resolution where rendered).
    map_points : (P, 3) float64 array, metres
        The cloud the map is fitted to.
    bounds : (2, 3) array, metres
    gravity_world : (3,) tuple
        Gravity direction in the map frame (for the global mode's IMU prior), estimated
        from the map cloud and the trajectory (:func:`scene_gravity`).
    odometry : bool
        Whether the filter gets noisy odometry ``u_t`` (eq. 4a's control input, simulated
        from the ground-truth increments): on for the procedural drone flight (up to about
        1 m/s, faster than a random walk follows, as in the localize layer's procedural
        tests), off for the recorded hand-held trajectories.
    map_source : str
        How ``map_points`` were made: ``"fused-frames"`` or ``"cloud"`` (:data:`MAP_SOURCES`).
    """

    name: str
    sequence: object
    map_points: np.ndarray
    bounds: np.ndarray
    gravity_world: tuple
    odometry: bool = False
    map_source: str = "fused-frames"


def check_map_source(map_source: str, field: str = "map_source") -> str:
    """``map_source`` if it is one of :data:`MAP_SOURCES`, else a :class:`StudyError` naming ``field``."""
    if map_source not in MAP_SOURCES:
        raise StudyError(f"map source {map_source!r}; expected one of {list(MAP_SOURCES)}", field=field)
    return map_source


def mapping_pass_points(sequence, noise_seed: int = 0) -> np.ndarray:
    """The map points of a mapping pass: ``sequence``'s frames fused with their poses, ``(P, 3)`` metres.

    At most :data:`MAP_FRAMES` frames, evenly spread; ``sequence`` is rendered with the
    mapping pass's own noise seed by the callers.
    """
    from cimloc.datasets.fusion import MAP_VOXEL_M, fuse_frames

    cloud = fuse_frames(sequence, voxel_m=MAP_VOXEL_M, stride=MAP_PIXEL_STRIDE, max_frames=MAP_FRAMES)
    return np.asarray(cloud.points, dtype=np.float64)


def scene_gravity(points: np.ndarray, poses: np.ndarray, normals: np.ndarray | None = None) -> tuple:
    """Gravity of a scene from its cloud's planes and its cameras (:mod:`cimloc.datasets.scene_frame`)."""
    from cimloc.datasets.scene_frame import estimate_scene_frame

    g = estimate_scene_frame(points, poses, normals=normals).gravity_world
    return tuple(float(v) for v in g)


def _bounds(points: np.ndarray) -> np.ndarray:
    return np.stack([points.min(axis=0), points.max(axis=0)])


def _noise(kind: str):
    if kind == "none":
        return None
    if kind == "kinect":
        from cimloc.datasets import kinect_noise

        return kinect_noise
    raise StudyError(f"depth noise {kind!r}; expected 'kinect' or 'none'", field="noise")


@functools.lru_cache(maxsize=4)
def load_scene(
    spec: str,
    frames: int,
    image_scale: float = 0.25,
    noise: str = "kinect",
    noise_seed: int = 0,
    map_source: str = MAP_SOURCES[0],
) -> SceneData:
    """Resolve a scene spec (see the module docstring) to its first ``frames`` frames, map from ``map_source``."""
    from cimloc import datasets as ds
    from cimloc.geometry import PinholeCamera

    check_map_source(map_source)
    frames = int(frames)
    if frames < 1:
        raise StudyError(f"{frames} frames; expected at least 1", field="frames")
    sl = slice(0, frames)
    m = re.fullmatch(r"synthetic(?::(\d+))?", spec)
    if m:
        scene = ds.procedural_scene(
            int(m.group(1) or 0), n_frames=max(frames, 2), camera=PinholeCamera.rgbd_scenes_v2().scaled(image_scale)
        )
        seq = scene.sequence(sl, noise=_noise(noise), seed=noise_seed)
        if map_source == "cloud":
            pts = np.asarray(scene.cloud.points, dtype=np.float64)
        else:
            mapping = scene.sequence(sl, noise=_noise(noise), seed=noise_seed + MAP_NOISE_SEED_OFFSET)
            pts = mapping_pass_points(mapping)
        gravity = scene_gravity(np.asarray(scene.cloud.points, dtype=np.float64), scene.poses, scene.cloud.normals)
        bounds = np.asarray(scene.bounds, dtype=np.float64)
        return SceneData(spec, seq, pts, bounds, gravity, odometry=True, map_source=map_source)
    m = re.fullmatch(r"scene(\d\d)", spec)
    if m:
        ply = LOCAL_COPIES.get(spec)
        if ply is None:
            ply = rgbd_scenes_cloud(m.group(1))
        elif not ply.is_file():
            raise StudyError("scene cloud not found", path=ply, field="scenes")
        return cloud_scene(ply, frames, image_scale, noise, noise_seed, name=spec, map_source=map_source)
    p = LOCAL_COPIES.get(spec) or Path(spec)
    if p.suffix.lower() == ".ply" and p.is_file():
        return cloud_scene(p, frames, image_scale, noise, noise_seed, name=spec, map_source=map_source)
    if p.is_dir():
        seq = ds.open_sequence(p)
        cloud = ds.fuse_frames(seq, voxel_m=0.02)
        pts = np.asarray(cloud.points, dtype=np.float64)
        return SceneData(spec, _Prefix(seq, frames), pts, _bounds(pts), scene_gravity(pts, seq.poses))
    raise StudyError(
        f"scene {spec!r} is neither 'synthetic[:SEED]', 'sceneNN', a .ply file nor a dataset folder", field="scenes"
    )


def rgbd_scenes_cloud(scene: str | int, data_dir: str | Path | None = None) -> Path:
    """``NN_ascii.ply`` of RGB-D Scenes v2 scene ``scene`` in ``data_dir`` (default: the shared data's)."""
    from cimloc.paths import shared_data_dir

    d = Path(data_dir) if data_dir is not None else shared_data_dir() / "rgbd-scenes-v2"
    ply = d / f"{int(scene):02d}_ascii.ply"
    if not ply.is_file():
        raise StudyError("scene cloud not found", path=ply, field="scenes")
    return ply


def cloud_scene(
    ply: str | Path,
    frames: int | None = None,
    image_scale: float = 0.25,
    noise: str = "kinect",
    noise_seed: int = 0,
    *,
    name: str | None = None,
    map_source: str = MAP_SOURCES[0],
) -> SceneData:
    """A reconstructed cloud (``NN*.ply`` with its ``NN.pose``) rendered along its trajectory.

    Depth is splatted from the cloud (:class:`cimloc.datasets.SurfelSplatter`) for the
    first ``frames`` poses (all without it) with the RGB-D Scenes v2 Kinect scaled by
    ``image_scale`` (0.25: 160x120), with Kinect-like noise seeded by ``noise_seed``.
    The map points are fused from a mapping pass over the whole trajectory
    (``map_source="fused-frames"``) or are the cloud itself (``"cloud"``, the inverse crime).
    """
    from cimloc import datasets as ds
    from cimloc.geometry import PinholeCamera

    ply = Path(ply)
    cloud, poses = ds.read_scene_pair(ply)
    F = len(poses) if frames is None else min(int(frames), len(poses))
    cam = PinholeCamera.rgbd_scenes_v2().scaled(image_scale)
    splat = ds.SurfelSplatter(cloud, cam)
    seq = ds.RenderedSequence(
        cam, ds.frame_timestamps(F), poses[:F], splat.render, noise=_noise(noise), seed=noise_seed
    )
    check_map_source(map_source)
    if map_source == "cloud":
        pts = np.asarray(cloud.points, dtype=np.float64)
    else:
        mapping = ds.RenderedSequence(
            cam,
            ds.frame_timestamps(len(poses)),
            poses,
            splat.render,
            noise=_noise(noise),
            seed=noise_seed + MAP_NOISE_SEED_OFFSET,
        )
        pts = mapping_pass_points(mapping)
    gravity = scene_gravity(np.asarray(cloud.points, dtype=np.float64), poses)
    return SceneData(name or ply.stem, seq, pts, _bounds(pts), gravity, map_source=map_source)


class _Prefix:
    """The first ``n`` frames of a sequence (same interface)."""

    def __init__(self, seq, n: int):
        self._seq, self._n = seq, min(int(n), len(seq))
        self.camera = seq.camera

    def __len__(self):
        return self._n

    def __getitem__(self, i):
        if not 0 <= i < self._n:
            raise IndexError(i)
        return self._seq[i]

    @property
    def poses(self):
        return self._seq.poses[: self._n]

    @property
    def timestamps(self):
        return self._seq.timestamps[: self._n]
