"""In-memory geometry containers: point clouds (with optional normals), triangle meshes, the voxel grid."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cimloc.datasets.errors import DatasetError


@dataclass(frozen=True)
class PointCloud:
    """A point cloud in metres.

    Parameters
    ----------
    points : numpy.ndarray, float64, shape (N, 3)
    normals : numpy.ndarray, float64, shape (N, 3), optional
        Unit surface normals (needed for surfel rendering), or ``None``.
    """

    points: np.ndarray
    normals: np.ndarray | None = None

    def __post_init__(self):
        p = np.ascontiguousarray(self.points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise DatasetError(f"expected (N, 3) points, got shape {p.shape}", field="points")
        object.__setattr__(self, "points", p)
        if self.normals is not None:
            n = np.ascontiguousarray(self.normals, dtype=np.float64)
            if n.shape != p.shape:
                raise DatasetError(f"expected normals of shape {p.shape}, got {n.shape}", field="normals")
            object.__setattr__(self, "normals", n)

    def __len__(self) -> int:
        return self.points.shape[0]

    @property
    def bounds(self) -> np.ndarray:
        """Axis-aligned bounding box ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` in metres."""
        if len(self) == 0:
            raise DatasetError("an empty point cloud has no bounds", field="points")
        return np.stack([self.points.min(axis=0), self.points.max(axis=0)])


@dataclass(frozen=True)
class TriangleMesh:
    """A triangle mesh: ``vertices`` float64 (V, 3) in metres, ``triangles`` int32 (T, 3)."""

    vertices: np.ndarray
    triangles: np.ndarray

    def __post_init__(self):
        v = np.ascontiguousarray(self.vertices, dtype=np.float64)
        t = np.ascontiguousarray(self.triangles, dtype=np.int32)
        if v.ndim != 2 or v.shape[1] != 3:
            raise DatasetError(f"expected (V, 3) vertices, got shape {v.shape}", field="vertices")
        if t.ndim != 2 or t.shape[1] != 3:
            raise DatasetError(f"expected (T, 3) triangles, got shape {t.shape}", field="triangles")
        if t.size and (t.min() < 0 or t.max() >= v.shape[0]):
            raise DatasetError(
                f"triangle indices span [{t.min()}, {t.max()}]; expected [0, {v.shape[0] - 1}]", field="triangles"
            )
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "triangles", t)

    def triangle_normals(self) -> np.ndarray:
        """Unit normals ``(T, 3)`` by the right-hand rule on ``(v0, v1, v2)``."""
        a, b, c = (self.vertices[self.triangles[:, k]] for k in range(3))
        n = np.cross(b - a, c - a)
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    def triangle_areas(self) -> np.ndarray:
        """Areas ``(T,)`` in square metres."""
        a, b, c = (self.vertices[self.triangles[:, k]] for k in range(3))
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def voxel_downsample(points, voxel_m: float, normals=None) -> PointCloud:
    """Average the points (and normals) falling in each cube of side ``voxel_m`` metres.

    Returns a :class:`PointCloud` with one point per occupied voxel, ordered by voxel key.
    """
    p = np.asarray(points, dtype=np.float64)
    if not (np.isfinite(voxel_m) and voxel_m > 0):
        raise DatasetError(f"voxel size {voxel_m!r}; expected a positive number of metres", field="voxel_m")
    if p.shape[0] == 0:
        return PointCloud(np.zeros((0, 3)), None if normals is None else np.zeros((0, 3)))
    keys = np.floor(p / voxel_m).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    m = counts.size

    def mean(a):
        return np.stack([np.bincount(inv, weights=a[:, k], minlength=m) for k in range(3)], axis=1) / counts[:, None]

    out_n = None
    if normals is not None:
        out_n = mean(np.asarray(normals, dtype=np.float64))
        out_n /= np.maximum(np.linalg.norm(out_n, axis=1, keepdims=True), 1e-12)
    return PointCloud(mean(p), out_n)
