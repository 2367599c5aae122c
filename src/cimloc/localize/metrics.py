"""Localization accuracy against ground truth: ATE, RPE, relocalization recall, convergence.

The map frame is the ground-truth frame (the map is fused from the ground-truth poses),
so no alignment is done.  The definitions are evo's, so that ``evo_ape`` and ``evo_rpe`` on
the ``trajectory.tum`` and ``groundtruth.tum`` a run writes give the same numbers:

- ATE: the RMSE of the position errors ``|t_est - t_gt|`` (``evo_ape tum groundtruth.tum
  trajectory.tum``, translation part, without ``--align``); rotation errors are the angle
  of ``R_gt^T R_est``.
- RPE over a pair of frames ``(i, j)``: the error pose ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``
  (``Q`` ground truth, ``P`` estimate); its translation error is ``|t(E)|`` (m) and its
  rotation error the angle of ``R(E)`` (deg).  Per frame: every pair ``(i, i + 1)``
  (``evo_rpe ... --delta 1 --delta_unit f --all_pairs``).  Per metre: for every ``i``, the
  ``j > i`` whose ground-truth path length from ``i`` is closest to 1 m, kept when it is
  within 0.1 m of it (``evo_rpe ... --delta 1 --delta_unit m --all_pairs
  --pairs_from_reference``): the drift accumulated over one metre travelled.
- Relocalization recall: the fraction of frames whose position error is below 5 cm and
  whose rotation error is below 5 degrees, with the median errors beside it (the measure
  of global localization).
- Time to converge: the first frame from which the position error stays below 10 cm to
  the end, in frames and in seconds of the sequence's clock.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cimloc.errors import InputError

#: Position error below which global localization counts as converged (m); it sets the
#: ``converged_frame`` of ``metrics.json``, its plots and the ``*_converged`` errors.
CONVERGED_M = 0.2
#: Position error below which a run has converged for the time to converge (m).
TIME_TO_CONVERGE_M = 0.1
#: Relocalization recall thresholds: position (m) and rotation (deg) error.
RECALL_M = 0.05
RECALL_DEG = 5.0
#: Path length between the frames of a per-metre RPE pair (m) and its relative tolerance.
RPE_METRE_M = 1.0
RPE_METRE_TOLERANCE = 0.1
RPE_STATS = ("rmse", "mean", "median", "max")


class MetricsError(InputError):
    """Trajectories that cannot be compared (different lengths, wrong shapes)."""


def _check_pair(T_est: np.ndarray, T_gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(T_est, dtype=np.float64)
    b = np.asarray(T_gt, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 3 or a.shape[1:] != (4, 4) or a.shape[0] == 0:
        raise MetricsError(
            f"estimated and ground-truth trajectories must both be (F, 4, 4) with F >= 1, got {a.shape} and {b.shape}",
            field="trajectory",
        )
    return a, b


def rotation_angles_deg(R: np.ndarray) -> np.ndarray:
    """Angles of rotation matrices ``(..., 3, 3)`` in degrees: the norm of their rotation vectors."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise MetricsError(f"expected rotation matrices (..., 3, 3), got {R.shape}", field="rotation")
    flat = R.reshape(-1, 3, 3)
    if flat.shape[0] == 0:
        return np.zeros(R.shape[:-2])
    return np.rad2deg(Rotation.from_matrix(flat).magnitude()).reshape(R.shape[:-2])


def position_errors(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """Per-frame Euclidean position error ``(F,)`` in metres."""
    a, b = _check_pair(T_est, T_gt)
    return np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)


