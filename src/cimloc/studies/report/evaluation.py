"""How the results were evaluated: the map source of every sweep's rows, and eq. 15 against the Bayesian rule.

:func:`map_source_note` is the sentence every sweep figure's caption ends with (which
points the maps were fitted on, :mod:`cimloc.studies.scenes`); :func:`weighting_section`
draws the ``weighting`` sweep (:mod:`cimloc.studies.kinds.weighting`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from cimloc.studies.report.inputs import Inputs
from cimloc.studies.report.model import Figure, Section, figure_png, sweep_section

#: What each map source means, for the captions.
MAP_SOURCE_TEXT = {
    "fused-frames": "fused from a mapping pass (depth rendered along the trajectory with its own sensor noise, "
    "back-projected with the poses), never from the surface the localization depth is rendered from",
    "cloud": "the very cloud the depth is rendered from (the old behaviour, an inverse crime: optimistic)",
}


def map_source_note(df: pd.DataFrame) -> str:
    """One sentence naming the map source(s) of ``df``'s rows (rows without the field: not recorded)."""
    if df.empty:
        return ""
    col = df["map_source"] if "map_source" in df.columns else pd.Series([None] * len(df))
    counts = col.fillna("not recorded").astype(str).value_counts()
    older = "an older sweep without the field"
    parts = [f"{src} ({MAP_SOURCE_TEXT.get(src, older)}): {n} rows" for src, n in counts.items()]
    return " Maps: " + "; ".join(parts) + "."


def weighting_table(df: pd.DataFrame) -> pd.DataFrame:
    """ATE per scene, mode, backend and rule over trials, with the paired eq. 15 - Bayesian difference."""
    keys = ["scene", "mode", "backend", "weighting"]
    g = df.groupby(keys, sort=False)["ate_rmse_m"]
    t = g.agg(["mean", "std", "median", "count"]).reset_index()
    t = t.rename(columns={"mean": "ate_mean_m", "std": "ate_std_m", "median": "ate_median_m", "count": "trials"})
    pair = df.pivot_table(index=["scene", "mode", "backend", "trial"], columns="weighting", values="ate_rmse_m")
    if {"bayesian", "eq15"} <= set(pair.columns):
        d = (pair["eq15"] - pair["bayesian"]).groupby(level=[0, 1, 2])
        wins = d.agg(lambda x: int(np.sum(x > 0)))
        diff = pd.DataFrame({"eq15_minus_bayesian_m": d.mean(), "bayesian_better_trials": wins}).reset_index()
        t = t.merge(diff, on=["scene", "mode", "backend"], how="left")
    return t.sort_values(keys, kind="stable").reset_index(drop=True)


def weighting_section(inputs: Inputs) -> Section:
    """Eq. 15 against the Bayesian weight rule: ATE per backend on the same maps, seeds and sequences."""
    sec, df = sweep_section(
        inputs,
        "weighting",
        "cimloc sweep weighting --scenes scene03 --trials 3",
        "weighting",
        "Weight rule - the paper's eq. 15 against the Bayesian rule (beyond the paper)",
        paper="The paper weights particles by the inverse model score (eq. 15).",
    )
    if df is None:
        return sec
    from cimloc.plotting import pyplot

    plt = pyplot()
    t = weighting_table(df)
    groups = list(t.groupby(["scene", "mode"], sort=False))
    fig, axes = plt.subplots(1, len(groups), figsize=(4.6 * len(groups), 3.4), squeeze=False)
    for ax, ((scene, mode), g) in zip(axes[0], groups):
        backends = list(dict.fromkeys(g["backend"]))
        rules = list(dict.fromkeys(g["weighting"]))
        w = 0.8 / max(len(rules), 1)
        for j, rule in enumerate(rules):
            h = g[g["weighting"] == rule].set_index("backend").reindex(backends)
            ax.bar(
                np.arange(len(backends)) + (j - (len(rules) - 1) / 2) * w,
                100 * h["ate_mean_m"],
                w,
                yerr=100 * h["ate_std_m"].fillna(0),
                capsize=3,
                label=rule,
            )
        ax.set_xticks(range(len(backends)), backends)
        ax.set_ylabel("ATE RMSE (cm)")
        ax.set_title(f"{scene} ({mode})", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=7)
    fig.tight_layout()
    sec.figures.append(
        Figure(
            "ATE per backend and weight rule",
            figure_png(fig),
            "Mean +- standard deviation over trials; each trial runs both rules with the same map, sequence, "
            "sensor noise, filter seed and threshold-voltage draw. Eq. 15's model score in amperes: the "
            "array's summed column current (cim), the density read as a chip with the device card's peak "
            "current i0_A (hmgm)." + map_source_note(df),
        )
    )
    sec.tables.append(("ATE over trials; eq15_minus_bayesian_m > 0: the Bayesian rule localizes better", t))
    return sec
