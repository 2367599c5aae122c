"""Rigid-body geometry: quaternions, SE(3) poses, the pinhole camera and eq. 5.

Conventions (see DESIGN.md):

- Quaternions are ``(..., 4)`` arrays ordered **(w, x, y, z)**, Hamilton product,
  active rotation ``v' = q v q*``.  File readers convert each format's own order.
- A pose is a float64 ``(..., 4, 4)`` homogeneous matrix ``T_wc`` mapping camera
  coordinates to world coordinates: ``p_w = R_wc p_c + t_wc``.
- Camera frame: x right, y down, z forward (OpenCV).
- Euler angles (:func:`euler_to_rotmat`) are roll about x, pitch about y, yaw about z,
  composed as ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (intrinsic z-y'-x'', the aerospace
  convention for a body frame x forward, y left, z up).  Radians.

Depth images are float32 ``(H, W)`` in metres with 0 meaning "no return".  The hot
path of the particle filter is :func:`transform_points` (eq. 5b), numba-compiled and
parallel over poses.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numba as nb
import numpy as np

from cimloc.errors import InputError

__all__ = [
    "GeometryError",
    "quat_validate",
    "quat_normalize",
    "quat_to_rotmat",
    "rotmat_to_quat",
    "quat_multiply",
    "quat_conjugate",
    "quat_slerp",
    "pose_from_quat_trans",
    "pose_to_quat_trans",
    "pose_validate",
    "pose_inverse",
    "pose_compose",
    "pose_interpolate",
    "euler_to_rotmat",
    "rotmat_to_euler",
    "PinholeCamera",
    "select_pixels",
    "backproject",
    "project_points",
    "transform_points",
    "depth_to_world",
]

_EPS_NORM = 1e-12


class GeometryError(InputError):
    """Invalid geometric input (non-finite values, a zero quaternion, a malformed pose).

    ``index`` is the flat index of the first offending element along the leading axes when
    the input is a batch (``None`` otherwise), so file readers can name the line.
    """

    def __init__(self, message: str, *, index: int | None = None, **kw):
        self.index = index
        super().__init__(message, **kw)


# --------------------------------------------------------------------------- quaternions


def quat_validate(q, *, where: str | None = None) -> np.ndarray:
    """Check quaternions ``(..., 4)`` (w, x, y, z): finite, non-zero norm.

    Parameters
    ----------
    q : array_like, shape (..., 4)
    where : str, optional
        Name of the input used in the message (``"argument q0"``, ``"03.pose line 7"``).

    Returns
    -------
    numpy.ndarray, float64, shape (..., 4)
        ``q`` as float64 (not normalized).

    Raises
    ------
    GeometryError
        For a wrong last dimension, non-finite components or a norm below 1e-12; the
        message carries the failing values and ``index`` the first bad row.
    """
    q = np.asarray(q, dtype=np.float64)
    label = where or "quaternion"
    if q.ndim == 0 or q.shape[-1] != 4:
        raise GeometryError(f"{label}: expected shape (..., 4) (w, x, y, z), got {q.shape}")
    flat = q.reshape(-1, 4)
    bad_finite = ~np.isfinite(flat).all(axis=1)
    if bad_finite.any():
        i = int(np.argmax(bad_finite))
        raise GeometryError(
            f"{label}: non-finite quaternion {flat[i].tolist()} (row {i}); expected finite (w, x, y, z)", index=i
        )
    norms = np.linalg.norm(flat, axis=1)
    bad_norm = norms < _EPS_NORM
    if bad_norm.any():
        i = int(np.argmax(bad_norm))
        raise GeometryError(
            f"{label}: zero-norm quaternion {flat[i].tolist()} (row {i}); expected a non-zero (w, x, y, z)", index=i
        )
    return q


def quat_normalize(q, *, where: str | None = None) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` from validated ``q``, sign-canonical with ``w >= 0``."""
    q = quat_validate(q, where=where)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_conjugate(q) -> np.ndarray:
    """Conjugate ``(w, -x, -y, -z)``: the inverse rotation of a unit quaternion."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_multiply(q1, q2) -> np.ndarray:
    """Hamilton product ``q1 * q2`` (rotation ``q2`` first, then ``q1``), broadcast."""
    q1 = np.asarray(q1, dtype=np.float64)
    q2 = np.asarray(q2, dtype=np.float64)
    w1, x1, y1, z1 = np.moveaxis(q1, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(q2, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_to_rotmat(q) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` (normalized first)."""
    q = quat_normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rotmat_to_quat(R) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` (w >= 0) of rotation matrices ``(..., 3, 3)``.

    Shepperd's method: for each matrix the largest of ``w, x, y, z`` is recovered from the
    diagonal first, which keeps the result accurate for every rotation angle.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise GeometryError(f"rotation matrix: expected shape (..., 3, 3), got {R.shape}")
    m = R.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((m.shape[0], 4))
    # case w largest
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    qw = np.stack(
        [0.25 * s, (m[:, 2, 1] - m[:, 1, 2]) / s, (m[:, 0, 2] - m[:, 2, 0]) / s, (m[:, 1, 0] - m[:, 0, 1]) / s], axis=1
    )
    s = np.sqrt(np.maximum(1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2], 1e-300)) * 2.0
    qx = np.stack(
        [(m[:, 2, 1] - m[:, 1, 2]) / s, 0.25 * s, (m[:, 0, 1] + m[:, 1, 0]) / s, (m[:, 0, 2] + m[:, 2, 0]) / s], axis=1
    )
    s = np.sqrt(np.maximum(1.0 + m[:, 1, 1] - m[:, 0, 0] - m[:, 2, 2], 1e-300)) * 2.0
    qy = np.stack(
        [(m[:, 0, 2] - m[:, 2, 0]) / s, (m[:, 0, 1] + m[:, 1, 0]) / s, 0.25 * s, (m[:, 1, 2] + m[:, 2, 1]) / s], axis=1
    )
    s = np.sqrt(np.maximum(1.0 + m[:, 2, 2] - m[:, 0, 0] - m[:, 1, 1], 1e-300)) * 2.0
    qz = np.stack(
        [(m[:, 1, 0] - m[:, 0, 1]) / s, (m[:, 0, 2] + m[:, 2, 0]) / s, (m[:, 1, 2] + m[:, 2, 1]) / s, 0.25 * s], axis=1
    )
    for case, val in enumerate((qw, qx, qy, qz)):
        sel = k == case
        q[sel] = val[sel]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def quat_slerp(q0, q1, t) -> np.ndarray:
    """Spherical linear interpolation from ``q0`` (t=0) to ``q1`` (t=1) along the short arc.

    ``q0``, ``q1`` are ``(..., 4)``, ``t`` broadcasts against their leading shape.  Nearly
    identical rotations fall back to normalized linear interpolation.
    """
    q0 = quat_normalize(q0, where="q0")
    q1 = quat_normalize(q1, where="q1")
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    small = sin_theta < 1e-9
    safe = np.where(small, 1.0, sin_theta)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(small, t, np.sin(t * theta) / safe)
    return quat_normalize(w0 * q0 + w1 * q1)


# --------------------------------------------------------------------------- poses


def pose_validate(T, *, where: str | None = None) -> np.ndarray:
    """Check poses ``(..., 4, 4)``: finite, last row ``[0, 0, 0, 1]``; returns float64."""
    T = np.asarray(T, dtype=np.float64)
    label = where or "pose"
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise GeometryError(f"{label}: expected shape (..., 4, 4), got {T.shape}")
    flat = T.reshape(-1, 4, 4)
    bad = ~np.isfinite(flat).all(axis=(1, 2))
    if bad.any():
        i = int(np.argmax(bad))
        raise GeometryError(f"{label}: non-finite pose (row {i}); expected finite values", index=i)
    bad = ~np.all(np.abs(flat[:, 3] - [0.0, 0.0, 0.0, 1.0]) < 1e-9, axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise GeometryError(f"{label}: last row {flat[i, 3].tolist()} (row {i}); expected [0, 0, 0, 1]", index=i)
    return T


def pose_from_quat_trans(q, t) -> np.ndarray:
    """Poses ``(..., 4, 4)`` from quaternions ``(..., 4)`` (w, x, y, z) and translations ``(..., 3)``."""
    R = quat_to_rotmat(q)
    t = np.asarray(t, dtype=np.float64)
    if t.shape[-1:] != (3,):
        raise GeometryError(f"translation: expected shape (..., 3), got {t.shape}")
    if not np.isfinite(t).all():
        raise GeometryError("translation: non-finite values; expected finite metres")
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def pose_to_quat_trans(T) -> tuple[np.ndarray, np.ndarray]:
    """Split poses ``(..., 4, 4)`` into unit quaternions ``(..., 4)`` (w >= 0) and translations."""
    T = pose_validate(T)
    return rotmat_to_quat(T[..., :3, :3]), T[..., :3, 3].copy()


def pose_inverse(T) -> np.ndarray:
    """Inverse of rigid poses ``(..., 4, 4)``: ``[R^T, -R^T t]`` (``T_cw`` from ``T_wc``)."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def pose_compose(A, B) -> np.ndarray:
    """Composition ``A @ B`` of poses ``(..., 4, 4)`` (apply ``B`` first), broadcast."""
    return np.matmul(np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64))


def pose_interpolate(T0, T1, t) -> np.ndarray:
    """Interpolate poses: slerp of the rotation, linear in the translation.

    ``t`` = 0 gives ``T0``, 1 gives ``T1``; ``t`` broadcasts against the poses' leading shape.
    """
    q0, p0 = pose_to_quat_trans(T0)
    q1, p1 = pose_to_quat_trans(T1)
    t = np.asarray(t, dtype=np.float64)
    q = quat_slerp(q0, q1, t)
    p = p0 + t[..., None] * (p1 - p0)
    return pose_from_quat_trans(q, p)


def euler_to_rotmat(roll, pitch, yaw) -> np.ndarray:
    """Rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` ``(..., 3, 3)``; angles in radians, broadcast."""
    roll, pitch, yaw = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (roll, pitch, yaw)))
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    R = np.empty(roll.shape + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def rotmat_to_euler(R) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(roll, pitch, yaw) in radians of ``R = Rz(yaw) Ry(pitch) Rx(roll)``; pitch in [-pi/2, pi/2].

    At gimbal lock (|pitch| = pi/2) roll is set to 0 and the whole rotation about z goes
    into yaw.
    """
    R = np.asarray(R, dtype=np.float64)
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    lock = np.abs(R[..., 2, 0]) > 1.0 - 1e-12
    roll = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    yaw = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    return roll, pitch, yaw


