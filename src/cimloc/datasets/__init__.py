"""Datasets: readers and writers, the procedural default scene, depth rendering and sensor noise.

Modules: :mod:`~cimloc.datasets.pointcloud` (PointCloud, TriangleMesh, voxel grid),
:mod:`~cimloc.datasets.ply` / :mod:`~cimloc.datasets.pcd` (cloud files),
:mod:`~cimloc.datasets.clouds` (``read_point_cloud`` by extension),
:mod:`~cimloc.datasets.trajectories` (``.pose``, TUM, ``trajectory.log``),
:mod:`~cimloc.datasets.depth_png`, :mod:`~cimloc.datasets.intrinsics` (Open3D JSON),
:mod:`~cimloc.datasets.sequence` (Frame, Sequence), :mod:`~cimloc.datasets.layouts`
(RGB-D Scenes v2, TUM, Open3D folders), :mod:`~cimloc.datasets.fusion`,
:mod:`~cimloc.datasets.rosbag` (ROS bags), :mod:`~cimloc.datasets.procedural`, :mod:`~cimloc.datasets.rendering`,
:mod:`~cimloc.datasets.raycast` (the compiled mesh ray caster), :mod:`~cimloc.datasets.noise`.
"""

from cimloc.datasets.clouds import read_point_cloud
from cimloc.datasets.depth_png import read_depth_png, write_depth_png
from cimloc.datasets.errors import DatasetError
from cimloc.datasets.fusion import fuse_frames
from cimloc.datasets.intrinsics import read_open3d_intrinsics, write_open3d_intrinsics
from cimloc.datasets.layouts import (
    frame_timestamps,
    open_open3d,
    open_rgbd_scenes,
    open_sequence,
    open_tum,
    read_scene_pair,
    write_tum_sequence,
)
from cimloc.datasets.noise import kinect_axial_sigma, kinect_noise
from cimloc.datasets.pcd import read_pcd
from cimloc.datasets.ply import read_ply, write_mesh_ply, write_ply
from cimloc.datasets.pointcloud import PointCloud, TriangleMesh, voxel_downsample
from cimloc.datasets.procedural import ProceduralScene, SceneObject, procedural_scene, sample_mesh_surface
from cimloc.datasets.rendering import (
    MeshRaycaster,
    RenderedSequence,
    SurfelSplatter,
    render_cloud_depth,
    render_mesh_depth,
    surfel_radii,
)
from cimloc.datasets.sequence import FileSequence, Frame, MemorySequence, Sequence
from cimloc.datasets.trajectories import (
    associate_timestamps,
    read_open3d_trajectory_log,
    read_rgbd_scenes_poses,
    read_tum_trajectory,
    write_open3d_trajectory_log,
    write_rgbd_scenes_poses,
    write_tum_trajectory,
)

__all__ = [
    "DatasetError",
    "PointCloud",
    "TriangleMesh",
    "read_point_cloud",
    "read_ply",
    "read_pcd",
    "write_ply",
    "write_mesh_ply",
    "voxel_downsample",
    "read_rgbd_scenes_poses",
    "write_rgbd_scenes_poses",
    "read_tum_trajectory",
    "write_tum_trajectory",
    "read_open3d_trajectory_log",
    "write_open3d_trajectory_log",
    "associate_timestamps",
    "read_depth_png",
    "write_depth_png",
    "read_open3d_intrinsics",
    "write_open3d_intrinsics",
    "Frame",
    "Sequence",
    "FileSequence",
    "MemorySequence",
    "RenderedSequence",
    "open_sequence",
    "open_rgbd_scenes",
    "open_tum",
    "open_open3d",
    "read_scene_pair",
    "frame_timestamps",
    "write_tum_sequence",
    "fuse_frames",
    "ProceduralScene",
    "SceneObject",
    "procedural_scene",
    "sample_mesh_surface",
    "MeshRaycaster",
    "SurfelSplatter",
    "render_mesh_depth",
    "render_cloud_depth",
    "surfel_radii",
    "kinect_noise",
    "kinect_axial_sigma",
]
