"""Report sections drawn from the pipeline's own layers: the device (Fig. 3b-e, 12a), the
maps (Fig. 4b) and the localization runs (Fig. 8, 9); the chip's energy (Fig. 12b) is
:mod:`cimloc.studies.report.chip`.

Each section is computed from the package's shipped data (the default device card, the
``fgcim45`` preset) or from the input folders; where a layer is not part of this install
yet, the section says so on the page.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from cimloc.errors import CimlocError
from cimloc.plotting import pyplot
from cimloc.studies.report.inputs import Inputs
from cimloc.studies.report.model import Figure, Section, figure_png


def device_section() -> Section:
    """Fig. 3(b)-(e) and Fig. 12(a), drawn by :func:`cimloc.device.plots.draw_figures` from the
    shipped default device card."""
    sec = Section(
        "fig3",
        "Fig. 3(b)-(e), Fig. 12(a) - the floating-gate inverter",
        paper="Gaussian-like current of one input; peak programmed by dVth; 2-D HMG; about 11 ns settling.",
    )
    try:
        from cimloc.device.card import load_default_card
        from cimloc.device.plots import draw_figures

        card = load_default_card()
    except (ImportError, CimlocError, OSError) as exc:
        sec.missing.append(f"the shipped device card could not be loaded ({exc})")
        return sec
    with tempfile.TemporaryDirectory() as tmp:
        for path in draw_figures(card, tmp):
            sec.figures.append(
                Figure(Path(path).stem, Path(path).read_bytes(), f"{card.pdk} {card.corner}, VDD = {card.vdd_V:g} V")
            )
    sec.notes.append(
        f"Card: I0 = {card.i0_A * 1e6:.3g} uA, mu0 = {float(np.mean(card.mu0_V)):.3g} V, "
        f"sigma = {card.sigma_V * 1e3:.3g} mV, alpha = {card.alpha_V:.3g} V, "
        f"dmu/dD = {card.dmu_dD:.3g}, settling {card.settle_ns:.3g} ns at the card's "
        f"{card.c_load_F * 1e15:.3g} fF load (paper: ~11 ns, load not stated)."
    )
    return sec


def maps_section(inputs: Inputs) -> Section:
    """Fig. 4(b): model score against EM iteration for HMGM and GMM (traces of a components sweep)."""
    sec = Section(
        "fig4b",
        "Fig. 4(b) - model score during EM",
        paper="HMGM and GMM model scores improve with EM iterations and plateau.",
    )
    df = inputs.kind("components")
    if df.empty or "trace_json" not in df.columns:
        sec.missing.append("no components sweep among the inputs (its cells record the EM traces)")
        return sec
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.4))
    first = df.drop_duplicates(["scene", "model", "components"])
    for _, r in first.iterrows():
        tr = json.loads(r["trace_json"])
        ax.plot(range(1, len(tr) + 1), tr, label=f"{r['model'].upper()} M={r['components']} {r['scene']}")
    ax.set_xlabel("EM iteration")
    ax.set_ylabel("model score, eq. 13")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    sec.figures.append(
        Figure(
            "model score against EM iteration",
            figure_png(fig),
            "eq. 13 after each EM iteration (mean log-density per point, higher = better fit).",
        )
    )
    return sec


def _run_label(run) -> str:
    m = run.metrics
    return f"{m.get('backend', '?')} {m.get('mode', '?')}"


def _run_group(run) -> str:
    """Runs are grouped by scene: ``metrics["scene"]`` if the run recorded it, else the parent folder."""
    return str(run.metrics.get("scene") or run.path.parent.name)


def localization_sections(inputs: Inputs) -> list[Section]:
    """Fig. 8 and Fig. 9: per scene, the position error of every run against the frame, and
    each run's own trajectory and bounds figures (drawn by :mod:`cimloc.localize.plots`)."""
    if not inputs.runs:
        sec = Section(
            "fig8",
            "Fig. 8, 9 - trajectory tracking",
            paper="Global and local localization with HMGM and GMM track the trajectory; bounds converge.",
        )
        sec.missing.append(
            "no localization runs among the inputs (cimloc localize ... -o DIR, or the folder of cimloc demo)"
        )
        return [sec]
    from cimloc.datasets import read_tum_trajectory
    from cimloc.localize.metrics import position_errors

    groups: dict[str, list] = {}
    for r in inputs.runs:
        groups.setdefault(_run_group(r), []).append(r)
    out = []
    plt = pyplot()
    for i, (scene, runs) in enumerate(groups.items()):
        key = "fig8" if i == 0 else f"fig9-{i}"
        sec = Section(
            key,
            f"Fig. {8 if i == 0 else 9} - trajectory tracking on {scene}",
            paper="Tracking accuracy of HMGM similar to GMM; global bounds converge with "
            "subsequent scans; upper error limit of a few decimetres.",
        )
        fig, ax = plt.subplots(figsize=(9, 3.4))
        rows = []
        for r in sorted(runs, key=_run_label):
            est, gt = r.path / "trajectory.tum", r.path / "groundtruth.tum"
            if not (est.is_file() and gt.is_file()):
                sec.missing.append(f"{r.path}: trajectory.tum or groundtruth.tum missing")
                continue
            _, T_est = read_tum_trajectory(est)
            _, T_gt = read_tum_trajectory(gt)
            e = position_errors(T_est, T_gt)
            ax.plot(100 * e, lw=1, label=_run_label(r))
            m = r.metrics
            rows.append(
                {
                    "run": r.path.name,
                    "backend": m.get("backend"),
                    "mode": m.get("mode"),
                    "odometry": m.get("odometry_source"),
                    "motion": m.get("motion"),
                    "frames": m.get("frames"),
                    "ATE RMSE (m)": m.get("ate_rmse_m"),
                    "max error (m)": m.get("max_position_error_m"),
                    "converged frame": m.get("converged_frame"),
                    "ms per frame": m.get("ms_per_frame"),
                }
            )
        ax.set_xlabel("frame")
        ax.set_ylabel("position error (cm)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
        if rows:  # no run with trajectories: no legend to draw (matplotlib would warn)
            ax.legend(fontsize=7, ncol=3)
        fig.tight_layout()
        sec.figures.append(
            Figure(
                f"position error of every run on {scene}",
                figure_png(fig),
                "Fig. 8(d): error of the weighted-mean pose against ground truth.",
            )
        )
        for r in sorted(runs, key=_run_label):
            for name, what in (
                ("trajectory.png", "Fig. 8(b) trajectory"),
                ("error.png", "Fig. 8(c-d) bounds and errors"),
            ):
                f = r.path / name
                if f.is_file():
                    sec.figures.append(Figure(f"{what}, {_run_label(r)}", f.read_bytes(), str(r.path.name)))
        if rows:
            import pandas as pd

            sec.tables.append(("Runs", pd.DataFrame(rows)))
        out.append(sec)
    return out