# --------------------------------------------------------------------------- camera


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


# --------------------------------------------------------------------------- eq. 5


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


@nb.njit(cache=True, parallel=True, fastmath=True)
def _transform_points_kernel(T, p, out):  # pragma: no cover - compiled
    K = T.shape[0]
    N = p.shape[0]
    for k in nb.prange(K):
        r00 = np.float32(T[k, 0, 0])
        r01 = np.float32(T[k, 0, 1])
        r02 = np.float32(T[k, 0, 2])
        r10 = np.float32(T[k, 1, 0])
        r11 = np.float32(T[k, 1, 1])
        r12 = np.float32(T[k, 1, 2])
        r20 = np.float32(T[k, 2, 0])
        r21 = np.float32(T[k, 2, 1])
        r22 = np.float32(T[k, 2, 2])
        t0 = np.float32(T[k, 0, 3])
        t1 = np.float32(T[k, 1, 3])
        t2 = np.float32(T[k, 2, 3])
        for i in range(N):
            x = p[i, 0]
            y = p[i, 1]
            z = p[i, 2]
            out[k, i, 0] = r00 * x + r01 * y + r02 * z + t0
            out[k, i, 1] = r10 * x + r11 * y + r12 * z + t1
            out[k, i, 2] = r20 * x + r21 * y + r22 * z + t2


