"""Depth rendering of point clouds by surfel splatting.

Point clouds with normals (the RGB-D Scenes v2 reconstructions) are rendered as surfels:
each point is a disk of radius ``r_i`` in its tangent plane (:func:`surfel_radii`); every
pixel whose ray meets a disk gets the exact ray-disk intersection depth, and a z-buffer
keeps the nearest.  The kernel is numba-compiled and parallel over (frame, image band)
tiles, so no two threads write the same z-buffer row.  Returns float32 ``(F, H, W)`` depth
in metres (camera z), 0 = no surface, as the mesh renderers of
:mod:`cimloc.datasets.rendering`.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from cimloc.datasets.errors import DatasetError
from cimloc.datasets.pointcloud import PointCloud
from cimloc.datasets.rendering import pose_stack
from cimloc.geometry import PinholeCamera, pose_inverse

_N_BANDS = 8


def surfel_radii(cloud: PointCloud, k: int = 4, scale: float = 0.7) -> np.ndarray:
    """Per-point surfel radius: ``scale`` x the distance to the ``k``-th nearest neighbour, metres.

    Clipped to [0.5, 2] x the median so isolated points do not become huge disks.  The
    default (0.7 x the 4th-neighbour distance) closes the gaps of a uniformly sampled
    surface with little overlap (docs/measurements.md gives its coverage on scene 03).
    """
    if len(cloud) <= k:
        raise DatasetError(f"{len(cloud)} points; need more than k = {k} to size surfels", field="points")
    d, _ = cKDTree(cloud.points).query(cloud.points, k=k + 1)
    r = d[:, k] * scale
    med = float(np.median(r))
    return np.clip(r, 0.5 * med, 2.0 * med).astype(np.float32)


@nb.njit(cache=True, parallel=True, fastmath=True)
def _project_surfels(pts, nrm, has_normals, rad, T_cw, fx, fy, cx, cy, W, H, near, pc, nc, box):  # pragma: no cover
    F = T_cw.shape[0]
    N = pts.shape[0]
    for task in nb.prange(F):
        f = task
        R = T_cw[f, :3, :3]
        t = T_cw[f, :3, 3]
        for i in range(N):
            x = R[0, 0] * pts[i, 0] + R[0, 1] * pts[i, 1] + R[0, 2] * pts[i, 2] + t[0]
            y = R[1, 0] * pts[i, 0] + R[1, 1] * pts[i, 1] + R[1, 2] * pts[i, 2] + t[1]
            z = R[2, 0] * pts[i, 0] + R[2, 1] * pts[i, 1] + R[2, 2] * pts[i, 2] + t[2]
            r = rad[i]
            pc[f, i, 0] = x
            pc[f, i, 1] = y
            pc[f, i, 2] = z
            if has_normals:
                nx = R[0, 0] * nrm[i, 0] + R[0, 1] * nrm[i, 1] + R[0, 2] * nrm[i, 2]
                ny = R[1, 0] * nrm[i, 0] + R[1, 1] * nrm[i, 1] + R[1, 2] * nrm[i, 2]
                nz = R[2, 0] * nrm[i, 0] + R[2, 1] * nrm[i, 1] + R[2, 2] * nrm[i, 2]
            else:  # a disk facing the camera
                inv = 1.0 / max(np.sqrt(x * x + y * y + z * z), 1e-12)
                nx = -x * inv
                ny = -y * inv
                nz = -z * inv
            nc[f, i, 0] = nx
            nc[f, i, 1] = ny
            nc[f, i, 2] = nz
            # axis-aligned box of the disk (half extent r sqrt(1 - n_k^2) along axis k), projected
            hx = r * np.sqrt(max(1.0 - nx * nx, 0.0))
            hy = r * np.sqrt(max(1.0 - ny * ny, 0.0))
            hz = r * np.sqrt(max(1.0 - nz * nz, 0.0))
            zn = z - hz
            if zn < near:
                box[f, i, 0] = 1
                box[f, i, 1] = 0
                continue
            zf = z + hz
            u0 = cx + fx * min((x - hx) / zn, (x - hx) / zf)
            u1 = cx + fx * max((x + hx) / zn, (x + hx) / zf)
            v0 = cy + fy * min((y - hy) / zn, (y - hy) / zf)
            v1 = cy + fy * max((y + hy) / zn, (y + hy) / zf)
            iu0 = max(int(np.ceil(u0)), 0)
            iu1 = min(int(np.floor(u1)), W - 1)
            iv0 = max(int(np.ceil(v0)), 0)
            iv1 = min(int(np.floor(v1)), H - 1)
            box[f, i, 0] = iu0
            box[f, i, 1] = iu1
            box[f, i, 2] = iv0
            box[f, i, 3] = iv1


@nb.njit(cache=True, parallel=True, fastmath=True)
def _splat_surfels(pc, nc, rad, box, fx, fy, cx, cy, W, H, n_bands, min_cos, out):  # pragma: no cover
    """Scanline z-buffer of disks: per image row, the exact pixel span where rays meet each disk.

    A disk (centre p, unit normal n, radius r) projects to an ellipse; on row v its span is
    the root interval of a quadratic in dx, so each row costs one square root and each
    pixel one multiply-add (inverse depth is linear along the row).
    """
    F = pc.shape[0]
    N = pc.shape[1]
    band_h = (H + n_bands - 1) // n_bands
    for task in nb.prange(F * n_bands):
        f = task // n_bands
        b = task % n_bands
        r0 = b * band_h
        r1 = min(r0 + band_h, H) - 1
        # the z-buffer holds inverse depth (0 = empty): 1/z is linear along a row, no division per pixel
        for v in range(r0, r1 + 1):
            for u in range(W):
                out[f, v, u] = 0.0
        for i in range(N):
            iu0 = box[f, i, 0]
            iu1 = box[f, i, 1]
            iv0 = max(box[f, i, 2], r0)
            iv1 = min(box[f, i, 3], r1)
            if iu0 > iu1 or iv0 > iv1:
                continue
            px = pc[f, i, 0]
            py = pc[f, i, 1]
            pz = pc[f, i, 2]
            nx = nc[f, i, 0]
            ny = nc[f, i, 1]
            nz = nc[f, i, 2]
            npd = nx * px + ny * py + nz * pz
            # disks seen edge-on (|cos| of the centre ray below min_cos) give ill-conditioned depth
            if npd * npd < min_cos * min_cos * (px * px + py * py + pz * pz):
                continue
            # rays (dx, dy, 1) through the disk satisfy the conic ray^T A ray <= 0 with
            # A = d^2 I - d (n p^T + p n^T) + (|p|^2 - r^2) n n^T, d = n.p
            e = px * px + py * py + pz * pz - rad[i] * rad[i]
            a00 = npd * npd - 2.0 * npd * nx * px + e * nx * nx
            if a00 <= 1e-12:
                continue
            a01 = -npd * (nx * py + px * ny) + e * nx * ny
            a02 = -npd * (nx * pz + px * nz) + e * nx * nz
            a11 = npd * npd - 2.0 * npd * ny * py + e * ny * ny
            a12 = -npd * (ny * pz + py * nz) + e * ny * nz
            a22 = npd * npd - 2.0 * npd * nz * pz + e * nz * nz
            inv_a00 = 1.0 / a00
            inv_npd = 1.0 / npd
            c1 = nx * inv_npd / fx
            for v in range(iv0, iv1 + 1):
                dy = (v - cy) / fy
                bb = a01 * dy + a02
                cc = (a11 * dy + 2.0 * a12) * dy + a22
                disc = bb * bb - a00 * cc
                if disc < 0.0:
                    continue
                sq = np.sqrt(disc)
                lo = max(int(np.ceil(cx + fx * (-bb - sq) * inv_a00)), iu0)
                hi = min(int(np.floor(cx + fx * (-bb + sq) * inv_a00)), iu1)
                # 1/z = (nx dx + ny dy + nz) / (n.p) with dx = (u - cx) / fx
                c0 = np.float32((ny * dy + nz) * inv_npd - c1 * cx)
                c1f = np.float32(c1)
                row = out[f, v]
                for u in range(lo, hi + 1):
                    row[u] = max(row[u], c0 + c1f * np.float32(u))
        for v in range(r0, r1 + 1):
            for u in range(W):
                iz = out[f, v, u]
                out[f, v, u] = 1.0 / iz if iz > 0.0 else 0.0


class SurfelSplatter:
    """Surfel renderer of one point cloud (radii computed once, frames rendered in chunks).

    Parameters
    ----------
    cloud : PointCloud
        Points, with normals for oriented disks (without them, disks face the camera).
    camera : PinholeCamera
    radius_m : float or array_like (N,), optional
        Disk radii in metres; default :func:`surfel_radii`.
    near_m : float
        Surfels closer than this (their near edge) are skipped, metres.
    min_cos : float
        Rays meeting a disk at |cos(angle to its normal)| below this are ignored.
    chunk : int
        Frames projected at once (bounds the temporary memory to ``chunk x N x 7`` floats).
    """

    def __init__(
        self,
        cloud: PointCloud,
        camera: PinholeCamera,
        radius_m=None,
        near_m: float = 0.1,
        min_cos: float = 0.1,
        chunk: int = 8,
    ):
        self.camera = camera
        self.points = np.ascontiguousarray(cloud.points, dtype=np.float32)
        self.has_normals = cloud.normals is not None
        self.normals = (
            np.ascontiguousarray(cloud.normals, dtype=np.float32) if self.has_normals else np.zeros((1, 3), np.float32)
        )
        if radius_m is None:
            self.radii = surfel_radii(cloud)
        else:
            self.radii = np.broadcast_to(np.asarray(radius_m, dtype=np.float32), (len(cloud),)).copy()
            if not (np.isfinite(self.radii).all() and (self.radii > 0).all()):
                raise DatasetError("surfel radii must be finite and positive metres", field="radius_m")
        self.near_m = float(near_m)
        self.min_cos = float(min_cos)
        self.chunk = int(chunk)

    def render(self, T_wc) -> np.ndarray:
        """Depth ``(F, H, W)`` float32 of the cloud seen from poses ``(F, 4, 4)`` (or ``(4, 4)``)."""
        T_cw = np.ascontiguousarray(pose_inverse(pose_stack(T_wc)).astype(np.float32))
        c = self.camera
        F, N = T_cw.shape[0], self.points.shape[0]
        out = np.empty((F, c.height, c.width), dtype=np.float32)
        m = min(self.chunk, F)
        pc = np.empty((m, N, 3), np.float32)
        nc = np.empty((m, N, 3), np.float32)
        box = np.empty((m, N, 4), np.int32)
        for s in range(0, F, m):
            e = min(s + m, F)
            k = e - s
            _project_surfels(
                self.points,
                self.normals,
                self.has_normals,
                self.radii,
                T_cw[s:e],
                c.fx,
                c.fy,
                c.cx,
                c.cy,
                c.width,
                c.height,
                self.near_m,
                pc[:k],
                nc[:k],
                box[:k],
            )
            _splat_surfels(
                pc[:k],
                nc[:k],
                self.radii,
                box[:k],
                c.fx,
                c.fy,
                c.cx,
                c.cy,
                c.width,
                c.height,
                _N_BANDS,
                self.min_cos,
                out[s:e],
            )
        return out


def render_cloud_depth(cloud: PointCloud, camera: PinholeCamera, T_wc, radius_m=None, **kw) -> np.ndarray:
    """Surfel-splatted depth of a point cloud along poses ``T_wc`` ``(F, 4, 4)``.

    See :class:`SurfelSplatter` for the parameters.  Returns float32 ``(F, H, W)`` metres,
    0 where no surfel covers the pixel.
    """
    return SurfelSplatter(cloud, camera, radius_m=radius_m, **kw).render(T_wc)
