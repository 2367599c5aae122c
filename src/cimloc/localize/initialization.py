"""Initial particle sets: global (uniform over the map's free space) and local (around a known pose).

Global localization (Sec. IV: "particles uniformly distributed throughout the map") draws
positions uniformly over the map's bounding box, rejecting those closer than a clearance
to the map's surface (the camera flies in free space), and orientations either fully
uniform on SO(3) or, as a drone's IMU gives them, with roll and pitch fixed by a measured
gravity direction (plus noise) and yaw uniform.  Local localization draws Gaussian
deviations around a known initial pose.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from cimloc.errors import InputError
from cimloc.geometry.poses import pose_to_quat_trans
from cimloc.geometry.rotations import (
    quat_align_vectors,
    quat_from_rotvec,
    quat_multiply,
    quat_normalize,
    quat_to_rotmat,
)
from cimloc.localize.particles import ParticleSet


class InitializationError(InputError):
    """Bad bounds, spreads, gravity vectors, or a free space too small to sample from."""


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if v.shape[-1:] != (3,) or not np.isfinite(v).all() or np.any(n < 1e-12):
        raise InitializationError(f"{name} must be a finite non-zero 3-vector, got {v.tolist()}", field=name)
    return v / n


def uniform_quaternions(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` rotations uniform on SO(3) (normalized 4-D Gaussians), ``(n, 4)`` (w, x, y, z)."""
    return quat_normalize(rng.normal(size=(n, 4)))


def simulate_imu_gravity(
    T_wc: np.ndarray, gravity_world: np.ndarray, sigma_rad: float, rng: np.random.Generator
) -> np.ndarray:
    """What a drone's accelerometer reports at rest: gravity in the camera frame, tilted by noise.

    Parameters
    ----------
    T_wc : (4, 4) true camera-to-world pose.
    gravity_world : (3,) direction of gravity in the world frame (unit or not).
    sigma_rad : standard deviation of the tilt error about each axis, radians
        (a MEMS IMU at rest: about 0.01-0.02 rad).
    rng : random source.

    Returns
    -------
    (3,) unit gravity direction in the camera frame.
    """
    g_w = _unit(gravity_world, "gravity_world")
    R = np.asarray(T_wc, dtype=np.float64)[:3, :3]
    g_c = R.T @ g_w
    tilt = quat_from_rotvec(rng.normal(0.0, sigma_rad, 3))
    return quat_to_rotmat(tilt) @ g_c


def gravity_aligned_quaternions(
    n: int, gravity_camera: np.ndarray, gravity_world: np.ndarray, tilt_sigma_rad: float, rng: np.random.Generator
) -> np.ndarray:
    """Orientations whose roll and pitch agree with a measured gravity, yaw uniform.

    Each particle's camera-frame gravity is the measurement tilted by ``N(0, tilt_sigma^2)``
    per axis; its rotation maps that vector onto ``gravity_world`` and then turns by a
    uniform angle about ``gravity_world`` (the unobservable yaw).
    """
    g_c = _unit(gravity_camera, "gravity_camera")
    g_w = _unit(gravity_world, "gravity_world")
    tilt = quat_from_rotvec(rng.normal(0.0, tilt_sigma_rad, (n, 3)))
    g_c_noisy = np.einsum("kij,j->ki", quat_to_rotmat(tilt), g_c)
    q_align = quat_align_vectors(g_c_noisy, np.broadcast_to(g_w, (n, 3)))
    yaw = rng.uniform(-np.pi, np.pi, n)
    q_yaw = quat_from_rotvec(yaw[:, None] * g_w[None, :])
    return quat_normalize(quat_multiply(q_yaw, q_align))


