"""The pinhole depth camera and eq. 5a: pixel selection, back-projection and projection.

Camera frame: x right, y down, z forward (OpenCV).  Depth images are float32 ``(H, W)`` in
metres with 0 meaning "no return".  :func:`depth_to_world` chains eq. 5a with eq. 5b
(:func:`cimloc.geometry.poses.transform_points`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from cimloc.geometry.errors import GeometryError
from cimloc.geometry.poses import transform_points

__all__ = ["PinholeCamera", "select_pixels", "backproject", "project_points", "depth_to_world"]


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole depth camera (no distortion).

    Parameters
    ----------
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (pixel centres at integer coordinates).
    width, height : int
        Image size in pixels.
    depth_scale : float
        Depth PNG units per metre (1000 for RGB-D Scenes v2 and Redwood, 5000 for TUM).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    depth_scale: float = 1000.0

    def __post_init__(self):
        for name in ("fx", "fy", "depth_scale"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise GeometryError(f"camera: {name} = {v!r}; expected a finite positive number")
        for name in ("cx", "cy"):
            if not np.isfinite(getattr(self, name)):
                raise GeometryError(f"camera: {name} = {getattr(self, name)!r}; expected finite")
        for name in ("width", "height"):
            v = getattr(self, name)
            if int(v) != v or v <= 0:
                raise GeometryError(f"camera: {name} = {v!r}; expected a positive integer")
            object.__setattr__(self, name, int(v))

    @classmethod
    def rgbd_scenes_v2(cls) -> PinholeCamera:
        """The Kinect of RGB-D Scenes v2: f = 570.3 px, c = (320, 240), 640x480, 1000 units/m."""
        return cls(570.3, 570.3, 320.0, 240.0, 640, 480, 1000.0)

    @classmethod
    def tum(cls) -> PinholeCamera:
        """TUM RGB-D's default intrinsics: f = 525 px, c = (319.5, 239.5), 640x480, 5000 units/m."""
        return cls(525.0, 525.0, 319.5, 239.5, 640, 480, 5000.0)

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)``."""
        return (self.height, self.width)

    @property
    def K(self) -> np.ndarray:
        """The 3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, factor: float) -> PinholeCamera:
        """The same camera for an image resized by ``factor`` (0.5 = half width and height).

        Pixel centres stay on the same rays: ``c' = (c + 0.5) * factor - 0.5``.
        """
        if not (np.isfinite(factor) and factor > 0):
            raise GeometryError(f"camera scale factor = {factor!r}; expected a positive number")
        w = max(1, int(round(self.width * factor)))
        h = max(1, int(round(self.height * factor)))
        sx, sy = w / self.width, h / self.height
        return replace(
            self,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            width=w,
            height=h,
        )

    def ray_directions(self) -> np.ndarray:
        """Camera-frame ray of every pixel, ``(H, W, 3)`` float64, scaled so that z = 1."""
        u = (np.arange(self.width) - self.cx) / self.fx
        v = (np.arange(self.height) - self.cy) / self.fy
        d = np.empty((self.height, self.width, 3))
        d[..., 0] = u[None, :]
        d[..., 1] = v[:, None]
        d[..., 2] = 1.0
        return d


# --------------------------------------------------------------------------- eq. 5a