def rotation_errors_deg(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """Per-frame geodesic rotation error ``angle(R_gt^T R_est)`` ``(F,)`` in degrees."""
    a, b = _check_pair(T_est, T_gt)
    return rotation_angles_deg(np.einsum("fji,fjk->fik", b[:, :3, :3], a[:, :3, :3]))


def ate_rmse(T_est: np.ndarray, T_gt: np.ndarray) -> float:
    """Absolute trajectory error, RMSE of the position errors without alignment (m)."""
    e = position_errors(T_est, T_gt)
    return float(np.sqrt(np.mean(e * e)))


def frame_pairs(n_frames: int, delta: int = 1) -> np.ndarray:
    """Every pair of frames ``delta`` apart, ``(i, i + delta)``: ``(P, 2)`` indices."""
    i = np.arange(max(int(n_frames) - int(delta), 0))
    return np.stack([i, i + int(delta)], axis=1)


def path_pairs(positions: np.ndarray, delta_m: float = RPE_METRE_M, rel_tol: float = RPE_METRE_TOLERANCE) -> np.ndarray:
    """Pairs ``(i, j)`` about ``delta_m`` of path apart: ``(P, 2)`` indices.

    For every ``i``, the ``j > i`` whose path length from ``i`` (the accumulated distance
    between consecutive ``positions``) is closest to ``delta_m``, the first such ``j`` on a
    tie; kept when it differs from ``delta_m`` by at most ``rel_tol * delta_m``.
    """
    p = np.asarray(positions, dtype=np.float64)
    dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(p[:-1] - p[1:], axis=1))])
    tol = delta_m * rel_tol
    pairs = []
    for i in range(dist.size - 1):
        gap = np.abs(dist[i + 1 :] - dist[i] - delta_m)
        k = int(np.argmin(gap))
        if gap[k] <= tol:
            pairs.append((i, i + 1 + k))
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def relative_pose_errors(T_est: np.ndarray, T_gt: np.ndarray, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and rotation (deg) errors ``(P,)`` of ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` per pair."""
    P, Q = _check_pair(T_est, T_gt)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)

    def relative(T, i, j):  # T_i^-1 T_j
        Ri, ti = T[i, :3, :3], T[i, :3, 3]
        RiT = np.swapaxes(Ri, 1, 2)
        return RiT @ T[j, :3, :3], np.einsum("pij,pj->pi", RiT, T[j, :3, 3] - ti)

    RQ, tQ = relative(Q, pairs[:, 0], pairs[:, 1])
    RP, tP = relative(P, pairs[:, 0], pairs[:, 1])
    RQT = np.swapaxes(RQ, 1, 2)
    t_err = np.einsum("pij,pj->pi", RQT, tP - tQ)
    return np.linalg.norm(t_err, axis=1), rotation_angles_deg(RQT @ RP)


def _stats(prefix: str, unit: str, e: np.ndarray) -> dict:
    if e.size == 0:
        return {f"{prefix}_{s}_{unit}": None for s in RPE_STATS}
    values = (np.sqrt(np.mean(e * e)), np.mean(e), np.median(e), np.max(e))
    return {f"{prefix}_{s}_{unit}": float(v) for s, v in zip(RPE_STATS, values)}


def rpe_metrics(T_est: np.ndarray, T_gt: np.ndarray) -> dict:
    """The RPE part of ``metrics.json``, per frame (``rpe_frame_*``) and per metre (``rpe_metre_*``).

    For each: ``*_pairs`` (how many pairs), ``*_trans_{rmse,mean,median,max}_m`` and
    ``*_rot_{rmse,mean,median,max}_deg``; None where there is no pair (one frame, or a
    ground-truth path shorter than ``(1 - tolerance)`` metres).
    """
    a, b = _check_pair(T_est, T_gt)
    out: dict = {}
    for name, pairs in (("frame", frame_pairs(len(a))), ("metre", path_pairs(b[:, :3, 3]))):
        t, r = relative_pose_errors(a, b, pairs)
        out[f"rpe_{name}_pairs"] = int(len(pairs))
        out.update(_stats(f"rpe_{name}_trans", "m", t))
        out.update(_stats(f"rpe_{name}_rot", "deg", r))
    return out


def relocalization_recall(
    position_errors_m: np.ndarray, rotation_errors_deg: np.ndarray, max_m: float = RECALL_M, max_deg: float = RECALL_DEG
) -> float:
    """Fraction of frames with position error ``< max_m`` and rotation error ``< max_deg``."""
    pe = np.asarray(position_errors_m, dtype=np.float64)
    re = np.asarray(rotation_errors_deg, dtype=np.float64)
    if pe.shape != re.shape or pe.size == 0:
        raise MetricsError(f"need as many position as rotation errors (>= 1), got {pe.shape} and {re.shape}")
    return float(np.mean((pe < max_m) & (re < max_deg)))


def convergence_frame(errors_m: np.ndarray, threshold_m: float = CONVERGED_M) -> int | None:
    """First frame from which every position error stays below ``threshold_m``; None if never."""
    e = np.asarray(errors_m, dtype=np.float64)
    bad = np.nonzero(~(e < threshold_m))[0]
    if bad.size == 0:
        return 0
    first = int(bad[-1]) + 1
    return first if first < e.size else None


def time_to_converge(
    errors_m: np.ndarray, timestamps_s: np.ndarray, threshold_m: float = TIME_TO_CONVERGE_M
) -> tuple[int | None, float | None]:
    """Frames and seconds (from the first frame's timestamp) until the error stays below ``threshold_m``."""
    ts = np.asarray(timestamps_s, dtype=np.float64)
    if ts.shape != np.shape(errors_m):
        raise MetricsError(f"{ts.size} timestamps for {np.size(errors_m)} errors", field="timestamps")
    k = convergence_frame(errors_m, threshold_m)
    return (None, None) if k is None else (k, float(ts[k] - ts[0]))


def trajectory_metrics(
    T_est: np.ndarray,
    T_gt: np.ndarray,
    *,
    timestamps: np.ndarray | None = None,
    threshold_m: float = CONVERGED_M,
    after_convergence: bool = True,
) -> dict:
    """The accuracy part of ``metrics.json``.

    Keys: ``frames``; ``ate_rmse_m``, ``mean_position_error_m``, ``max_position_error_m``,
    ``median_position_error_m``, ``mean_rotation_error_deg``, ``max_rotation_error_deg``,
    ``median_rotation_error_deg``; ``recall_5cm_5deg`` (fraction of frames, 0-1); the RPE
    keys of :func:`rpe_metrics`; ``converged_frame`` (None if never) and
    ``converged_threshold_m``; with ``timestamps`` (s) ``time_to_converge_frames``,
    ``time_to_converge_s`` (None if never) and ``time_to_converge_threshold_m``; with
    ``after_convergence`` also the errors counted from the converged frame on
    (``*_converged``), which is what matters for global runs.
    """
    pe = position_errors(T_est, T_gt)
    re = rotation_errors_deg(T_est, T_gt)
    conv = convergence_frame(pe, threshold_m)
    out = {
        "frames": int(pe.size),
        "ate_rmse_m": float(np.sqrt(np.mean(pe**2))),
        "mean_position_error_m": float(pe.mean()),
        "max_position_error_m": float(pe.max()),
        "median_position_error_m": float(np.median(pe)),
        "mean_rotation_error_deg": float(re.mean()),
        "max_rotation_error_deg": float(re.max()),
        "median_rotation_error_deg": float(np.median(re)),
        "recall_5cm_5deg": relocalization_recall(pe, re),
        **rpe_metrics(T_est, T_gt),
        "converged_frame": conv,
        "converged_threshold_m": float(threshold_m),
    }
    if timestamps is not None:
        frames, seconds = time_to_converge(pe, timestamps)
        out.update(
            time_to_converge_frames=frames,
            time_to_converge_s=seconds,
            time_to_converge_threshold_m=TIME_TO_CONVERGE_M,
        )
    if after_convergence:
        if conv is None:
            out.update(
                ate_rmse_converged_m=None, max_position_error_converged_m=None, mean_rotation_error_converged_deg=None
            )
        else:
            out.update(
                ate_rmse_converged_m=float(np.sqrt(np.mean(pe[conv:] ** 2))),
                max_position_error_converged_m=float(pe[conv:].max()),
                mean_rotation_error_converged_deg=float(re[conv:].mean()),
            )
    return out
