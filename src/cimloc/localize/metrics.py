"""Localization accuracy against ground truth: ATE, position and rotation errors, convergence.

The map frame is the ground-truth frame (the map is fused from the ground-truth poses),
so no alignment is done: the absolute trajectory error is the raw position difference
(evo's ``evo_ape`` without ``--align``).
"""

from __future__ import annotations

import numpy as np

from cimloc.errors import InputError

#: Position error below which global localization counts as converged (m).
CONVERGED_M = 0.2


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


def position_errors(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """Per-frame Euclidean position error ``(F,)`` in metres."""
    a, b = _check_pair(T_est, T_gt)
    return np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)


def rotation_errors_deg(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """Per-frame geodesic rotation error ``angle(R_gt^T R_est)`` ``(F,)`` in degrees."""
    a, b = _check_pair(T_est, T_gt)
    R = np.einsum("fji,fjk->fik", b[:, :3, :3], a[:, :3, :3])
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(c))


def ate_rmse(T_est: np.ndarray, T_gt: np.ndarray) -> float:
    """Absolute trajectory error, RMSE of the position errors without alignment (m)."""
    e = position_errors(T_est, T_gt)
    return float(np.sqrt(np.mean(e * e)))


def convergence_frame(errors_m: np.ndarray, threshold_m: float = CONVERGED_M) -> int | None:
    """First frame from which every position error stays below ``threshold_m``; None if never."""
    e = np.asarray(errors_m, dtype=np.float64)
    bad = np.nonzero(~(e < threshold_m))[0]
    if bad.size == 0:
        return 0
    first = int(bad[-1]) + 1
    return first if first < e.size else None


def trajectory_metrics(
    T_est: np.ndarray, T_gt: np.ndarray, *, threshold_m: float = CONVERGED_M, after_convergence: bool = True
) -> dict:
    """The accuracy part of ``metrics.json``.

    Keys: ``ate_rmse_m``, ``mean_position_error_m``, ``max_position_error_m``,
    ``mean_rotation_error_deg``, ``max_rotation_error_deg``, ``converged_frame`` (None if
    never), ``frames``; with ``after_convergence`` also the same errors counted from the
    converged frame on (``*_converged``), which is what matters for global runs.
    """
    pe = position_errors(T_est, T_gt)
    re = rotation_errors_deg(T_est, T_gt)
    conv = convergence_frame(pe, threshold_m)
    out = {
        "frames": int(pe.size),
        "ate_rmse_m": float(np.sqrt(np.mean(pe**2))),
        "mean_position_error_m": float(pe.mean()),
        "max_position_error_m": float(pe.max()),
        "mean_rotation_error_deg": float(re.mean()),
        "max_rotation_error_deg": float(re.max()),
        "converged_frame": conv,
        "converged_threshold_m": float(threshold_m),
    }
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
