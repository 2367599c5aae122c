"""Camera intrinsics files in Open3D's ``PinholeCameraIntrinsic`` JSON format.

``{"width": W, "height": H, "intrinsic_matrix": [fx, 0, 0, 0, fy, 0, cx, cy, 1]}``: the 3x3
matrix stored column-major, as ``open3d.io.write_pinhole_camera_intrinsic`` writes it.
The format carries no depth scale; it is passed separately (1000 for Redwood).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cimloc.datasets.errors import DatasetError
from cimloc.errors import InputError
from cimloc.fileio import read_json, write_json
from cimloc.geometry import GeometryError, PinholeCamera


def read_open3d_intrinsics(path: str | os.PathLike, depth_scale: float = 1000.0) -> PinholeCamera:
    """Read an Open3D intrinsics JSON into a :class:`PinholeCamera` with ``depth_scale``."""
    path = Path(path)
    try:
        obj = read_json(path)
    except InputError as exc:
        raise DatasetError(str(exc).split(": ", 1)[-1], path=path) from None
    for key in ("width", "height", "intrinsic_matrix"):
        if not isinstance(obj, dict) or key not in obj:
            raise DatasetError("missing; expected Open3D PinholeCameraIntrinsic JSON", path=path, field=key)
    m = np.asarray(obj["intrinsic_matrix"], dtype=np.float64) if isinstance(obj["intrinsic_matrix"], list) else None
    if m is None or m.size != 9:
        raise DatasetError(
            f"{obj['intrinsic_matrix']!r}; expected 9 numbers (3x3, column-major)", path=path, field="intrinsic_matrix"
        )
    K = m.reshape(3, 3).T
    try:
        return PinholeCamera(K[0, 0], K[1, 1], K[0, 2], K[1, 2], obj["width"], obj["height"], depth_scale)
    except GeometryError as exc:
        raise DatasetError(str(exc), path=path, field="intrinsic_matrix") from None


def write_open3d_intrinsics(path: str | os.PathLike, camera: PinholeCamera) -> Path:
    """Write ``camera`` as Open3D ``PinholeCameraIntrinsic`` JSON, atomically."""
    return write_json(
        path, {"width": camera.width, "height": camera.height, "intrinsic_matrix": camera.K.T.reshape(-1).tolist()}
    )
