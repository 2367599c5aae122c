"""Report sections drawn from a localization run's rerun recording: Fig. 4(a), Fig. 7 and Fig. 8(a).

A run recorded with ``cimloc localize ... --rerun RUN.rrd`` (the demo records its hmgm local
run as ``localize/hmgm-local.rrd``) holds the map, the weighted particles, the depth points
and the poses of every frame; the recording sits inside the run folder or beside it with
the folder's name.  Read back with :func:`cimloc.localize.rerun_log.read_recording`:

- Fig. 4(a): the map rendered, points drawn from it coloured by height, with the component
  means sized by their weights;
- Fig. 7: the particles at a few frames, coloured by weight, with the estimate and the ground
  truth (top view);
- Fig. 8(a): the map with one frame's depth samples placed by the estimate.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cimloc.errors import CimlocError
from cimloc.plotting import pyplot
from cimloc.studies.report.inputs import Inputs, RunInput
from cimloc.studies.report.model import Figure, Section, figure_png

#: Frames shown in Fig. 7.
SNAPSHOTS = 6
_MAP_POINTS = 8000


def recording_of(run: RunInput) -> Path | None:
    """The rerun recording of a run folder: ``RUN.rrd`` beside it, else the first ``*.rrd`` inside it."""
    beside = run.path.with_name(run.path.name + ".rrd")
    if beside.is_file():
        return beside
    inside = sorted(run.path.glob("*.rrd"))
    return inside[0] if inside else None


def _label(run: RunInput) -> str:
    m = run.metrics
    return f"{m.get('backend', '?')} {m.get('mode', '?')} ({run.path.name})"


def _thin(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    if len(points) <= n:
        return points
    return points[np.random.default_rng(seed).choice(len(points), n, replace=False)]


def _equal_axes(ax, pts: np.ndarray) -> None:
    """Metres the same length along every axis of a 3D plot."""
    ext = np.ptp(pts, axis=0)
    ax.set_box_aspect(np.maximum(ext, 1e-3 * max(ext.max(), 1e-9)))


def _log_weight(w: np.ndarray, decades: float = 6.0) -> np.ndarray:
    """``log10(w / max w)`` clipped to ``[-decades, 0]`` (a filter's weights span many decades)."""
    with np.errstate(divide="ignore"):
        return np.clip(np.log10(w / w.max()), -decades, 0.0)


def map_figure(rec, title: str) -> Figure:
    """Fig. 4(a): samples of the map coloured by height, component means sized by weight."""
    plt = pyplot()
    pts = _thin(rec.map_samples if len(rec.map_samples) else rec.map_means, _MAP_POINTS)
    fig = plt.figure(figsize=(7, 5))
    ax = fig.add_subplot(projection="3d")
    ax.scatter(*pts.T, c=pts[:, 2], cmap="viridis", s=0.6, alpha=0.5, linewidths=0)
    w = rec.map_weights / rec.map_weights.max()
    ax.scatter(*rec.map_means.T, s=2 + 30 * w, c="k", alpha=0.7, linewidths=0)
    _equal_axes(ax, pts)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=35, azim=-60)
    fig.tight_layout()
    return Figure(
        f"the map rendered, {title}",
        figure_png(fig),
        f"{len(pts)} points drawn from the map's {len(rec.map_means)} components (colour: height), "
        "black: component means, size by weight.",
    )


def snapshot_frames(n_frames: int, k: int = SNAPSHOTS) -> np.ndarray:
    """``k`` frame positions spread over a run of ``n_frames`` (the first and the last included)."""
    return np.unique(np.linspace(0, n_frames - 1, min(k, n_frames)).round().astype(int))


