"""Rigid-body geometry: rotations, SE(3) poses, the pinhole camera and eq. 5.

Modules: :mod:`~cimloc.geometry.rotations` (quaternions (w, x, y, z), rotation matrices,
rotation vectors, Euler angles), :mod:`~cimloc.geometry.poses` (4x4 poses ``T_wc``, their
algebra, eq. 5b), :mod:`~cimloc.geometry.camera` (the pinhole camera, eq. 5a) and
:mod:`~cimloc.geometry.errors` (:class:`GeometryError`).  Every public name (each module's ``__all__``) is
re-exported here, so ``from cimloc.geometry import X`` works for all of them.
"""

from cimloc.lazy import OWN_ALL, lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "cimloc.geometry.errors": ("GeometryError",),
        "cimloc.geometry.rotations": OWN_ALL,
        "cimloc.geometry.poses": OWN_ALL,
        "cimloc.geometry.camera": OWN_ALL,
    },
)
