"""Kinect-like depth sensor noise for rendered frames (seeded)."""

from __future__ import annotations

import numpy as np

from cimloc.datasets.errors import DatasetError


def kinect_axial_sigma(depth_m) -> np.ndarray:
    """Axial noise standard deviation of a Kinect v1 in metres: ``0.0012 + 0.0019 (z - 0.4)^2``.

    The model of Nguyen, Izadi and Lovell (3DIMPACT 2012) for surfaces facing the sensor;
    about 1.5 mm at 0.5 m, 5 mm at 1.5 m and 2 cm at 3.5 m.
    """
    z = np.asarray(depth_m, dtype=np.float64)
    return 0.0012 + 0.0019 * (z - 0.4) ** 2


def kinect_noise(
    depth_m,
    rng: np.random.Generator | int,
    *,
    depth_unit_m: float = 0.001,
    dropout: float = 0.01,
    min_range_m: float = 0.5,
    max_range_m: float = 8.0,
) -> np.ndarray:
    """Corrupt an ideal depth image like a Kinect: Gaussian axial noise, quantization, dropouts, range.

    Parameters
    ----------
    depth_m : array_like, shape (H, W)
        Ideal depth in metres, 0 = no surface.
    rng : numpy.random.Generator or int
        Random source (or seed).
    depth_unit_m : float
        Sensor depth unit; values are rounded to multiples of it (1 mm for RGB-D Scenes v2).
    dropout : float
        Probability that a pixel returns nothing, independently per pixel.
    min_range_m, max_range_m : float
        Returns nearer or farther than these are dropped (0).

    Returns
    -------
    numpy.ndarray, float32, shape (H, W)
        Noisy depth in metres, 0 = no return.
    """
    if not 0.0 <= dropout <= 1.0:
        raise DatasetError(f"dropout = {dropout!r}; expected a probability in [0, 1]", field="dropout")
    if not (depth_unit_m > 0 and 0 <= min_range_m < max_range_m):
        raise DatasetError(
            f"depth unit {depth_unit_m!r} m, range [{min_range_m!r}, {max_range_m!r}] m; expected a "
            "positive unit and min < max",
            field="depth_unit_m",
        )
    rng = np.random.default_rng(rng)
    z = np.asarray(depth_m, dtype=np.float64)
    valid = np.isfinite(z) & (z > 0)
    noisy = z + rng.standard_normal(z.shape) * kinect_axial_sigma(z)
    noisy = np.round(noisy / depth_unit_m) * depth_unit_m
    keep = valid & (noisy >= min_range_m) & (noisy <= max_range_m) & (rng.random(z.shape) >= dropout)
    return np.where(keep, noisy, 0.0).astype(np.float32)
