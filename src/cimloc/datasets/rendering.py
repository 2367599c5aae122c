"""Depth rendering along a trajectory: meshes by ray casting, and the sequence of rendered frames.

Meshes are ray cast with Open3D's ``RaycastingScene`` (Embree BVH), the field's standard
tool for synthetic depth, when Open3D is installed; without it (it is an optional
dependency) with the compiled exact caster of :mod:`cimloc.datasets.raycast`, which gives
the same depths to float precision.

Point clouds are rendered by surfel splatting (:mod:`cimloc.datasets.splatting`);
:class:`RenderedSequence` renders either kind's frames on access.

All renderers return float32 ``(F, H, W)`` depth in metres (camera z), 0 = no surface.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np

from cimloc.datasets.errors import DatasetError
from cimloc.datasets.pointcloud import TriangleMesh
from cimloc.datasets.sequence import Sequence
from cimloc.geometry import PinholeCamera, pose_validate, transform_points


def pose_stack(T_wc) -> np.ndarray:
    """Camera-to-world poses ``(4, 4)`` or ``(..., 4, 4)``, checked, as one ``(F, 4, 4)`` stack."""
    T = pose_validate(T_wc, where="T_wc")
    return T[None] if T.ndim == 2 else T.reshape(-1, 4, 4)


# --------------------------------------------------------------------------- meshes


def open3d_available() -> bool:
    """Whether Open3D can be imported (it is an optional dependency: ``pip install 'cimloc[open3d]'``)."""
    import importlib.util

    return importlib.util.find_spec("open3d") is not None


class MeshRaycaster:
    """Ray caster of one triangle mesh, built once and reused per frame.

    ``backend="open3d"`` casts with Open3D's ``RaycastingScene`` (Embree), ``"numba"`` with
    :func:`cimloc.datasets.raycast.cast_depth` (the same depths to float precision, no Open3D
    needed); ``"auto"`` (the default) takes Open3D when it is installed.
    """

    def __init__(self, mesh: TriangleMesh, camera: PinholeCamera, backend: str = "auto"):
        if backend not in ("auto", "open3d", "numba"):
            raise DatasetError(f"unknown ray caster {backend!r}; expected auto, open3d or numba", field="backend")
        if backend == "auto":
            backend = "open3d" if open3d_available() else "numba"
        self.backend = backend
        self.camera = camera
        if backend == "numba":
            self._mesh = mesh
            return
        import open3d as o3d

        # Open3D loads an older TBB than numba accepts; numba then falls back to its other
        # threading layers, which is fine, but warns on every first parallel launch.
        warnings.filterwarnings("ignore", message=".*TBB threading layer.*")

        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.triangles.astype(np.uint32))
        )
        self._dirs_cam = camera.ray_directions().reshape(-1, 3).astype(np.float32)  # z = 1: t_hit is camera z
        self._o3d = o3d

    def render(self, T_wc) -> np.ndarray:
        """Depth ``(F, H, W)`` float32 of the mesh seen from poses ``(F, 4, 4)`` (or ``(4, 4)``)."""
        T = pose_stack(T_wc)
        if self.backend == "numba":
            from cimloc.datasets.raycast import cast_depth

            return cast_depth(self._mesh.vertices, self._mesh.triangles, self.camera, T)
        H, W = self.camera.shape
        out = np.empty((T.shape[0], H, W), dtype=np.float32)
        rays = np.empty((H * W, 6), dtype=np.float32)
        rot = T.copy()
        rot[:, :3, 3] = 0.0
        for f in range(T.shape[0]):
            rays[:, :3] = T[f, :3, 3]
            rays[:, 3:] = transform_points(rot[f], self._dirs_cam)  # R_wc d (numba; BLAS is slow for N x 3)
            t = self._scene.cast_rays(self._o3d.core.Tensor(rays))["t_hit"].numpy()
            out[f] = np.where(np.isfinite(t), t, 0.0).reshape(H, W)
        return out


def render_mesh_depth(mesh: TriangleMesh, camera: PinholeCamera, T_wc, backend: str = "auto") -> np.ndarray:
    """Ray-cast depth of a triangle mesh along poses ``T_wc`` ``(F, 4, 4)`` (``backend`` as in :class:`MeshRaycaster`).

    Returns
    -------
    numpy.ndarray, float32, shape (F, H, W)
        Camera-z depth in metres, 0 where a ray hits nothing.
    """
    return MeshRaycaster(mesh, camera, backend).render(T_wc)


# --------------------------------------------------------------------------- sequences


class RenderedSequence(Sequence):
    """A sequence whose depth frames are rendered on access, in chunks, optionally with sensor noise.

    Parameters
    ----------
    camera : PinholeCamera
    timestamps : array_like (F,)
    poses : array_like (F, 4, 4)
    render : callable
        ``render(T_wc (k, 4, 4)) -> (k, H, W)`` float32 depth (e.g. ``SurfelSplatter.render``).
    noise : callable, optional
        ``noise(depth_m, rng) -> depth_m`` (e.g. :func:`~cimloc.datasets.noise.kinect_noise`).
    seed : int
        Frame ``i`` gets the noise generator ``default_rng([seed, i])``, so a frame's noise does
        not depend on the order frames are read in.
    chunk : int
        Frames rendered per call of ``render`` (the last chunk is cached).
    """

    def __init__(
        self,
        camera: PinholeCamera,
        timestamps,
        poses,
        render: Callable[[np.ndarray], np.ndarray],
        noise: Callable | None = None,
        seed: int = 0,
        chunk: int = 16,
    ):
        super().__init__(camera, timestamps, poses)
        self._render = render
        self._noise = noise
        self.seed = int(seed)
        self.chunk = int(chunk)
        self._cache_start = -1
        self._cache: np.ndarray | None = None

    def _load_depth(self, i: int) -> np.ndarray:
        start = (i // self.chunk) * self.chunk
        if start != self._cache_start:
            self._cache = self._render(self.poses[start : start + self.chunk])
            self._cache_start = start
        d = self._cache[i - start]
        if self._noise is not None:
            d = self._noise(d, np.random.default_rng([self.seed, i]))
        return d