def transform_points(T_wc, points_cam, out: np.ndarray | None = None) -> np.ndarray:
    """Eq. 5b: camera-frame points to the world frame for ``K`` poses at once.

    ``C_w = R_wc C_c + t_wc`` for every pose (the paper writes it with ``R_cw^-1`` and
    ``T_cw``); this is the inner loop of the particle filter (one pose per particle).

    Parameters
    ----------
    T_wc : array_like, shape (K, 4, 4) or (4, 4)
        Camera-to-world poses.
    points_cam : array_like, shape (N, 3)
        Camera-frame points (float32 is used without a copy).
    out : numpy.ndarray, float32, shape (K, N, 3), optional
        Pre-allocated output (reused across frames in a hot loop).

    Returns
    -------
    numpy.ndarray, float32, shape (K, N, 3)
        World-frame points (``(N, 3)`` if ``T_wc`` was a single ``(4, 4)`` pose).
    """
    T = np.asarray(T_wc, dtype=np.float64)
    single = T.ndim == 2
    if single:
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise GeometryError(f"transform_points: T_wc must be (K, 4, 4), got {np.shape(T_wc)}")
    p = np.ascontiguousarray(points_cam, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise GeometryError(f"transform_points: points must be (N, 3), got {p.shape}")
    shape = (T.shape[0], p.shape[0], 3)
    if out is None:
        out = np.empty(shape, dtype=np.float32)
    elif out.shape != shape or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise GeometryError(
            f"transform_points: out must be a C-contiguous float32 {shape} array, got {out.dtype} {out.shape}"
        )
    _transform_points_kernel(np.ascontiguousarray(T), p, out)
    return out[0] if single else out


def depth_to_world(
    depth_m, camera: PinholeCamera, T_wc, *, mode: str = "all", stride: int = 1, n: int | None = None, rng=None
) -> np.ndarray:
    """Eq. 5 end to end: select pixels, back-project (5a) and transform (5b) for ``K`` poses.

    Returns float32 ``(K, N, 3)`` (or ``(N, 3)`` for one ``(4, 4)`` pose).
    """
    v, u = select_pixels(depth_m, mode=mode, stride=stride, n=n, rng=rng)
    return transform_points(T_wc, backproject(depth_m, camera, v, u))
