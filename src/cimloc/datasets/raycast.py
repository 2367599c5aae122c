"""Exact ray casting of a triangle mesh into depth images, compiled with numba (no Open3D needed).

Every pixel's ray ``d = ((u - cx) / fx, (v - cy) / fy, 1)`` from the camera centre is
intersected with every triangle whose image (clipped to the half-space in front of the
camera) covers the pixel; the nearest hit's parameter ``t`` is the pixel's depth (camera z,
since ``d_z = 1``), 0 where the ray meets nothing.  Both faces of a triangle are hit.

The intersection is Möller and Trumbore's (J. Graphics Tools 2(1), 1997), written for a ray
from the origin: with the triangle ``(a, b, c)`` in camera coordinates, ``e1 = b - a``,
``e2 = c - a``, ``s = -a`` and ``q = s x e1``, the determinant ``e1 . (d x e2) = d . (e2 x e1)``
and the barycentric numerators ``s . (d x e2) = d . (e2 x s)`` and ``d . q`` are linear in
``d``, so a pixel costs three dot products and one division.

The kernel is parallel over (frame, image band) tasks, each owning the rows of its band, so
no two threads write the same pixel.  :class:`~cimloc.datasets.rendering.MeshRaycaster` uses
it when Open3D is not installed (or when asked to).
"""

from __future__ import annotations

import numba as nb
import numpy as np

_N_BANDS = 8
#: Points closer than this to the camera plane (m) are clipped away before a triangle is projected.
_NEAR = 1e-6


@nb.njit(cache=True, parallel=True)
def _to_camera(vertices, T_cw, out):  # pragma: no cover
    """``out[f, i] = R_cw[f] vertices[i] + t_cw[f]``, float64."""
    for f in nb.prange(T_cw.shape[0]):
        for i in range(vertices.shape[0]):
            for k in range(3):
                out[f, i, k] = (
                    T_cw[f, k, 0] * vertices[i, 0]
                    + T_cw[f, k, 1] * vertices[i, 1]
                    + T_cw[f, k, 2] * vertices[i, 2]
                    + T_cw[f, k, 3]
                )


@nb.njit(cache=True, inline="always")
def _pixel_box(p, fx, fy, cx, cy, W, H):  # pragma: no cover
    """Pixel rows/columns ``(u0, u1, v0, v1)`` that may see the triangle ``p`` (3, 3), clipped to z >= near.

    An empty box (``u0 > u1``) when the triangle lies wholly behind the camera.
    """
    umin = np.inf
    umax = -np.inf
    vmin = np.inf
    vmax = -np.inf
    for i in range(3):
        j = (i + 1) % 3
        zi = p[i, 2]
        zj = p[j, 2]
        if zi >= _NEAR:  # a vertex in front
            u = cx + fx * p[i, 0] / zi
            v = cy + fy * p[i, 1] / zi
            umin = min(umin, u)
            umax = max(umax, u)
            vmin = min(vmin, v)
            vmax = max(vmax, v)
        if (zi - _NEAR) * (zj - _NEAR) < 0.0:  # the edge crosses the near plane: its crossing point
            w = (_NEAR - zi) / (zj - zi)
            x = p[i, 0] + w * (p[j, 0] - p[i, 0])
            y = p[i, 1] + w * (p[j, 1] - p[i, 1])
            u = cx + fx * x / _NEAR
            v = cy + fy * y / _NEAR
            umin = min(umin, u)
            umax = max(umax, u)
            vmin = min(vmin, v)
            vmax = max(vmax, v)
    if not umin <= umax:
        return 1, 0, 1, 0
    # one pixel of margin: the exact test below decides, the box only has to contain the hits
    u0 = max(int(np.floor(max(umin, -1.0))) - 1, 0)
    u1 = min(int(np.ceil(min(umax, W + 1.0))) + 1, W - 1)
    v0 = max(int(np.floor(max(vmin, -1.0))) - 1, 0)
    v1 = min(int(np.ceil(min(vmax, H + 1.0))) + 1, H - 1)
    return u0, u1, v0, v1


