"""Odometry sources: the control inputs ``u_t`` of eq. 4a, from a file, from the depth, or simulated.

A source is named by a string (``--odometry``, :data:`SOURCES` or a file path):

- ``"none"``: no control input; the motion model predicts alone;
- a TUM trajectory file (``timestamp tx ty tz qx qy qz qw``, e.g. visual-inertial or wheel
  odometry in its own frame): each depth frame's timestamp is associated with the file
  (:func:`associate_odometry`) and ``u_t`` is the relative motion between associated frames;
- ``"icp"``: frame-to-frame projective point-to-plane ICP on the depth alone (compiled,
  :func:`icp_odometry`); ``"icp-open3d"``: Open3D's point-to-plane ICP on voxelized clouds
  (:func:`open3d_icp_odometry`, needs the ``cimloc[open3d]`` extra);
- ``"recorded"``: the sequence's own odometry (a ROS bag's Odometry topic, ``sequence.odometry``);
- ``"simulated"``: the ground-truth increments corrupted once by a motion model's noise (needs
  the ground truth; for experiments only);
- ``"auto"`` (the bare ``--odometry`` flag): ``"recorded"`` where the sequence has odometry of
  its own, else ``"icp"``; never the ground truth, which only ``"simulated"`` names.

:func:`default_odometry` (``"icp"``) is the default of local tracking.

Only the relative motion between frames is used, so an odometry frame unrelated to the map
frame is fine.  A frame without a control input (no association, an ICP failure) gets
``None``: the motion model predicts it alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cimloc.errors import InputError
from cimloc.geometry.poses import pose_compose, pose_interpolate, pose_inverse

#: Named odometry sources (any other value is a TUM file path).
SOURCES = ("none", "icp", "icp-open3d", "recorded", "simulated", "auto")

#: Default largest time between a depth frame and the odometry samples it is matched to, seconds.
MAX_GAP_S = 0.02


class OdometryError(InputError):
    """An odometry source that cannot give control inputs (missing file, no overlap, no Open3D)."""


def source_label(source: str) -> str:
    """The name written to ``metrics.json`` (``odometry_source``): the source, or ``"file:PATH"``."""
    return source if source in SOURCES else f"file:{source}"


def default_odometry() -> str:
    """The default source of local tracking: ``"icp"``, from the depth alone (never the ground truth).

    The frames it cannot register fall back to the motion model alone.
    """
    return "icp"


def associate_odometry(
    frame_times: np.ndarray, odo_times: np.ndarray, odo_poses: np.ndarray, *, max_gap_s: float = MAX_GAP_S
) -> tuple[np.ndarray, np.ndarray]:
    """Odometry poses at the depth frames' times: ``(poses (F, 4, 4), found (F,) bool)``.

    A frame at time ``t`` between two odometry samples ``a <= t <= b`` that are both within
    ``max_gap_s`` of ``t`` gets the pose interpolated at ``t`` (slerp and linear); otherwise
    the nearest sample within ``max_gap_s``; otherwise nothing (``found`` False, pose NaN).
    """
    ft = np.asarray(frame_times, dtype=np.float64)
    order = np.argsort(odo_times, kind="stable")
    ot = np.asarray(odo_times, dtype=np.float64)[order]
    op = np.asarray(odo_poses, dtype=np.float64)[order]
    out = np.full((ft.size, 4, 4), np.nan)
    found = np.zeros(ft.size, dtype=bool)
    if ot.size == 0:
        return out, found
    j = np.searchsorted(ot, ft, side="right")  # ot[j-1] <= t < ot[j]
    for i, t in enumerate(ft):
        a, b = j[i] - 1, j[i]
        da = t - ot[a] if a >= 0 else np.inf
        db = ot[b] - t if b < ot.size else np.inf
        if da <= max_gap_s and db <= max_gap_s and ot[b] > ot[a]:
            out[i] = pose_interpolate(op[a], op[b], da / (ot[b] - ot[a]))
        elif min(da, db) <= max_gap_s:
            out[i] = op[a] if da <= db else op[b]
        else:
            continue
        found[i] = True
    return out, found


def increments(poses: np.ndarray, found: np.ndarray | None = None) -> list[np.ndarray | None]:
    """Controls ``u_t = O_{t-1}^-1 O_t`` of poses ``(F, 4, 4)``: ``None`` at ``t = 0`` and next to a missing pose."""
    P = np.asarray(poses, dtype=np.float64)
    ok = np.ones(len(P), dtype=bool) if found is None else np.asarray(found, dtype=bool)
    out: list[np.ndarray | None] = [None]
    for t in range(1, len(P)):
        out.append(pose_compose(pose_inverse(P[t - 1]), P[t]) if ok[t - 1] and ok[t] else None)
    return out


def tum_controls(path: str | Path, frame_times: np.ndarray, *, max_gap_s: float = MAX_GAP_S) -> list:
    """Control inputs from a TUM odometry file associated with the frames' timestamps.

    Raises :class:`OdometryError` naming the file when it is missing or when no frame
    associates (the message gives both time ranges and the gap).
    """
    from cimloc.datasets import read_tum_trajectory

    path = Path(path)
    if not path.is_file():
        raise OdometryError("odometry file not found (expected a TUM trajectory)", path=path, field="--odometry")
    t_odo, T_odo = read_tum_trajectory(path)
    poses, found = associate_odometry(frame_times, t_odo, T_odo, max_gap_s=max_gap_s)
    if not found.any():
        ft = np.asarray(frame_times, dtype=np.float64)
        raise OdometryError(
            f"no depth frame [{ft.min():.6f}, {ft.max():.6f}] s has an odometry sample "
            f"[{t_odo.min():.6f}, {t_odo.max():.6f}] s within {max_gap_s} s",
            path=path,
            field="--odometry",
        )
    return increments(poses, found)


def _open3d():
    try:
        import open3d as o3d
    except ImportError:
        raise OdometryError(
            "--odometry icp-open3d needs Open3D: pip install 'cimloc[open3d]'", field="--odometry"
        ) from None
    return o3d


def _depth_cloud(o3d, depth_m, camera, stride: int, voxel_m: float):
    from cimloc.geometry import backproject, select_pixels

    if depth_m is None:
        return None
    v, u = select_pixels(depth_m, mode="stride", stride=stride)
    if v.size < 30:
        return None
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(backproject(depth_m, camera, v, u).astype(np.float64)))
    pc = pc.voxel_down_sample(voxel_m)
    if len(pc.points) < 30:
        return None
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=4 * voxel_m, max_nn=30))
    pc.orient_normals_towards_camera_location(np.zeros(3))
    return pc


#: Voxel of the clouds ICP registers (m): with 2 cm at 160x120 and 3-5 m of Kinect-noised depth the
#: normals came from a handful of points and frame-to-frame ICP fell a quarter short of sideways
#: motion along the walls (docs/localization-outputs.md, odometry).
ICP_VOXEL_M = 0.03
#: Smallest share of the point-to-plane information along any direction of the pose
#: (:func:`pose_constraint`) for an ICP increment to be used; below it the scene seen fixes
#: some motion too little (a bare wall, a corridor, a wall seen at a slant, where a slide
#: and a turn trade off) and the motion model predicts the frame instead.  Scene 03's
#: frames give 0.03-0.09; the procedural flight's frames along one wall 0.002-0.006, where
#: ICP erred by 1-35 cm (0.02 and up where it erred by under 0.5 cm); docs/measurements.md
#: ("Local mode without ground-truth odometry") has the choice.
ICP_MIN_CONSTRAINT = 0.01


def pixel_stride(depth_m: np.ndarray, camera, voxel_m: float) -> int:
    """The pixel stride whose spacing at the frame's median valid depth is at most half a voxel (at least 1).

    The footprint of one pixel at depth ``z`` is ``z / f`` (``f`` the smaller focal length in
    pixels), so sampling every ``floor(voxel_m / 2 / footprint)``-th pixel loses nothing the
    voxel grid would keep, at any image size.
    """
    d = np.asarray(depth_m)
    valid = d[np.isfinite(d) & (d > 0)]
    if valid.size == 0:
        return 1
    footprint = float(np.median(valid)) / float(min(camera.fx, camera.fy))
    return max(1, int(0.5 * voxel_m / footprint))


def pose_constraint(points: np.ndarray, normals: np.ndarray) -> float:
    """How well point-to-plane matches fix the whole pose: the smallest eigenvalue of ``mean(J J^T)`` over its trace.

    ``points, normals (P, 3)`` are the matched target points and their unit normals.  A match
    constrains a small motion ``(omega, v)`` (rotation about the points' centroid ``c``,
    translation) by ``J . (omega, v)`` with ``J = ((p - c) x n / L, n)``, the point-to-plane
    Jacobian; ``L`` (the RMS distance of the points from ``c``) turns the rotation into the
    arc length it moves the points, so the value does not depend on units or on where the
    points lie.  It is the share of the information along the least constrained motion:
    0 for a plane, a sphere about its centre or a cylinder, and up to about 1/6 when every
    motion is fixed alike.
    """
    p = np.asarray(points, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    if p.shape[0] < 6:
        return 0.0
    d = p - p.mean(axis=0)
    L = float(np.sqrt(np.mean(np.sum(d * d, axis=1))))
    if not L > 0:
        return 0.0
    J = np.hstack([np.cross(d, n) / L, n])
    H = J.T @ J / J.shape[0]
    tr = float(np.trace(H))
    return float(np.linalg.eigvalsh(H)[0] / tr) if tr > 0 else 0.0


def icp_increment(
    o3d, source, target, init: np.ndarray, voxel_m: float, min_constraint: float = ICP_MIN_CONSTRAINT
) -> np.ndarray | None:
    """Point-to-plane ICP of ``source`` (frame t) onto ``target`` (frame t-1): ``u_t`` or ``None``.

    Coarse to fine: correspondences within ``8, 3, 1.5 voxel_m``.  ``None`` (the motion model
    then predicts the frame alone) when under a third of the source points find a partner at
    the finest scale, when the result is not finite, or when the matches constrain some
    motion less than ``min_constraint`` (:func:`pose_constraint`).
    """
    reg = o3d.pipelines.registration
    T = np.asarray(init, dtype=np.float64)
    est = reg.TransformationEstimationPointToPlane()
    res = None
    for k, iters in ((8.0, 30), (3.0, 30), (1.5, 50)):
        res = reg.registration_icp(source, target, k * voxel_m, T, est, reg.ICPConvergenceCriteria(max_iteration=iters))
        T = np.asarray(res.transformation)
    if res is None or res.fitness < 1.0 / 3.0 or not np.isfinite(T).all():
        return None
    if min_constraint > 0:
        pairs = np.asarray(res.correspondence_set)
        tgt = pairs[:, 1]
        if pose_constraint(np.asarray(target.points)[tgt], np.asarray(target.normals)[tgt]) < min_constraint:
            return None
    return T.copy()


def icp_odometry(sequence, F: int, *, min_fitness: float = 1.0 / 3.0) -> list:
    """Frame-to-frame odometry from the depth alone: projective point-to-plane ICP of each frame onto the previous one.

    Compiled and dependency-free (:func:`cimloc.localize.projective_icp.register`): each frame's
    vertex and normal maps, ICP from the previous increment (constant velocity), directions
    the scene does not constrain kept at that guess.  A frame with no depth, or whose final
    matches cover under ``min_fitness`` of its valid pixels, or a non-finite result, gets
    ``None`` (the motion model predicts it alone).
    """
    from cimloc.localize.projective_icp import depth_maps, register

    out: list[np.ndarray | None] = [None]
    cam = sequence.camera

    def maps(t):
        d = sequence[t].depth_m
        return None if d is None else depth_maps(d, cam)

    prev = maps(0)
    init = np.eye(4)
    for t in range(1, F):
        cur = maps(t)
        u = None
        if prev is not None and cur is not None and cur[2].any() and prev[2].any():
            T, fitness, _, _ = register(cur, prev, cam, init)
            if fitness >= min_fitness and np.isfinite(T).all():
                u = T
        out.append(u)
        init = init if u is None else u  # after a failed frame, the last registered motion
        prev = cur
    return out


def open3d_icp_odometry(
    sequence, F: int, *, stride: int | None = None, voxel_m: float = ICP_VOXEL_M, min_constraint=ICP_MIN_CONSTRAINT
) -> list:
    """Frame-to-frame odometry with Open3D's point-to-plane ICP (``--odometry icp-open3d``), for comparison.

    Each frame's valid pixels on a ``stride`` grid (default :func:`pixel_stride` of the first
    frame: no coarser than half a voxel at its median depth) are back-projected,
    voxel-downsampled (``voxel_m``) and given normals; ICP starts from the previous increment
    (constant velocity).  A frame ICP cannot register (:func:`icp_increment`) gets ``None``.
    Needs Open3D (the ``cimloc[open3d]`` extra); without it an :class:`OdometryError` says so.
    Open3D's threaded sums make the last digits differ from run to run.
    """
    o3d = _open3d()
    out: list[np.ndarray | None] = [None]
    first = sequence[0].depth_m
    if stride is None:
        stride = 1 if first is None else pixel_stride(first, sequence.camera, voxel_m)
    prev = _depth_cloud(o3d, first, sequence.camera, stride, voxel_m)
    init = np.eye(4)
    for t in range(1, F):
        cur = _depth_cloud(o3d, sequence[t].depth_m, sequence.camera, stride, voxel_m)
        u = None if prev is None or cur is None else icp_increment(o3d, cur, prev, init, voxel_m, min_constraint)
        out.append(u)
        init = init if u is None else u  # after a failed frame, the last registered motion
        prev = cur
    return out


def odometry_controls(source: str, sequence, F: int, *, seed: int = 0, max_gap_s: float = MAX_GAP_S):
    """Control inputs of the first ``F`` frames from ``source``: ``(controls, label)``.

    ``controls`` is ``None`` for ``"none"``, else a list of ``F`` entries, each a 4x4
    increment or ``None``; ``label`` is the ``odometry_source`` of ``metrics.json``.
    """
    if source == "none":
        return None, "none"
    recorded = getattr(sequence, "odometry", None)
    if source == "auto":
        source = "recorded" if recorded is not None else "icp"
    if source == "recorded":
        if recorded is None:
            raise OdometryError(
                "the sequence has no odometry of its own (a ROS bag needs --odometry-topic)", field="--odometry"
            )
        return increments(np.asarray(recorded, dtype=np.float64)[:F]), "recorded"
    if source == "simulated":
        return simulated_controls(sequence, F, np.random.default_rng([int(seed), 2])), "simulated"
    if source == "icp":
        return icp_odometry(sequence, F), "icp"
    if source == "icp-open3d":
        return open3d_icp_odometry(sequence, F), "icp-open3d"
    times = np.array([sequence[i].timestamp for i in range(F)], dtype=np.float64)
    return tum_controls(source, times, max_gap_s=max_gap_s), source_label(source)


def simulated_controls(sequence, F: int, rng: np.random.Generator) -> list:
    """Control inputs from the ground truth: its increments corrupted once by :class:`NoisyOdometry`'s noise."""
    from cimloc.localize.motion import NoisyOdometry
    from cimloc.localize.particles import ParticleSet

    poses = getattr(sequence, "poses", None)
    if poses is None:
        raise OdometryError("simulated odometry needs the sequence's ground-truth poses", field="--odometry")
    T = np.asarray(poses[:F], dtype=np.float64)
    model = NoisyOdometry()
    u = increments(T)
    out: list[np.ndarray | None] = [np.eye(4)]
    for t in range(1, F):
        one = ParticleSet.from_poses(np.eye(4)[None])
        out.append(model.predict(one, rng, u[t]).poses()[0])
    return out


__all__ = [
    "SOURCES",
    "MAX_GAP_S",
    "OdometryError",
    "source_label",
    "default_odometry",
    "associate_odometry",
    "increments",
    "tum_controls",
    "ICP_VOXEL_M",
    "ICP_MIN_CONSTRAINT",
    "pixel_stride",
    "pose_constraint",
    "icp_increment",
    "icp_odometry",
    "open3d_icp_odometry",
    "odometry_controls",
    "simulated_controls",
]
