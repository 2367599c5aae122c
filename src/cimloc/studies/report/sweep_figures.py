"""Report sections drawn from sweep results: Fig. 10 (precision), Fig. 11 (variability),
Fig. 4c and beyond (components), the banked array (tile size), and any other kind."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from cimloc.plotting import pyplot
from cimloc.studies import analysis
from cimloc.studies.report.evaluation import map_source_note
from cimloc.studies.report.inputs import Inputs
from cimloc.studies.report.model import Figure, Section, figure_png, sweep_section
from cimloc.studies.summary import summarize

PARAM_TITLES = {"mean": "(a) mean (threshold programming)", "adc": "(b) log-ADC", "dac": "(c) DAC"}
_STYLE = {"local": "-", "global": "--"}


def precision_section(inputs: Inputs) -> Section:
    """Fig. 10: RMSE of the predicted poses against the bit width of the mean, ADC and DAC."""
    sec, df = sweep_section(
        inputs,
        "precision",
        "cimloc sweep precision --param dac,adc,mean --bits 2,4,6,8,12,16,fp",
        "fig10",
        "Fig. 10 - low precision: mean, log-ADC and DAC bit widths",
        paper="Even with 2-bit mean, 8-bit DAC and 8-bit ADC the pose estimate is competitive with floating point.",
    )
    if df is None:
        return sec
    plt = pyplot()
    t = analysis.precision_table(df)
    params = [p for p in ("mean", "adc", "dac") if p in set(t["param"])]
    keys = ["scene", "mode", "cim_mode"]
    series = list(dict.fromkeys(map(tuple, t[keys].to_numpy().tolist())))
    colour = {k: f"C{i % 10}" for i, k in enumerate(series)}  # one colour per series in every panel
    fig, axes = plt.subplots(1, len(params), figsize=(4.2 * len(params), 3.6), squeeze=False)
    for ax, param in zip(axes[0], params):
        g = t[t["param"] == param]
        labels = sorted(set(g["bits"]), key=analysis.bits_value)
        xpos = {lab: i for i, lab in enumerate(labels)}
        for key, h in g.groupby(keys, sort=False):
            x = [xpos[b] for b in h["bits"]]
            ax.errorbar(
                x,
                100 * h["mean"],
                yerr=100 * h["std"].fillna(0),
                marker="o",
                capsize=3,
                color=colour[key],
                linestyle=_STYLE.get(key[1], "-"),
            )
        if g["mean"].max() > 10 * g["mean"].min() > 0:
            ax.set_yscale("log")
        ax.set_xticks(range(len(labels)), labels)
        ax.set_xlabel("bits")
        ax.set_ylabel("RMSE of predicted pose (cm)")
        ax.set_title(PARAM_TITLES.get(param, param))
        ax.grid(alpha=0.3, which="both")
    handles = [plt.Line2D([], [], color=colour[k], marker="o", linestyle=_STYLE.get(k[1], "-")) for k in series]
    fig.legend(
        handles,
        [f"{sc} ({mo}, {cim}'s array)" for sc, mo, cim in series],
        fontsize=7,
        loc="lower center",
        ncol=min(len(series), 4),
        frameon=False,
    )
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    sec.figures.append(
        Figure(
            "RMSE against bit width",
            figure_png(fig),
            "Mean +- standard deviation over trials; the other two converters "
            "at the sweep's base setting. fp = floating point." + map_source_note(df),
        )
    )
    comp = analysis.competitive_summary(df)
    sec.tables.append(
        (f"Smallest bit width from which on the RMSE stays within {analysis.TOLERANCE:.0%} of floating point", comp)
    )
    return sec


def variability_section(inputs: Inputs) -> Section:
    """Fig. 11: distribution of the RMSE over Monte Carlo trials against sigma(V_TH)."""
    sec, df = sweep_section(
        inputs,
        "variability",
        "cimloc sweep variability --vth-sigma-mv 0,10,20,30,40,50 --trials 100",
        "fig11",
        "Fig. 11 - process variation: RMSE against sigma(V_TH)",
        paper="sigma(V_TH) < 20 mV is tolerable and does not degrade accuracy significantly.",
    )
    if df is None:
        return sec
    plt = pyplot()
    groups = list(analysis.with_cim_mode(df).groupby(["scene", "mode", "cim_mode"], sort=False))
    fig, axes = plt.subplots(1, len(groups), figsize=(4.4 * len(groups), 3.4), squeeze=False)
    for ax, ((scene, mode, cim), g) in zip(axes[0], groups):
        sig = sorted(g["vth_sigma_mV"].unique())
        data = [100 * g.loc[g["vth_sigma_mV"] == s, "ate_rmse_m"].to_numpy() for s in sig]
        ax.boxplot(data, positions=range(len(sig)), widths=0.6)
        ax.set_xticks(range(len(sig)), [f"{s:g}" for s in sig])
        ax.set_xlabel("sigma(V_TH) (mV)")
        ax.set_ylabel("RMSE of predicted pose (cm)")
        ax.set_title(f"{scene} ({mode}, {cim}), {min(len(d) for d in data)} trials per sigma", fontsize=9)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    sec.figures.append(
        Figure(
            "RMSE distribution per sigma(V_TH)",
            figure_png(fig),
            "Box: quartiles over the Monte Carlo trials (each trial its own threshold-voltage draw); whiskers 1.5 IQR."
            + map_source_note(df),
        )
    )
    sec.tables.append(
        (
            f"Largest sigma(V_TH) up to which the median RMSE stays within {analysis.TOLERANCE:.0%} of sigma = 0",
            analysis.variability_summary(df),
        )
    )
    return sec


def components_section(inputs: Inputs) -> Section:
    """Fig. 4c and beyond: model score and localization accuracy against the number of components."""
    sec, df = sweep_section(
        inputs,
        "components",
        "cimloc sweep components --components 16,32,64,128,256,512,1024",
        "fig4c",
        "Fig. 4(c) and beyond - model score and accuracy against components",
        paper="The model score of HMGM and GMM improves with more components, then plateaus; GMM scores better.",
    )
    if df is None:
        return sec
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for (scene, model), g in df.groupby(["scene", "model"], sort=False):
        s = g.groupby("components")[["model_score", "ate_rmse_m"]].mean()
        axes[0].plot(s.index, s["model_score"], marker="o", label=f"{model.upper()} {scene}")
        for mode, h in g.groupby("mode", sort=False):
            a = h.groupby("components")["ate_rmse_m"].mean()
            axes[1].plot(
                a.index,
                100 * a.values,
                marker="o",
                linestyle=_STYLE.get(mode, "-"),
                label=f"{model.upper()} {scene} ({mode})",
            )
    for ax, lab in zip(axes, ("model score, eq. 13 (nats per point)", "ATE RMSE (cm)")):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("mixture components")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_title("model score (higher = better fit)")
    axes[1].set_title("localization accuracy")
    fig.tight_layout()
    sec.figures.append(
        Figure(
            "Model score and accuracy against components",
            figure_png(fig),
            "Model score as eq. 13 read as the paper's text and Fig. 4b do (mean "
            "log-density of the map's points, higher is better; cimloc.maps.model_score); "
            "accuracy of the particle filter with that map." + map_source_note(df),
        )
    )
    sec.tables.append(("Means over trials", summarize(df, ["components"], extra_keys=("model",))))
    return sec


def _tile_value(t) -> float:
    return math.inf if str(t) == "whole" else float(t)


def banks_section(inputs: Inputs) -> Section:
    """The banked, physically consistent array: accuracy and energy against the tile size."""
    sec, df = sweep_section(
        inputs,
        "banks",
        "cimloc sweep banks --tile-m 0.25,0.5,1,2,whole",
        "banks",
        "Banked array - accuracy and energy against tile size (beyond the paper)",
        paper="Not studied in the paper: one DAC range spans the whole map there.",
    )
    if df is None:
        return sec
    plt = pyplot()
    labels = sorted(set(df["tile_m"].astype(str)), key=_tile_value)
    xpos = {lab: i for i, lab in enumerate(labels)}
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for (scene, mode), g in df.groupby(["scene", "mode"], sort=False):
        s = g.groupby(g["tile_m"].astype(str))[["ate_rmse_m", "energy_per_frame_J"]].mean()
        s = s.loc[[lab for lab in labels if lab in s.index]]
        x = [xpos[lab] for lab in s.index]
        axes[0].plot(x, 100 * s["ate_rmse_m"], marker="o", linestyle=_STYLE.get(mode, "-"), label=f"{scene} ({mode})")
        axes[1].plot(
            x, 1e9 * s["energy_per_frame_J"], marker="o", linestyle=_STYLE.get(mode, "-"), label=f"{scene} ({mode})"
        )
    for ax, lab in zip(axes, ("ATE RMSE (cm)", "chip energy per frame (nJ)")):
        ax.set_xticks(range(len(labels)), labels)
        ax.set_xlabel("tile size (m)")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    sec.figures.append(
        Figure(
            "Accuracy and energy against tile size",
            figure_png(fig),
            "Physically consistent widths (card sigma, alpha over the DAC scale of "
            "one tile); 'whole' = one bank over the whole map." + map_source_note(df),
        )
    )
    sec.tables.append(("Means over trials", summarize(df, ["tile_m"])))
    return sec


def other_sweeps_sections(inputs: Inputs, known: tuple[str, ...]) -> list[Section]:
    """A summary table for every sweep kind without a figure of its own."""
    out = []
    for kind in inputs.kinds():
        if kind in known:
            continue
        df = inputs.kind(kind)
        grid = [s for s in inputs.sweeps if s.kind == kind][0].manifest["sweep"]["grid"]
        sec = Section(f"sweep-{kind}", f"Sweep '{kind}'", paper="")
        table = summarize(df, list(grid))
        fig = _generic_figure(table, list(grid), df)
        if fig is not None:
            sec.figures.append(fig)
        sec.tables.append(("Means over trials", table))
        out.append(sec)
    return out


def _generic_figure(table: pd.DataFrame, grid: list[str], df: pd.DataFrame) -> Figure | None:
    """Every metric against the first numeric grid parameter (mean +- std over trials)."""
    from cimloc.studies.summary import metric_columns

    xs = [g for g in grid if pd.api.types.is_numeric_dtype(table[g])]
    metrics = [m for m in metric_columns(df, grid) if m in table.columns]
    if not xs or not metrics or table.empty:
        return None
    x = xs[0]
    plt = pyplot()
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.2), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        for (scene, mode), g in table.groupby(["scene", "mode"], sort=False):
            g = g.sort_values(x)
            ax.errorbar(
                g[x],
                g[m],
                yerr=g[f"{m}_std"].fillna(0),
                marker="o",
                capsize=3,
                linestyle=_STYLE.get(mode, "-"),
                label=f"{scene} ({mode})",
            )
        ax.set_xlabel(x)
        ax.set_ylabel(m)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return Figure(
        f"metrics against {x}", figure_png(fig), "Mean +- standard deviation over trials." + map_source_note(df)
    )


def inputs_table(inputs: Inputs) -> pd.DataFrame:
    """One row per input folder: kind, cells done, version and git revision."""
    rows = [
        {
            "input": str(s.path),
            "kind": f"sweep {s.kind}",
            "cells done": f"{s.n_done}/{s.n_cells}",
            "cimloc": s.manifest.get("cimloc_version", "?"),
            "git revision": str(s.manifest.get("git_revision", "?"))[:12],
        }
        for s in inputs.sweeps
    ]
    rows += [
        {
            "input": str(r.path),
            "kind": "localization run",
            "cells done": "",
            "cimloc": r.metrics.get("cimloc_version", ""),
            "git revision": "",
        }
        for r in inputs.runs
    ]
    return pd.DataFrame(rows, columns=["input", "kind", "cells done", "cimloc", "git revision"])


def finite_or_none(x) -> float | None:
    return None if x is None or (isinstance(x, float) and not np.isfinite(x)) else float(x)