@nb.njit(cache=True, parallel=True)
def _cast(cam_vertices, triangles, dx, dy, fx, fy, cx, cy, n_bands, out):  # pragma: no cover
    """Depth ``out`` (F, H, W) float32 of the triangles seen from the origin along rays ``(dx[u], dy[v], 1)``."""
    F, H, W = out.shape
    band_h = (H + n_bands - 1) // n_bands
    n_tri = triangles.shape[0]
    for task in nb.prange(F * n_bands):
        f = task // n_bands
        r0 = (task % n_bands) * band_h
        r1 = min(r0 + band_h, H) - 1
        best = np.full((max(r1 - r0 + 1, 0), W), np.inf)
        p = np.empty((3, 3))
        for tri in range(n_tri):
            for i in range(3):
                for k in range(3):
                    p[i, k] = cam_vertices[f, triangles[tri, i], k]
            u0, u1, v0, v1 = _pixel_box(p, fx, fy, cx, cy, W, H)
            v0 = max(v0, r0)
            v1 = min(v1, r1)
            if u0 > u1 or v0 > v1:
                continue
            e1x = p[1, 0] - p[0, 0]
            e1y = p[1, 1] - p[0, 1]
            e1z = p[1, 2] - p[0, 2]
            e2x = p[2, 0] - p[0, 0]
            e2y = p[2, 1] - p[0, 1]
            e2z = p[2, 2] - p[0, 2]
            sx = -p[0, 0]
            sy = -p[0, 1]
            sz = -p[0, 2]
            # m = e2 x e1 (det = d . m), a = e2 x s (u numerator = d . a), q = s x e1 (v numerator = d . q)
            mx = e2y * e1z - e2z * e1y
            my = e2z * e1x - e2x * e1z
            mz = e2x * e1y - e2y * e1x
            ax = e2y * sz - e2z * sy
            ay = e2z * sx - e2x * sz
            az = e2x * sy - e2y * sx
            qx = sy * e1z - sz * e1y
            qy = sz * e1x - sx * e1z
            qz = sx * e1y - sy * e1x
            c = e2x * qx + e2y * qy + e2z * qz  # t numerator, e2 . q
            for v in range(v0, v1 + 1):
                y = dy[v]
                det_r = my * y + mz
                un_r = ay * y + az
                vn_r = qy * y + qz
                row = best[v - r0]
                for u in range(u0, u1 + 1):
                    x = dx[u]
                    det = mx * x + det_r
                    if abs(det) < 1e-300:
                        continue  # the ray runs in the triangle's plane
                    inv = 1.0 / det
                    bu = (ax * x + un_r) * inv
                    if bu < 0.0 or bu > 1.0:
                        continue
                    bv = (qx * x + vn_r) * inv
                    if bv < 0.0 or bu + bv > 1.0:
                        continue
                    t = c * inv
                    if t > 0.0 and t < row[u]:
                        row[u] = t
        for v in range(r0, r1 + 1):
            for u in range(W):
                t = best[v - r0, u]
                out[f, v, u] = t if t < np.inf else 0.0


def cast_depth(vertices: np.ndarray, triangles: np.ndarray, camera, T_wc: np.ndarray) -> np.ndarray:
    """Depth ``(F, H, W)`` float32 of the mesh ``(vertices (V, 3), triangles (T, 3))`` from poses ``T_wc``.

    ``T_wc`` is (F, 4, 4) or one (4, 4).  Camera z in metres (the ray parameter of ``d`` with
    ``d_z = 1``), 0 where a ray hits nothing.
    """
    from cimloc.geometry import pose_inverse, pose_validate

    T = pose_validate(T_wc, where="T_wc")
    T = T[None] if T.ndim == 2 else T.reshape(-1, 4, 4)
    T_cw = np.ascontiguousarray(pose_inverse(T).astype(np.float64))
    verts = np.ascontiguousarray(vertices, dtype=np.float64)
    tris = np.ascontiguousarray(triangles, dtype=np.int64)
    cam = np.empty((T_cw.shape[0], verts.shape[0], 3))
    _to_camera(verts, T_cw, cam)
    dx = (np.arange(camera.width) - camera.cx) / camera.fx  # as PinholeCamera.ray_directions
    dy = (np.arange(camera.height) - camera.cy) / camera.fy
    out = np.empty((T_cw.shape[0], camera.height, camera.width), dtype=np.float32)
    _cast(cam, tris, dx, dy, camera.fx, camera.fy, camera.cx, camera.cy, _N_BANDS, out)
    return out