def particles_figure(rec, title: str) -> Figure:
    """Fig. 7: top views of the particles at a few frames, with the estimate and the ground truth."""
    plt = pyplot()
    idx = snapshot_frames(len(rec.frames))
    fig, axes = plt.subplots(1, len(idx), figsize=(2.6 * len(idx), 2.9), squeeze=False)
    bg = _thin(rec.map_samples if len(rec.map_samples) else rec.map_means, _MAP_POINTS)
    for ax, i in zip(axes[0], idx):
        p, w = rec.particles[i], rec.weights[i]
        ax.scatter(bg[:, 0], bg[:, 1], s=0.3, c="0.8", linewidths=0)
        order = np.argsort(w)
        lw = _log_weight(w)[order]
        sc = ax.scatter(p[order, 0], p[order, 1], c=lw, cmap="viridis", vmin=-6, vmax=0, s=6, linewidths=0)
        ax.plot(*rec.estimate[i, :2], "x", c="tab:blue", ms=8, mew=2, label="estimate")
        if rec.ground_truth is not None:
            ax.plot(*rec.ground_truth[i, :2], "*", c="tab:red", ms=9, label="ground truth")
        span = max(0.3, 1.5 * np.ptp(p[:, :2], axis=0).max())
        c = rec.estimate[i, :2]
        ax.set_xlim(c[0] - span, c[0] + span)
        ax.set_ylim(c[1] - span, c[1] + span)
        ax.set_aspect("equal")
        ax.set_title(f"frame {int(rec.frames[i])}, K = {len(p)}", fontsize=8)
        ax.tick_params(labelsize=6)
    axes[0][0].legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    fig.colorbar(sc, ax=axes[0].tolist(), shrink=0.8, pad=0.01).set_label("log10 weight / max", fontsize=7)
    return Figure(
        f"particles over the frames, {title}",
        figure_png(fig),
        "Weighted particles before resampling (colour: log10 of the weight over the frame's largest), top view "
        "around the estimate; grey: the map.",
    )


def depth_figure(rec, title: str) -> Figure:
    """Fig. 8(a): the map with the depth samples of one frame (the last with depth) placed by the estimate."""
    plt = pyplot()
    with_depth = [i for i, d in enumerate(rec.depth) if len(d)]
    i = with_depth[-1] if with_depth else len(rec.frames) - 1
    bg = _thin(rec.map_samples if len(rec.map_samples) else rec.map_means, _MAP_POINTS)
    d = rec.depth[i]
    fig = plt.figure(figsize=(7, 5))
    ax = fig.add_subplot(projection="3d")
    ax.scatter(*bg.T, s=0.5, c="0.6", alpha=0.4, linewidths=0)
    if len(d):
        ax.scatter(*d.T, s=1.5, c="tab:orange", linewidths=0)
    ax.plot(*rec.estimate[: i + 1].T, c="tab:blue", lw=1.5)
    if rec.ground_truth is not None:
        ax.plot(*rec.ground_truth[: i + 1].T, c="tab:green", lw=1, ls="--")
    _equal_axes(ax, bg)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    fig.tight_layout()
    return Figure(
        f"the map with depth samples, {title}",
        figure_png(fig),
        f"Grey: the map; orange: the {len(d)} depth points of frame {int(rec.frames[i])} placed by the estimate; "
        "blue: the estimated trajectory, green dashed: ground truth.",
    )


def run_figure_sections(inputs: Inputs) -> list[Section]:
    """Fig. 4(a), Fig. 7 and Fig. 8(a) from the first run among the inputs that has a recording."""
    secs = [
        Section("fig4a", "Fig. 4(a) - the HMGM map", paper="The HMGM of a scene: components along its surfaces."),
        Section("fig7", "Fig. 7 - particles over the frames", paper="Particles concentrate around the true pose."),
        Section("fig8a", "Fig. 8(a) - the map with depth samples", paper="A frame's depth samples lie on the map."),
    ]
    # an HMGM run first (the paper's Fig. 4a is the HMGM), then by folder
    runs = sorted(inputs.runs, key=lambda r: (r.metrics.get("backend") == "gmm", str(r.path)))
    found = [(r, recording_of(r)) for r in runs]
    found = [(r, p) for r, p in found if p is not None]
    if not found:
        for s in secs:
            s.missing.append("no run with a rerun recording (cimloc localize ... --rerun RUN.rrd, or cimloc demo)")
        return secs
    from cimloc.localize.rerun_log import read_recording

    run, path = found[0]
    try:
        rec = read_recording(path)
    except CimlocError as exc:
        for s in secs:
            s.missing.append(str(exc))
        return secs
    title = _label(run)
    if len(rec.frames) == 0:
        secs[0].figures.append(map_figure(rec, title))
        for s in secs[1:]:
            s.missing.append(f"{path}: no frames recorded")
        return secs
    for sec, draw in zip(secs, (map_figure, particles_figure, depth_figure)):
        sec.figures.append(draw(rec, title))
        sec.notes.append(f"From the recording {path.name} of the run {run.path.name}.")
    return secs


__all__ = ["run_figure_sections", "recording_of", "snapshot_frames", "map_figure", "particles_figure", "depth_figure"]
