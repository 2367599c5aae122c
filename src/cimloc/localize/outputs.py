"""The files of a localization run (what ``cimloc localize`` writes into its output folder).

:func:`write_run` writes ``trajectory.tum``, ``groundtruth.tum``, ``metrics.json``,
``bounds.csv``, ``covariance.csv``, ``error.png`` and ``trajectory.png`` of a
:class:`cimloc.localize.run.LocalizationRun` into a folder, atomically;
:func:`bounds_csv` and :func:`covariance_csv` give the two tables' text
(docs/localization-outputs.md describes every column).
"""

from __future__ import annotations

import os

import numpy as np

from cimloc.fileio import write_json, write_text
from cimloc.localize.estimates import BOUND_AXES
from cimloc.localize.metrics import position_errors, rotation_errors_deg
from cimloc.localize.run import LocalizationRun
from cimloc.outdirs import atomic_dir


def bounds_csv(run: LocalizationRun) -> str:
    """``bounds.csv``: frame, timestamp, estimate and 95 % particle bounds per axis (Fig. 8c)."""
    from cimloc.geometry.poses import pose_to_xyz_rpy

    est = pose_to_xyz_rpy(run.T_est)
    cols = ["frame", "timestamp"]
    for a in BOUND_AXES:
        unit = "m" if a in ("x", "y", "z") else "rad"
        cols += [f"{a}_{unit}", f"{a}_lo_{unit}", f"{a}_hi_{unit}"]
    cols += ["particles", "pixels", "ess"]
    lines = [",".join(cols)]
    for f in range(len(run.timestamps)):
        vals = [str(f), f"{run.timestamps[f]:.6f}"]
        for i in range(6):
            vals += [f"{est[f, i]:.6f}", f"{run.lower[f, i]:.6f}", f"{run.upper[f, i]:.6f}"]
        vals += [str(int(run.n_particles[f])), str(int(run.n_pixels[f])), f"{run.ess[f]:.3f}"]
        lines.append(",".join(vals))
    return "\n".join(lines) + "\n"


#: Axes of the 6x6 covariance: world position (m) and the rotation vector of ``q_mean^-1 q`` (rad).
COVARIANCE_AXES = ("x", "y", "z", "rx", "ry", "rz")


def covariance_csv(run: LocalizationRun) -> str:
    """``covariance.csv``: frame, timestamp and the upper triangle of each frame's 6x6 pose covariance.

    Column ``cov_<a>_<b>_<unit>`` is the covariance of axes ``a`` and ``b`` of
    :data:`COVARIANCE_AXES` (``x, y, z``: the weighted spread of the particles' world
    positions; ``rx, ry, rz``: of their rotation vectors relative to the mean, in the mean
    camera's frame), in m^2, m rad or rad^2; 21 columns in row-major upper-triangle order.
    """
    iu = np.triu_indices(6)
    cols = ["frame", "timestamp"]
    for i, j in zip(*iu):
        a, b = COVARIANCE_AXES[i], COVARIANCE_AXES[j]
        unit = "m2" if j < 3 else ("m_rad" if i < 3 else "rad2")
        cols.append(f"cov_{a}_{b}_{unit}")
    lines = [",".join(cols)]
    for f in range(len(run.timestamps)):
        vals = run.covariance[f][iu]
        lines.append(",".join([str(f), repr(float(run.timestamps[f]))] + [repr(float(v)) for v in vals]))
    return "\n".join(lines) + "\n"


def write_run(
    run: LocalizationRun,
    out_dir: str | os.PathLike,
    *,
    title: str = "",
    cloud: np.ndarray | None = None,
    metrics_extra: dict | None = None,
    overwrite: bool = False,
) -> dict:
    """Write a run's files into ``out_dir`` (built in a temporary sibling, moved into place at the end).

    Returns the metrics written to ``metrics.json``.  ``overwrite`` as in :func:`cimloc.outdirs.atomic_dir`.
    """
    from cimloc.datasets import write_tum_trajectory
    from cimloc.localize.plots import plot_errors, plot_trajectory

    metrics = run.metrics()
    if metrics_extra:
        metrics.update(metrics_extra)
    pe = re = None
    if run.T_gt is not None:
        pe = position_errors(run.T_est, run.T_gt)
        re = rotation_errors_deg(run.T_est, run.T_gt)
    with atomic_dir(out_dir, overwrite=overwrite) as tmp:
        write_tum_trajectory(tmp / "trajectory.tum", run.timestamps, run.T_est)
        if run.T_gt is not None:
            write_tum_trajectory(tmp / "groundtruth.tum", run.timestamps, run.T_gt)
        write_json(tmp / "metrics.json", metrics)
        write_text(tmp / "bounds.csv", bounds_csv(run))
        write_text(tmp / "covariance.csv", covariance_csv(run))
        label = title or f"{run.backend}, {run.settings['mode']} localization"
        plot_errors(
            tmp / "error.png",
            pe,
            re,
            run.lower,
            run.upper,
            run.T_est,
            run.T_gt,
            title=label,
            converged_frame=metrics.get("converged_frame"),
        )
        plot_trajectory(tmp / "trajectory.png", run.T_est, run.T_gt, title=label, cloud=cloud)
    return metrics


__all__ = ["write_run", "bounds_csv", "covariance_csv", "COVARIANCE_AXES"]
