"""Report sections drawn from the pipeline's own layers: the device (Fig. 3b-e, 12a), the
maps (Fig. 4b), the localization runs (Fig. 8, 9) and the chip's energy (Fig. 12b).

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
from cimloc.studies.report.inputs import Inputs
from cimloc.studies.report.model import Figure, Section, figure_png


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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
    plt = _plt()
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
    plt = _plt()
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


def _design_point_rows(inputs: Inputs):
    """CIM rows at the preset's design point: variability at sigma = 0, else banks with one bank."""
    # (precision cells hold the non-swept converters at 16 bits: not the design point)
    for kind, sel in (
        ("variability", lambda d: d[d["vth_sigma_mV"] == 0]),
        ("banks", lambda d: d[d["tile_m"].astype(str) == "whole"]),
    ):
        df = inputs.kind(kind)
        if not df.empty and "share_log_adc" in df.columns:
            rows = sel(df)
            if len(rows):
                return kind, rows
    return None, None


def chip_section(inputs: Inputs) -> Section:
    """Fig. 12(b): power breakdown of the CIM peripherals at the paper's workload."""
    sec = Section(
        "fig12",
        "Fig. 12(b) - power breakdown",
        paper="74% log-ADC, 19% DAC, 7% array of about 17 uW at 100 particles x ~185 pixels per 1.33 ms frame.",
    )
    kind, rows = _design_point_rows(inputs)
    if rows is None:
        sec.missing.append(
            "no CIM sweep cells among the inputs (a variability sweep at sigma = 0 carries the design point's energy)"
        )
        return sec
    shares = {k[6:]: float(rows[k].mean()) for k in rows.columns if k.startswith("share_")}
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    names = list(shares)
    paper = {"log_adc": 74, "dac": 19, "array": 7}
    axes[0].bar(np.arange(len(names)) - 0.2, [100 * shares[n] for n in names], 0.4, label="ours")
    axes[0].bar(np.arange(len(names)) + 0.2, [paper.get(n, 0) for n in names], 0.4, label="paper")
    axes[0].set_xticks(range(len(names)), names)
    axes[0].set_ylabel("share of power (%)")
    axes[0].legend()
    axes[0].grid(alpha=0.3)
    power = {n: shares[n] * float(rows["power_uW"].mean()) for n in names}
    axes[1].pie([max(v, 1e-12) for v in power.values()], labels=[f"{n} {v:.3g} uW" for n, v in power.items()])
    axes[1].set_title(f"total {rows['power_uW'].mean():.3g} uW")
    fig.tight_layout()
    sec.figures.append(
        Figure(
            "power breakdown at the design point",
            figure_png(fig),
            f"From the {kind} sweep's cells ({len(rows)}): converter energies per the "
            "preset, array current simulated over the scene's depth points.",
        )
    )
    return sec


def _latency_note(kind: str, rows) -> str:
    try:
        from cimloc.cim.config import load_preset
        from cimloc.cim.energy import array_settling
        from cimloc.device.card import load_default_card

        st = array_settling(load_preset("fgcim45"), load_default_card())
        settle = (
            f"the array settles in {st['settle_ns']:.3g} ns at {st['load_F'] * 1e15:.3g} fF "
            f"(source: {st['source']}; the paper's ~11 ns)"
        )
    except (ImportError, CimlocError, OSError):
        settle = "settling from the device card"
    return f"{settle}; from the {kind} sweep, {int(rows['physical_columns'].iloc[0])} columns"


def chip_numbers(inputs: Inputs) -> dict | None:
    """The chip's power, frame time, breakdown and digital ratio for the claims table."""
    kind, rows = _design_point_rows(inputs)
    if rows is None:
        return None
    from cimloc.cim import load_preset

    src = load_preset("fgcim45").sources
    return {
        "power_uW": float(rows["power_uW"].mean()),
        "frame_ms": float(rows["frame_time_ms"].mean()),
        "shares": {
            "adc": 100 * float(rows["share_log_adc"].mean()),
            "dac": 100 * float(rows["share_dac"].mean()),
            "array": 100 * float(rows["share_array"].mean()),
        },
        "ratio_vs_digital": float(rows["ratio_vs_digital"].mean()),
        "from_paper": "; ".join(f"{k}: {v}" for k, v in src.items() if str(v).startswith("paper (calibrated)")),
        "latency_note": _latency_note(kind, rows),
        "digital_note": f"digital/CIM with memory reads {rows['ratio_vs_digital'].mean():.3g}x, arithmetic "
        f"only (as the paper counts) {rows['ratio_vs_digital_arith'].mean():.3g}x; "
        "Horowitz ISSCC 2014 45 nm energies, Fig. 13 pipeline, same workload and frame rate",
    }
