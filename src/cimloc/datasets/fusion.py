"""Map building from a depth sequence: ground-truth-pose fusion with voxel downsampling."""

from __future__ import annotations

import numpy as np

from cimloc.datasets.errors import DatasetError
from cimloc.datasets.pointcloud import PointCloud, voxel_downsample
from cimloc.datasets.sequence import Sequence
from cimloc.geometry import backproject, select_pixels, transform_points
from cimloc.progress import progress


def fuse_frames(
    sequence: Sequence, *, voxel_m: float = 0.02, stride: int = 4, frame_step: int = 1, max_frames: int | None = None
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
    idx = np.arange(0, len(sequence), max(int(frame_step), 1))
    if max_frames is not None:
        if max_frames < 1:
            raise DatasetError(f"max_frames = {max_frames!r}; expected a positive integer", field="max_frames")
        if idx.size > max_frames:
            idx = idx[np.linspace(0, idx.size - 1, int(max_frames)).round().astype(int)]
    chunks = []
    for i in progress(idx, desc="fusing frames", total=idx.size):
        fr = sequence[int(i)]
        v, u = select_pixels(fr.depth_m, mode="stride", stride=stride)
        if v.size:
            chunks.append(transform_points(fr.T_wc, backproject(fr.depth_m, sequence.camera, v, u)))
    if not chunks:
        raise DatasetError(f"no valid depth pixel in the {idx.size} frames used; cannot fuse a map", field="depth")
    return voxel_downsample(np.concatenate(chunks).astype(np.float64), voxel_m)
