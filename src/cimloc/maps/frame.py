"""The frame a map's points are in: its checks and its place in the map file's metadata.

A map fitted in a scene's own frame (``cimloc map``, :func:`cimloc.datasets.fusion.fuse_map_cloud`)
holds ``T_map_world``, the rigid transform from the dataset's world frame to the map frame,
and gravity in the world frame; the file's metadata stores them as ``map_frame =
{"T_map_world": 4x4 list, "gravity_world": [x, y, z] or null, "note": str}``.  A file without
``map_frame`` is a map in the world frame with unknown gravity.
"""

from __future__ import annotations

import numpy as np

from cimloc.maps.errors import MapError

#: Largest deviation of ``R R^T`` from the identity (and of ``det R`` from 1) of a rigid transform.
RIGID_TOL = 1e-6


def check_rigid(T, field: str = "T_map_world") -> np.ndarray:
    """``T`` as a (4, 4) float64 rigid transform (rotation, det +1, last row 0 0 0 1), or :class:`MapError`."""
    try:
        A = np.array(T, dtype=np.float64)
    except (TypeError, ValueError):
        raise MapError(f"expected a 4x4 matrix of numbers, got {T!r}", field=field) from None
    if A.shape != (4, 4) or not np.all(np.isfinite(A)):
        raise MapError(f"expected a finite 4x4 matrix, got shape {A.shape}", field=field)
    R = A[:3, :3]
    if (
        np.abs(R @ R.T - np.eye(3)).max() > RIGID_TOL
        or abs(np.linalg.det(R) - 1.0) > RIGID_TOL
        or np.any(A[3] != [0.0, 0.0, 0.0, 1.0])
    ):
        raise MapError("not a rigid transform (a rotation with det +1, last row 0 0 0 1)", field=field)
    return A


def check_direction(v, field: str = "gravity_world") -> np.ndarray:
    """``v`` as a unit (3,) float64 direction, or :class:`MapError` for a non-finite, zero or non-3D one."""
    try:
        a = np.array(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise MapError(f"expected a 3-vector of numbers, got {v!r}", field=field) from None
    n = float(np.linalg.norm(a)) if a.shape == (3,) and np.all(np.isfinite(a)) else 0.0
    if not n > 1e-12:
        raise MapError(f"expected a finite non-zero 3-vector, got {v!r}", field=field)
    return a / n


def frame_meta(T_map_world: np.ndarray, gravity_world: np.ndarray | None, note: str) -> dict:
    """The ``map_frame`` metadata entry (JSON: floats written exactly)."""
    return {
        "T_map_world": np.asarray(T_map_world, dtype=np.float64).tolist(),
        "gravity_world": None if gravity_world is None else np.asarray(gravity_world, dtype=np.float64).tolist(),
        "note": str(note),
    }


def read_frame_meta(meta: dict) -> tuple[np.ndarray, np.ndarray | None, str]:
    """``(T_map_world, gravity_world or None, note)`` from a map file's metadata (identity when absent)."""
    frame = meta.get("map_frame", {})
    if not isinstance(frame, dict):
        raise MapError(f"expected an object, got {frame!r}", field="map_frame")
    g = frame.get("gravity_world")
    return (
        check_rigid(frame.get("T_map_world", np.eye(4)), "map_frame.T_map_world"),
        None if g is None else check_direction(g, "map_frame.gravity_world"),
        str(frame.get("note", "")),
    )


__all__ = ["RIGID_TOL", "check_rigid", "check_direction", "frame_meta", "read_frame_meta"]
