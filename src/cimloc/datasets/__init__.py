"""Datasets: readers and writers, the procedural default scene, depth rendering and sensor noise.

Modules: :mod:`~cimloc.datasets.pointcloud` (PointCloud, TriangleMesh, voxel grid),
:mod:`~cimloc.datasets.ply` / :mod:`~cimloc.datasets.pcd` (cloud files),
:mod:`~cimloc.datasets.clouds` (``read_point_cloud`` by extension),
:mod:`~cimloc.datasets.trajectories` (``.pose``, TUM, ``trajectory.log``),
:mod:`~cimloc.datasets.depth_png`, :mod:`~cimloc.datasets.intrinsics` (Open3D JSON),
:mod:`~cimloc.datasets.sequence` (Frame, Sequence), :mod:`~cimloc.datasets.layouts`
(the table of layouts), :mod:`~cimloc.datasets.folders` (RGB-D Scenes v2, TUM, Open3D
folders), :mod:`~cimloc.datasets.fusion`, :mod:`~cimloc.datasets.normals` and
:mod:`~cimloc.datasets.scene_frame` (plane directions, gravity and the map frame),
:mod:`~cimloc.datasets.rosbag` (ROS bags), :mod:`~cimloc.datasets.procedural`,
:mod:`~cimloc.datasets.rendering` (meshes, rendered sequences), :mod:`~cimloc.datasets.splatting`
(clouds), :mod:`~cimloc.datasets.raycast` (the compiled mesh ray caster), :mod:`~cimloc.datasets.noise`.
"""

from cimloc.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "cimloc.datasets.errors": ("DatasetError",),
        "cimloc.datasets.pointcloud": ("PointCloud", "TriangleMesh", "voxel_downsample"),
        "cimloc.datasets.clouds": ("read_point_cloud",),
        "cimloc.datasets.ply": ("read_ply", "write_ply", "write_mesh_ply"),
        "cimloc.datasets.pcd": ("read_pcd",),
        "cimloc.datasets.trajectories": (
            "read_rgbd_scenes_poses",
            "write_rgbd_scenes_poses",
            "read_tum_trajectory",
            "write_tum_trajectory",
            "read_open3d_trajectory_log",
            "write_open3d_trajectory_log",
            "associate_timestamps",
        ),
        "cimloc.datasets.depth_png": ("read_depth_png", "write_depth_png"),
        "cimloc.datasets.intrinsics": ("read_open3d_intrinsics", "write_open3d_intrinsics"),
        "cimloc.datasets.sequence": ("Frame", "Sequence", "FileSequence", "MemorySequence"),
        "cimloc.datasets.rendering": ("RenderedSequence", "MeshRaycaster", "render_mesh_depth"),
        "cimloc.datasets.splatting": ("SurfelSplatter", "render_cloud_depth", "surfel_radii"),
        "cimloc.datasets.layouts": ("open_sequence",),
        "cimloc.datasets.folders": (
            "open_rgbd_scenes",
            "open_tum",
            "open_open3d",
            "read_scene_pair",
            "frame_timestamps",
            "write_tum_sequence",
        ),
        "cimloc.datasets.fusion": ("fuse_frames",),
        "cimloc.datasets.procedural": ("ProceduralScene", "SceneObject", "procedural_scene", "sample_mesh_surface"),
        "cimloc.datasets.noise": ("kinect_noise", "kinect_axial_sigma"),
    },
)
