"""Eq. 5 in the particle filter's hot loop: back-project N = 3072 pixels and move them by K = 100 poses.

Target: at most 1 ms (median) for back-projection + transform, against plain NumPy (the same
arithmetic with broadcasting and ``np.matmul``).
"""

from __future__ import annotations

import numpy as np

from benchmarks.harness import compare
from cimloc.geometry import PinholeCamera, backproject, pose_from_quat_trans, select_pixels, transform_points


def _inputs(n=3072, k=100, seed=0):
    rng = np.random.default_rng(seed)
    cam = PinholeCamera.rgbd_scenes_v2()
    depth = rng.uniform(0.5, 4.0, size=cam.shape).astype(np.float32)
    v, u = select_pixels(depth, mode="random", n=n, rng=rng)
    T = pose_from_quat_trans(rng.normal(size=(k, 4)), rng.normal(size=(k, 3)))
    return cam, depth, v, u, T


def numpy_backproject_transform(depth, cam, v, u, T):
    """Plain NumPy eq. 5: the baseline."""
    z = depth[v, u]
    p = np.stack([(u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z], axis=1).astype(np.float32)
    R = T[:, :3, :3].astype(np.float32)
    t = T[:, :3, 3].astype(np.float32)
    return np.matmul(p[None], np.swapaxes(R, 1, 2)) + t[:, None, :]


def rows() -> list[dict]:
    cam, depth, v, u, T = _inputs()
    buf = np.empty((T.shape[0], v.size, 3), np.float32)
    ours = transform_points(T, backproject(depth, cam, v, u), out=buf)
    assert np.allclose(ours, numpy_backproject_transform(depth, cam, v, u, T), atol=1e-4)
    out = [
        compare(
            "eq5 backproject+transform N=3072 K=100",
            lambda: transform_points(T, backproject(depth, cam, v, u), out=buf),
            "numpy broadcast matmul",
            lambda: numpy_backproject_transform(depth, cam, v, u, T),
            repeats=200,
            warmup=5,
            N=3072,
            K=100,
            target="ours_s <= 1 ms",
        ),
        compare(
            "eq5b transform only N=3072 K=100 (fresh output)",
            lambda: transform_points(T, ours[0]),
            "numpy broadcast matmul",
            lambda: (
                np.matmul(ours[0][None], np.swapaxes(T[:, :3, :3].astype(np.float32), 1, 2))
                + T[:, None, :3, 3].astype(np.float32)
            ),
            repeats=200,
            warmup=5,
            N=3072,
            K=100,
            target="ratio >= 5 (the filter's general path: strict IEEE float32, no fused multiply-add)",
        ),
    ]
    return out
