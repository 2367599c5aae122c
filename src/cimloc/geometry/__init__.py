"""Rigid-body geometry: rotations, SE(3) poses, the pinhole camera and eq. 5.

Modules: :mod:`~cimloc.geometry.rotations` (quaternions (w, x, y, z), rotation matrices,
rotation vectors, Euler angles), :mod:`~cimloc.geometry.poses` (4x4 poses ``T_wc``, their
algebra, eq. 5b), :mod:`~cimloc.geometry.camera` (the pinhole camera, eq. 5a) and
:mod:`~cimloc.geometry.errors` (:class:`GeometryError`).  Every public name is re-exported
here, so ``from cimloc.geometry import X`` works for all of them.
"""

from cimloc.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "cimloc.geometry.errors": ("GeometryError",),
        "cimloc.geometry.rotations": (
            "quat_validate",
            "quat_normalize",
            "quat_to_rotmat",
            "rotmat_to_quat",
            "quat_multiply",
            "quat_conjugate",
            "quat_weighted_mean",
            "quat_slerp",
            "quat_from_rotvec",
            "quat_to_rotvec",
            "quat_align_vectors",
            "euler_to_rotmat",
            "rotmat_to_euler",
        ),
        "cimloc.geometry.poses": (
            "pose_validate",
            "pose_from_rotmat_trans",
            "pose_from_quat_trans",
            "pose_to_quat_trans",
            "pose_to_xyz_rpy",
            "pose_inverse",
            "pose_compose",
            "pose_interpolate",
            "transform_points",
        ),
        "cimloc.geometry.camera": ("PinholeCamera", "select_pixels", "backproject", "project_points", "depth_to_world"),
    },
)
