"""Odometry sources: the control inputs ``u_t`` of eq. 4a, from a file, from the depth, or simulated.

A source is named by a string (``--odometry``, :data:`SOURCES` or a file path):

- ``"none"``: no control input; the motion model predicts alone (the default);
- a TUM trajectory file (``timestamp tx ty tz qx qy qz qw``, e.g. visual-inertial or wheel
  odometry in its own frame): each depth frame's timestamp is associated with the file
  (:func:`associate_odometry`) and ``u_t`` is the relative motion between associated frames;
- ``"icp"``: frame-to-frame point-to-plane ICP on the depth alone (Open3D, :func:`icp_odometry`);
- ``"recorded"``: the sequence's own odometry (a ROS bag's Odometry topic, ``sequence.odometry``);
- ``"simulated"``: the ground-truth increments corrupted once by a motion model's noise (needs
  the ground truth; for experiments only);
- ``"auto"``: ``"recorded"`` where the sequence has odometry, else ``"simulated"`` (the former
  bare ``--odometry`` flag).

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
SOURCES = ("none", "icp", "recorded", "simulated", "auto")

#: Default largest time between a depth frame and the odometry samples it is matched to, seconds.
MAX_GAP_S = 0.02


class OdometryError(InputError):
    """An odometry source that cannot give control inputs (missing file, no overlap, no Open3D)."""


def source_label(source: str) -> str:
    """The name written to ``metrics.json`` (``odometry_source``): the source, or ``"file:PATH"``."""
    return source if source in SOURCES else f"file:{source}"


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
        raise OdometryError("--odometry icp needs Open3D: pip install 'cimloc[open3d]'", field="--odometry") from None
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
#: Smallest share of the matched normals' energy along any translation direction
#: (:func:`translation_constraint`) for an ICP increment to be used; below it the scene seen
#: constrains that direction too little (a bare wall, a corridor) and the motion model
#: predicts the frame instead.  A cluttered room gives about 0.1-0.2, the frames facing one
#: wall 0.005; docs/measurements.md ("The demo without the ground truth") has the choice.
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


def translation_constraint(normals: np.ndarray) -> float:
    """How well point-to-plane matches fix the translation: the smallest eigenvalue of ``mean(n n^T)``.

    ``normals (P, 3)`` are the unit normals of the matched target points (the translation
    block of the point-to-plane information matrix, per match).  Its trace is 1, so the
    value is the share of the normals' energy along the least constrained direction: about
    1/3 in a cluttered room, 0 facing one plane.
    """
    n = np.asarray(normals, dtype=np.float64)
    if n.shape[0] == 0:
        return 0.0
    return float(np.linalg.eigvalsh(n.T @ n / n.shape[0])[0])


def icp_increment(
    o3d, source, target, init: np.ndarray, voxel_m: float, min_constraint: float = ICP_MIN_CONSTRAINT
) -> np.ndarray | None:
    """Point-to-plane ICP of ``source`` (frame t) onto ``target`` (frame t-1): ``u_t`` or ``None``.

    Coarse to fine: correspondences within ``8, 3, 1.5 voxel_m``.  ``None`` (the motion model
    then predicts the frame alone) when under a third of the source points find a partner at
    the finest scale, when the result is not finite, or when the matched normals constrain
    some translation direction less than ``min_constraint`` (:func:`translation_constraint`).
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
        normals = np.asarray(target.normals)[pairs[:, 1]]
        if translation_constraint(normals) < min_constraint:
            return None
    return T.copy()


def icp_odometry(
    sequence, F: int, *, stride: int | None = None, voxel_m: float = ICP_VOXEL_M, min_constraint=ICP_MIN_CONSTRAINT
) -> list:
    """Frame-to-frame odometry from the depth alone: point-to-plane ICP of each frame onto the previous one.

    Each frame's valid pixels on a ``stride`` grid (default :func:`pixel_stride` of the first
    frame: no coarser than half a voxel at its median depth) are back-projected,
    voxel-downsampled (``voxel_m``) and given normals; ICP starts from the previous increment
    (constant velocity).  A frame ICP cannot register (:func:`icp_increment`) gets ``None``.
    Needs Open3D (the ``cimloc[open3d]`` extra); without it an :class:`OdometryError` says so.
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
        source = "recorded" if recorded is not None else "simulated"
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
    "associate_odometry",
    "increments",
    "tum_controls",
    "ICP_VOXEL_M",
    "ICP_MIN_CONSTRAINT",
    "pixel_stride",
    "translation_constraint",
    "icp_increment",
    "icp_odometry",
    "odometry_controls",
    "simulated_controls",
]
