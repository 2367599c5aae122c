"""cimloc.datasets.fusion and the voxel grid: depth frames fused with their poses into one cloud."""

import numpy as np

from cimloc.datasets import (
    MemorySequence,
    fuse_frames,
    voxel_downsample,
)
from cimloc.geometry import PinholeCamera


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
