"""Figures like the paper's Fig. 8-9: the trajectory against ground truth, errors and particle bounds."""

from __future__ import annotations

import os

import numpy as np

from cimloc.fileio import atomic_path
from cimloc.geometry.poses import pose_to_xyz_rpy
from cimloc.localize.estimates import BOUND_AXES
from cimloc.plotting import pyplot


def plot_trajectory(
    path: str | os.PathLike,
    T_est: np.ndarray,
    T_gt: np.ndarray | None,
    *,
    title: str = "",
    cloud: np.ndarray | None = None,
) -> None:
    """Fig. 8b / 9: estimated vs ground-truth camera positions, top (x-z) and side (x-y) views."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    p = np.asarray(T_est)[:, :3, 3]
    views = (("x", 0, "z", 2), ("x", 0, "y", 1))
    for ax, (na, a, nb, b) in zip(axes, views):
        if cloud is not None and len(cloud):
            c = np.asarray(cloud)
            sel = np.random.default_rng(0).choice(len(c), size=min(len(c), 4000), replace=False)
            ax.scatter(c[sel, a], c[sel, b], s=0.5, c="0.8", label="map")
        if T_gt is not None:
            g = np.asarray(T_gt)[:, :3, 3]
            ax.plot(g[:, a], g[:, b], "k-", lw=1.5, label="ground truth")
        ax.plot(p[:, a], p[:, b], "-", color="tab:red", lw=1.0, label="estimate")
        ax.plot(p[0, a], p[0, b], "o", color="tab:red", ms=4)
        ax.set_xlabel(f"{na} (m)")
        ax.set_ylabel(f"{nb} (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.12, top=0.9, wspace=0.3)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)


def plot_errors(
    path: str | os.PathLike,
    position_err_m: np.ndarray | None,
    rotation_err_deg: np.ndarray | None,
    lower: np.ndarray,
    upper: np.ndarray,
    T_est: np.ndarray,
    T_gt: np.ndarray | None,
    *,
    title: str = "",
    converged_frame: int | None = None,
) -> None:
    """Fig. 8c-d: per-axis particle bounds around the estimate and the ground truth, and the errors."""
    plt = pyplot()
    fig, axes = plt.subplots(4, 2, figsize=(11, 9), sharex=True)
    F = len(T_est)
    f = np.arange(F)
    est = pose_to_xyz_rpy(T_est)
    gt = None
    if T_gt is not None:
        gt = pose_to_xyz_rpy(T_gt)
    for i, name in enumerate(BOUND_AXES):
        ax = axes[i % 3, i // 3]
        scale = 1.0 if i < 3 else 180.0 / np.pi
        unit = "m" if i < 3 else "deg"
        ax.fill_between(
            f, lower[:, i] * scale, upper[:, i] * scale, color="tab:blue", alpha=0.25, label="95% particle bounds"
        )
        ax.plot(f, est[:, i] * scale, color="tab:blue", lw=1, label="estimate")
        if gt is not None:
            g = gt[:, i]
            if i >= 3:  # show the ground truth on the estimate's branch of the angle
                g = est[:, i] + np.angle(np.exp(1j * (g - est[:, i])))
            ax.plot(f, g * scale, "k--", lw=1, label="ground truth")
        ax.set_ylabel(f"{name} ({unit})")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="best")
    ax = axes[3, 0]
    if position_err_m is not None:
        ax.plot(f, position_err_m, color="tab:red", lw=1)
        ax.axhline(0.2, color="0.5", ls=":", lw=1)
        if converged_frame is not None:
            ax.axvline(converged_frame, color="tab:green", ls="--", lw=1, label=f"converged @ {converged_frame}")
            ax.legend(fontsize=7)
    ax.set_ylabel("position error (m)")
    ax.set_xlabel("frame")
    ax.grid(alpha=0.3)
    ax = axes[3, 1]
    if rotation_err_deg is not None:
        ax.plot(f, rotation_err_deg, color="tab:purple", lw=1)
    ax.set_ylabel("rotation error (deg)")
    ax.set_xlabel("frame")
    ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.06, top=0.94, wspace=0.25, hspace=0.15)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
