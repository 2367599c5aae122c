"""Depth rendering: surfel splatting of RGB-D Scenes v2 scene 03 at 640x480 along its real trajectory.

Target: 50 frames/s or more.  Baselines: the same surfel splat written in plain NumPy
(all surfel-pixel candidates at once, ``np.minimum.at`` z-buffer), and Open3D's point
projection (``PointCloud.project_to_depth_image``: one pixel per point, so it leaves most
of the image empty; listed for speed only, with its valid-pixel fraction).  The ray
casting of the procedural room is timed in ``bench_raycast`` against Open3D.
"""

from __future__ import annotations

import numpy as np

from benchmarks.harness import compare, median_time
from benchmarks.harness import row as harness_row
from cimloc.datasets import SurfelSplatter, read_scene_pair
from cimloc.geometry import PinholeCamera, pose_inverse
from cimloc.paths import shared_data_dir

BATCH = 16


def numpy_splat(points, normals, radii, cam: PinholeCamera, T_wc) -> np.ndarray:
    """Plain NumPy surfel splat of one frame (the baseline): exact ray-disk depth per pixel."""
    T = pose_inverse(T_wc)
    p = points @ T[:3, :3].T + T[:3, 3]
    n = normals @ T[:3, :3].T
    r = radii
    keep = p[:, 2] - r > 0.1
    p, n, r = p[keep], n[keep], r[keep]
    zn, zf = p[:, 2] - r, p[:, 2] + r  # conservative box of the disk's bounding sphere
    lo = lambda a: np.minimum((a - r) / zn, (a - r) / zf)  # noqa: E731
    hi = lambda a: np.maximum((a + r) / zn, (a + r) / zf)  # noqa: E731
    u0 = np.clip(np.ceil(cam.cx + cam.fx * lo(p[:, 0])), 0, cam.width)
    u1 = np.clip(np.floor(cam.cx + cam.fx * hi(p[:, 0])), -1, cam.width - 1)
    v0 = np.clip(np.ceil(cam.cy + cam.fy * lo(p[:, 1])), 0, cam.height)
    v1 = np.clip(np.floor(cam.cy + cam.fy * hi(p[:, 1])), -1, cam.height - 1)
    w = np.maximum(u1 - u0 + 1, 0).astype(np.int64)
    h = np.maximum(v1 - v0 + 1, 0).astype(np.int64)
    cnt = w * h
    idx = np.repeat(np.arange(p.shape[0]), cnt)
    local = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    uu = u0[idx] + local % w[idx]
    vv = v0[idx] + local // w[idx]
    d = np.stack([(uu - cam.cx) / cam.fx, (vv - cam.cy) / cam.fy, np.ones_like(uu)], axis=1)
    den = np.einsum("ij,ij->i", n[idx], d)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.einsum("ij,ij->i", n[idx], p[idx]) / den
    hit = (np.abs(den) > 0.1 * np.linalg.norm(d, axis=1)) & (z > 0)
    hit &= np.sum((z[:, None] * d - p[idx]) ** 2, axis=1) <= r[idx] ** 2
    zbuf = np.full(cam.height * cam.width, np.inf)
    np.minimum.at(zbuf, (vv[hit] * cam.width + uu[hit]).astype(np.int64), z[hit])
    return np.where(np.isfinite(zbuf), zbuf, 0.0).reshape(cam.shape).astype(np.float32)


def open3d_point_projection(o3d, pcd, intr, T_wc, cam):
    return pcd.project_to_depth_image(
        cam.width, cam.height, intr, o3d.core.Tensor(pose_inverse(T_wc)), depth_scale=1.0, depth_max=10.0
    )


def rows() -> list[dict]:
    import open3d as o3d

    data = shared_data_dir() / "rgbd-scenes-v2"
    cloud, poses = read_scene_pair(data / "03_ascii.ply", data / "03.pose")
    cam = PinholeCamera.rgbd_scenes_v2()
    splat = SurfelSplatter(cloud, cam, chunk=BATCH)
    frames = poses[::54][:BATCH]
    ours = splat.render(frames)
    ref = numpy_splat(cloud.points, cloud.normals, splat.radii.astype(np.float64), cam, frames[3])
    agree = float(np.mean(np.abs(ours[3] - ref) < 1e-3))
    # per-frame times: ours renders a batch of 16 frames per call, the NumPy baseline two single frames
    ours_s = median_time(lambda: splat.render(frames), repeats=5) / BATCH
    base_s = (
        median_time(
            lambda: [
                numpy_splat(cloud.points, cloud.normals, splat.radii.astype(np.float64), cam, f) for f in frames[2:4]
            ],
            repeats=1,
            warmup=0,
        )
        / 2
    )
    row = harness_row(
        "surfel splat scene 03 640x480, per frame (batches of 16)",
        ours_s,
        "numpy surfel splat",
        base_s,
        target="ours fps >= 50",
        ours_fps=1.0 / ours_s,
        numpy_fps=1.0 / base_s,
        pixel_agreement_with_numpy=agree,
        valid_fraction=float((ours > 0).mean()),
    )

    pcd = o3d.t.geometry.PointCloud(o3d.core.Tensor(cloud.points.astype(np.float32)))
    intr = o3d.core.Tensor(cam.K)
    proj = open3d_point_projection(o3d, pcd, intr, frames[3], cam)
    row2 = compare(
        "surfel splat scene 03, one frame per call",
        lambda: splat.render(frames[3]),
        "open3d project_to_depth_image (points, no surfels)",
        lambda: open3d_point_projection(o3d, pcd, intr, frames[3], cam),
        repeats=10,
        target="ours fps >= 50 (the baseline draws one pixel per point, listed for speed only)",
        ours_valid=float((ours[3] > 0).mean()),
        open3d_valid=float((np.asarray(proj.as_tensor().numpy()) > 0).mean()),
    )
    row2["params"]["ours_fps"] = 1.0 / row2["ours_s"]
    return [row, row2]
