"""Map building from a depth sequence: ground-truth-pose fusion with voxel downsampling, in the scene's own frame.

:func:`fuse_frames` gives the fused cloud in the dataset's world frame; :func:`fuse_map_cloud`
also estimates the scene's frame (:mod:`cimloc.datasets.scene_frame`: gravity and the
dominant vertical planes) from that cloud and the trajectory, and voxelizes the fused points
in that frame, so the cloud a map is fitted on does not depend on how the world is rotated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cimloc.datasets.errors import DatasetError
from cimloc.datasets.pointcloud import PointCloud, voxel_downsample
from cimloc.datasets.scene_frame import SceneFrame, estimate_scene_frame
from cimloc.datasets.sequence import Sequence
from cimloc.geometry import backproject, select_pixels, transform_points
from cimloc.progress import progress

#: Voxel edge (m) of a fused map cloud by default: ``cimloc map``'s ``--voxel-m``.
MAP_VOXEL_M = 0.02


def fuse_frames(
    sequence: Sequence,
    *,
    voxel_m: float = MAP_VOXEL_M,
    stride: int = 4,
    frame_step: int = 1,
    max_frames: int | None = None,
) -> PointCloud:
    """Fuse depth frames into one world-frame cloud using their ground-truth poses.

    Each used frame contributes its valid pixels on a ``stride`` grid, back-projected
    (eq. 5a) and moved to the world frame (eq. 5b); the union is averaged per voxel of
    ``voxel_m`` metres.

    Parameters
    ----------
    sequence : Sequence
    voxel_m : float
        Voxel side in metres.
    stride : int
        Pixel grid step within a frame.
    frame_step : int
        Use every ``frame_step``-th frame.
    max_frames : int, optional
        Use at most this many frames (evenly spread over the sequence).

    Returns
    -------
    PointCloud
        Voxel centroids, without normals.
    """
    idx = _frames_used(sequence, frame_step, max_frames)
    return voxel_downsample(_fused_points(sequence, idx, stride), voxel_m)


def _frames_used(sequence: Sequence, frame_step: int, max_frames: int | None) -> np.ndarray:
    idx = np.arange(0, len(sequence), max(int(frame_step), 1))
    if max_frames is not None:
        if max_frames < 1:
            raise DatasetError(f"max_frames = {max_frames!r}; expected a positive integer", field="max_frames")
        if idx.size > max_frames:
            idx = idx[np.linspace(0, idx.size - 1, int(max_frames)).round().astype(int)]
    return idx


def _fused_points(sequence: Sequence, idx: np.ndarray, stride: int) -> np.ndarray:
    """The world points ``(P, 3)`` of frames ``idx``: valid pixels on a ``stride`` grid (eq. 5a, 5b)."""
    chunks = []
    for i in progress(idx, desc="fusing frames", total=idx.size):
        fr = sequence[int(i)]
        v, u = select_pixels(fr.depth_m, mode="stride", stride=stride)
        if v.size:
            chunks.append(transform_points(fr.T_wc, backproject(fr.depth_m, sequence.camera, v, u)))
    if not chunks:
        raise DatasetError(f"no valid depth pixel in the {idx.size} frames used; cannot fuse a map", field="depth")
    return np.concatenate(chunks).astype(np.float64)


#: Fused points (at most) from which the scene's frame is estimated.
FRAME_POINTS = 200_000


@dataclass(frozen=True)
class MapCloud:
    """A fused cloud in the scene's own frame: ``points (P, 3)`` in the map frame and the ``frame``."""

    points: np.ndarray
    frame: SceneFrame

    def __len__(self) -> int:
        return self.points.shape[0]


def fuse_map_cloud(
    sequence: Sequence,
    *,
    voxel_m: float = MAP_VOXEL_M,
    stride: int = 4,
    frame_step: int = 1,
    max_frames: int | None = None,
    gravity=None,
) -> MapCloud:
    """Fuse depth frames as :func:`fuse_frames` and move the cloud into the scene's own frame.

    The frame is estimated from at most :data:`FRAME_POINTS` of the fused points (evenly
    strided by index, not by a world-aligned voxel grid, so that the estimate turns with the
    world) and the fused frames' poses (:func:`~cimloc.datasets.scene_frame.estimate_scene_frame`;
    ``gravity``, a world direction, overrides its gravity), with the origin at the centroid
    of all fused points; the fused points are then moved into that frame and voxelized there.
    """
    idx = _frames_used(sequence, frame_step, max_frames)
    return map_cloud(_fused_points(sequence, idx, stride), sequence.poses[idx], voxel_m=voxel_m, gravity=gravity)


def map_cloud(points, poses, *, voxel_m: float | None = MAP_VOXEL_M, gravity=None) -> MapCloud:
    """World points ``(P, 3)`` fused from the frames of ``poses`` moved into the scene's own frame.

    The frame is estimated from at most :data:`FRAME_POINTS` of the points (evenly strided
    by index, not by a world-aligned voxel grid, so that the estimate turns with the world)
    and the camera ``poses`` (:func:`~cimloc.datasets.scene_frame.estimate_scene_frame`;
    ``gravity``, a world direction, overrides its gravity), with the origin at the centroid
    of the points; the points are then moved into that frame and voxelized there (``voxel_m``
    ``None``: points voxelized already, in the world frame, are only moved).
    """
    raw = np.asarray(points, dtype=np.float64)
    sample = raw[np.linspace(0, raw.shape[0] - 1, min(raw.shape[0], FRAME_POINTS)).round().astype(np.int64)]
    frame = estimate_scene_frame(sample, poses, gravity=gravity, origin=raw.mean(axis=0))
    R, t = frame.T_map_world[:3, :3], frame.T_map_world[:3, 3]
    moved = raw @ R.T + t
    return MapCloud(moved if voxel_m is None else voxel_downsample(moved, voxel_m).points, frame)
