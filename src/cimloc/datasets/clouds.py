"""Reading a point cloud file of any supported format, chosen by its extension.

The dispatcher sits above the format readers (:mod:`~cimloc.datasets.ply`,
:mod:`~cimloc.datasets.pcd`), which sit above the containers
(:mod:`~cimloc.datasets.pointcloud`), so no module imports one that imports it back.
"""

from __future__ import annotations

import os
from pathlib import Path

from cimloc.datasets.errors import DatasetError
from cimloc.datasets.pcd import read_pcd
from cimloc.datasets.ply import read_ply
from cimloc.datasets.pointcloud import PointCloud

#: Reader of each supported file extension (lower case).
CLOUD_READERS = {".ply": read_ply, ".pcd": read_pcd}


def read_point_cloud(path: str | os.PathLike) -> PointCloud:
    """Read a point cloud by file extension: ``.ply`` (ascii/binary) or ``.pcd`` (ascii/binary)."""
    path = Path(path)
    reader = CLOUD_READERS.get(path.suffix.lower())
    if reader is None:
        raise DatasetError(f"unknown point cloud extension {path.suffix!r}; expected .ply or .pcd", path=path)
    return reader(path)