def select_pixels(
    depth_m, *, mode: str = "all", stride: int = 1, n: int | None = None, rng: np.random.Generator | int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Choose the depth pixels to project: non-zero, finite pixels only, then a subset.

    Parameters
    ----------
    depth_m : array_like, shape (H, W)
        Depth in metres, 0 (or non-finite) = no return.
    mode : {"all", "stride", "random", "count"}
        ``"all"``: every valid pixel.  ``"stride"``: valid pixels on the grid
        ``v % stride == 0 and u % stride == 0``.  ``"random"``: ``n`` valid pixels drawn
        uniformly without replacement (all of them if fewer are valid), needs ``rng``.
        ``"count"``: exactly ``n`` pixels spread evenly over the valid ones in raster order
        (deterministic; pixels repeat when fewer than ``n`` are valid).
    stride : int
        Grid step for ``"stride"``.
    n : int
        Number of pixels for ``"random"`` and ``"count"``.
    rng : numpy.random.Generator or int
        Random source (or seed) for ``"random"``.

    Returns
    -------
    v, u : numpy.ndarray, int64, shape (N,)
        Row and column indices, in raster order.
    """
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise GeometryError(f"depth image: expected shape (H, W), got {depth.shape}")
    valid = np.isfinite(depth) & (depth > 0)
    if mode == "stride":
        if int(stride) != stride or stride < 1:
            raise GeometryError(f"select_pixels: stride = {stride!r}; expected a positive integer")
        grid = np.zeros_like(valid)
        grid[::stride, ::stride] = True
        valid &= grid
    v, u = np.nonzero(valid)
    if mode in ("all", "stride"):
        return v.astype(np.int64), u.astype(np.int64)
    if mode not in ("random", "count"):
        raise GeometryError(f"select_pixels: mode = {mode!r}; expected 'all', 'stride', 'random' or 'count'")
    if n is None or int(n) != n or n < 1:
        raise GeometryError(f"select_pixels: n = {n!r}; expected a positive integer for mode {mode!r}")
    n = int(n)
    m = v.size
    if mode == "random":
        if rng is None:
            raise GeometryError("select_pixels: mode 'random' needs rng (a numpy Generator or a seed)")
        rng = np.random.default_rng(rng)
        if m <= n:
            idx = np.arange(m)
        else:
            idx = np.sort(rng.choice(m, size=n, replace=False))
    else:
        if m == 0:
            raise GeometryError(
                f"select_pixels: no valid pixel in a {depth.shape} depth image; cannot return {n} pixels"
            )
        idx = np.floor((np.arange(n) + 0.5) * (m / n)).astype(np.int64)
    return v[idx].astype(np.int64), u[idx].astype(np.int64)


def backproject(depth_m, camera: PinholeCamera, v, u) -> np.ndarray:
    """Camera-frame 3D points of depth pixels, the inverse of the projection of eq. 5a.

    Eq. 5a projects ``C = (Cx, Cy, Cz)`` to the pixel ``(o_x + f Cx / Cz, o_y + f Cy / Cz)``;
    inverting it with the measured depth ``Cz`` gives ``Cx = (u - o_x) Cz / f_x`` and
    ``Cy = (v - o_y) Cz / f_y``.

    Parameters
    ----------
    depth_m : array_like, shape (H, W)
        Depth in metres.
    camera : PinholeCamera
    v, u : array_like of int, shape (N,)
        Pixel rows and columns (see :func:`select_pixels`).

    Returns
    -------
    numpy.ndarray, float32, shape (N, 3)
        Points in the camera frame, metres.
    """
    depth = np.asarray(depth_m)
    v = np.asarray(v, dtype=np.int64)
    u = np.asarray(u, dtype=np.int64)
    z = depth[v, u].astype(np.float64)
    out = np.empty((z.size, 3), dtype=np.float32)
    out[:, 0] = (u - camera.cx) * z / camera.fx
    out[:, 1] = (v - camera.cy) * z / camera.fy
    out[:, 2] = z
    return out


def project_points(points_cam, camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 5a: perspective projection of camera-frame points ``(N, 3)``.

    Returns
    -------
    u, v : numpy.ndarray, float64, shape (N,)
        Pixel coordinates ``o_x + f_x Cx / Cz`` and ``o_y + f_y Cy / Cz`` (NaN where Cz <= 0).
    z : numpy.ndarray, float64, shape (N,)
        Depth ``Cz`` in metres.
    """
    p = np.asarray(points_cam, dtype=np.float64)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(z > 0, 1.0 / z, np.nan)
    return camera.cx + camera.fx * p[:, 0] * inv, camera.cy + camera.fy * p[:, 1] * inv, z


def depth_to_world(
    depth_m, camera: PinholeCamera, T_wc, *, mode: str = "all", stride: int = 1, n: int | None = None, rng=None
) -> np.ndarray:
    """Eq. 5 end to end: select pixels, back-project (5a) and transform (5b) for ``K`` poses.

    Returns float32 ``(K, N, 3)`` (or ``(N, 3)`` for one ``(4, 4)`` pose).
    """
    v, u = select_pixels(depth_m, mode=mode, stride=stride, n=n, rng=rng)
    return transform_points(T_wc, backproject(depth_m, camera, v, u))
