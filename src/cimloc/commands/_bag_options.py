"""The ROS bag options that ``cimloc map`` and ``cimloc localize`` share (topics and tf frames)."""

from __future__ import annotations

from cimloc.errors import InputError


def add_bag_options(p) -> None:
    """Add ``--depth-topic``, ``--camera-info-topic``, ``--pose-topic``, ``--odometry-topic``, ``--tf-frames``."""
    g = p.add_argument_group("ROS bags (--format rosbag; a topic left out is found by its message type)")
    g.add_argument("--depth-topic", default=None, help="sensor_msgs/Image depth topic (16UC1 mm or 32FC1 m)")
    g.add_argument("--camera-info-topic", default=None, help="sensor_msgs/CameraInfo topic of the intrinsics")
    g.add_argument("--pose-topic", default=None, help="geometry_msgs/PoseStamped ground-truth camera pose topic")
    g.add_argument("--odometry-topic", default=None, help="nav_msgs/Odometry topic (the control input of --odometry)")
    g.add_argument(
        "--tf-frames",
        default=None,
        metavar="PARENT,CHILD",
        help="ground truth from /tf: CHILD's pose in PARENT (default: the tree's top and the depth frame)",
    )


def bag_options(args, path) -> dict:
    """The :func:`cimloc.datasets.rosbag.open_rosbag` keywords the user gave, for a bag at ``path``.

    Empty for another layout, where any of these options is an error.
    """
    from cimloc.datasets.rosbag import is_rosbag

    kw = {}
    for name in ("depth_topic", "camera_info_topic", "pose_topic", "odometry_topic"):
        if getattr(args, name, None) is not None:
            kw[name] = getattr(args, name)
    if getattr(args, "tf_frames", None) is not None:
        frames = [f.strip() for f in args.tf_frames.split(",")]
        if len(frames) != 2 or not all(frames):
            raise InputError(f"{args.tf_frames!r}; expected PARENT,CHILD (two frame names)", field="--tf-frames")
        kw["tf_frames"] = tuple(frames)
    if args.format == "rosbag" or (args.format is None and is_rosbag(path)):
        return kw
    if kw:
        flag = "--" + next(iter(kw)).replace("_", "-")
        raise InputError(f"only for ROS bags; {path} is not a bag (.bag, .db3, .mcap or a rosbag2 folder)", field=flag)
    return kw