class FreeSpace:
    """The flyable part of a map's bounding box: points at least ``clearance_m`` from the map.

    Parameters
    ----------
    bounds : (2, 3) array
        ``[min, max]`` corners of the space to sample, metres.
    surface_points : (M, 3) array, optional
        Points on the map's surfaces (a fused cloud or the mixture means).  Without them
        the whole box is free.
    clearance_m : float
        Minimum distance from ``surface_points`` of a free position (default 0.25 m: a depth
        camera sees nothing closer than about 0.4 m anyway).
    """

    def __init__(self, bounds: np.ndarray, surface_points: np.ndarray | None = None, clearance_m: float = 0.25):
        b = np.asarray(bounds, dtype=np.float64)
        if b.shape != (2, 3) or not np.isfinite(b).all() or np.any(b[1] <= b[0]):
            raise InitializationError(
                f"bounds must be finite [[xmin, ymin, zmin], [xmax, ymax, zmax]] with max > min, got {b.tolist()}",
                field="bounds",
            )
        if not (np.isfinite(clearance_m) and clearance_m >= 0):
            raise InitializationError(f"clearance_m = {clearance_m!r}; expected >= 0", field="clearance_m")
        self.bounds = b
        self.clearance_m = float(clearance_m)
        self._tree = None
        if surface_points is not None and clearance_m > 0:
            pts = np.asarray(surface_points, dtype=np.float64).reshape(-1, 3)
            if pts.shape[0]:
                self._tree = cKDTree(pts)

    @property
    def volume_m3(self) -> float:
        """Volume of the bounding box, cubic metres."""
        return float(np.prod(self.bounds[1] - self.bounds[0]))

    def contains(self, positions: np.ndarray) -> np.ndarray:
        """Boolean ``(K,)``: inside the box and at least the clearance away from the surface."""
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        inside = np.all((p >= self.bounds[0]) & (p <= self.bounds[1]), axis=1)
        if self._tree is not None:
            d, _ = self._tree.query(p, k=1, distance_upper_bound=self.clearance_m)
            inside &= ~(d < self.clearance_m)
        return inside

    def sample(self, n: int, rng: np.random.Generator, max_rounds: int = 50) -> np.ndarray:
        """``n`` positions ``(n, 3)`` uniform over the free space (rejection sampling)."""
        out = np.empty((0, 3))
        lo, hi = self.bounds
        for _ in range(max_rounds):
            need = n - out.shape[0]
            if need <= 0:
                break
            cand = rng.uniform(lo, hi, size=(max(2 * need, 64), 3))
            out = np.concatenate([out, cand[self.contains(cand)]])
        if out.shape[0] < n:
            raise InitializationError(
                f"free space too small: {out.shape[0]} of {n} positions found in "
                f"{max_rounds} rounds within bounds {self.bounds.tolist()} at "
                f"clearance {self.clearance_m} m",
                field="clearance_m",
            )
        return out[:n]


def global_particles(
    n: int,
    rng: np.random.Generator,
    free_space: FreeSpace,
    *,
    gravity_camera: np.ndarray | None = None,
    gravity_world: np.ndarray = (0.0, 1.0, 0.0),
    tilt_sigma_rad: float = 0.02,
) -> ParticleSet:
    """``n`` equally weighted particles uniform over ``free_space``.

    With ``gravity_camera`` (the IMU's gravity direction in the camera frame, e.g. from
    :func:`simulate_imu_gravity`) orientations are gravity-aligned with uniform yaw
    (:func:`gravity_aligned_quaternions`); without it they are uniform on SO(3) (fully
    uniform 6-DoF).  ``gravity_world`` defaults to +y, "down" for the first camera of
    RGB-D Scenes v2 (camera y points down).
    """
    if int(n) != n or n < 1:
        raise InitializationError(f"number of particles = {n!r}; expected a positive integer", field="n")
    n = int(n)
    pos = free_space.sample(n, rng)
    if gravity_camera is None:
        q = uniform_quaternions(n, rng)
    else:
        q = gravity_aligned_quaternions(
            n, gravity_camera, np.asarray(gravity_world, dtype=np.float64), tilt_sigma_rad, rng
        )
    return ParticleSet.uniform(pos, q)


def local_particles(
    n: int, rng: np.random.Generator, T_wc0: np.ndarray, *, sigma_pos_m: float = 0.03, sigma_rot_rad: float = 0.03
) -> ParticleSet:
    """``n`` particles around the known initial pose ``T_wc0``: ``N(0, sigma^2)`` per axis.

    The first particle is ``T_wc0`` itself.  Defaults: 3 cm and 0.03 rad (1.7 deg), the
    uncertainty of a pose handed over from a previous localization.
    """
    if int(n) != n or n < 1:
        raise InitializationError(f"number of particles = {n!r}; expected a positive integer", field="n")
    for name, v in (("sigma_pos_m", sigma_pos_m), ("sigma_rot_rad", sigma_rot_rad)):
        if not (np.isfinite(v) and v >= 0):
            raise InitializationError(f"{name} = {v!r}; expected >= 0", field=name)
    n = int(n)
    q0, t0 = pose_to_quat_trans(np.asarray(T_wc0, dtype=np.float64))
    dp = rng.normal(0.0, sigma_pos_m, (n, 3))
    dr = rng.normal(0.0, sigma_rot_rad, (n, 3))
    dp[0] = 0.0
    dr[0] = 0.0
    q = quat_multiply(q0[None, :], quat_from_rotvec(dr))
    return ParticleSet.uniform(t0[None, :] + dp, q)


__all__ = [
    "InitializationError",
    "FreeSpace",
    "uniform_quaternions",
    "simulate_imu_gravity",
    "gravity_aligned_quaternions",
    "global_particles",
    "local_particles",
]
