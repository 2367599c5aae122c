"""The input checks of the maps layer: training or query points, sample weights and HMGM widths."""

from __future__ import annotations

import numpy as np

from cimloc.maps.errors import MapError

__all__ = ["check_points", "check_weights", "check_widths"]


def check_points(points, *, field: str = "points", min_points: int = 1) -> np.ndarray:
    """Return ``points`` as a C-contiguous (P, 3) float64 array or raise :class:`MapError`.

    Rejects non-(P, 3) shapes, NaN/inf values and fewer than ``min_points`` points, with a
    message carrying the shape, the first bad row or the counts.
    """
    try:
        X = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MapError(f"expected a (P, 3) array of floats ({exc})", field=field) from None
    if X.ndim != 2 or X.shape[1] != 3:
        raise MapError(f"expected a (P, 3) array of 3D points, got shape {X.shape}", field=field)
    if X.shape[0] < min_points:
        raise MapError(f"expected at least {min_points} points, got {X.shape[0]}", field=field)
    bad = ~np.isfinite(X).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise MapError(f"{int(bad.sum())} points are not finite (first: row {i} = {X[i].tolist()})", field=field)
    return np.ascontiguousarray(X)


def check_weights(sample_weight, n: int) -> np.ndarray:
    """Return sample weights as (n,) float64 (ones when None) or raise :class:`MapError`."""
    if sample_weight is None:
        return np.ones(n)
    w = np.asarray(sample_weight, dtype=np.float64)
    if w.shape != (n,):
        raise MapError(f"expected {n} weights, got shape {w.shape}", field="sample_weight")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise MapError("weights must be finite and >= 0", field="sample_weight")
    if not w.sum() > 0:
        raise MapError("weights sum to zero", field="sample_weight")
    return np.ascontiguousarray(w)


def check_widths(value, name: str, m: int, positive: bool) -> np.ndarray:
    """Eq. 10 widths (m) as a (3,) or (M, 3) float64 array from a scalar, (3,) or (M, 3) ``value``, or raise."""
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(3, float(a))
    if a.shape not in ((3,), (m, 3)):
        raise MapError(f"{name} must be a scalar, a (3,) array or an ({m}, 3) array, got shape {a.shape}", field=name)
    ok = np.isfinite(a) & ((a > 0) if positive else (a >= 0))
    if not ok.all():
        raise MapError(
            f"{name} must be finite and {'> 0' if positive else '>= 0'} metres, got {a[~ok].ravel()[:3].tolist()}",
            field=name,
        )
    return a
