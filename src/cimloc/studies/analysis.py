"""Reading the sweeps the way the paper does: which precision is competitive, which sigma tolerable.

The paper's claims (Sec. V): with 2-bit mean programming, an 8-bit DAC and an 8-bit ADC
the pose error is "competitive to the floating point precision" (Fig. 10), and
sigma(V_TH) below 20 mV "does not degrade accuracy significantly from the baseline"
(Fig. 11).  We make both operational with one stated tolerance: within 25% of the
reference RMSE (floating point; sigma = 0).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

#: Relative RMSE tolerance against the reference (float precision; no variability).
TOLERANCE = 0.25


def with_cim_mode(df: pd.DataFrame) -> pd.DataFrame:
    """The rows with a ``cim_mode`` column (``"paper"`` where a sweep predates the option)."""
    if "cim_mode" in df.columns:
        return df.assign(cim_mode=df["cim_mode"].fillna("paper"))
    return df.assign(cim_mode="paper")


def bits_value(label) -> float:
    """A bit width label as a number: ``"8"`` -> 8.0, ``"fp"`` -> inf."""
    s = str(label).strip().lower()
    return math.inf if s in ("fp", "float", "inf") else float(s)


def competitive_bits(bits, rmse, tolerance: float = TOLERANCE) -> float | None:
    """The smallest bit width from which on every larger width is within ``tolerance`` of fp.

    Parameters
    ----------
    bits : sequence
        Bit width labels, one of them ``"fp"`` (the reference).
    rmse : sequence of float
        RMSE (m) per label (for example the mean over trials).
    tolerance : float
        Allowed relative excess over the floating-point RMSE.

    Returns
    -------
    float or None
        The bit width, or None when no finite width qualifies (or fp is missing).
        Requiring every larger width to qualify too keeps a lucky dip at a small width
        (the paper notes the RMSE is non-monotonic) from being called competitive.
    """
    b = np.array([bits_value(x) for x in bits])
    r = np.asarray(rmse, dtype=float)
    if not np.any(np.isinf(b)):
        return None
    ref = float(np.mean(r[np.isinf(b)]))
    finite = np.sort(np.unique(b[np.isfinite(b)]))
    ok = {v: bool(np.all(r[b == v] <= (1.0 + tolerance) * ref)) for v in finite}
    best = None
    for v in finite[::-1]:  # from the widest down, stop at the first failure
        if not ok[v]:
            break
        best = float(v)
    return best


def tolerable_sigma(sigma_mV, rmse, tolerance: float = TOLERANCE) -> float | None:
    """The largest sigma(V_TH) up to which every sigma is within ``tolerance`` of sigma = 0.

    Parameters
    ----------
    sigma_mV : sequence of float
        sigma(V_TH) in mV, including 0 (the reference).
    rmse : sequence of float
        A typical RMSE (m) per sigma (for example the median over Monte Carlo trials).

    Returns
    -------
    float or None
        The sigma in mV, or None when sigma = 0 is missing.
    """
    s = np.asarray(sigma_mV, dtype=float)
    r = np.asarray(rmse, dtype=float)
    if not np.any(s == 0):
        return None
    ref = float(np.mean(r[s == 0]))
    best = 0.0
    for v in np.sort(np.unique(s[s > 0])):
        if not np.all(r[s == v] <= (1.0 + tolerance) * ref):
            break
        best = float(v)
    return best


def precision_table(df: pd.DataFrame, metric: str = "ate_rmse_m") -> pd.DataFrame:
    """Mean RMSE per (param, scene, mode, cim_mode, bits) of a precision sweep, bits sorted (fp last)."""
    keys = ["param", "scene", "mode", "cim_mode"]
    g = with_cim_mode(df).groupby([*keys, "bits"], sort=False)[metric].agg(["mean", "std", "count"])
    t = g.reset_index()
    t["bits_value"] = t["bits"].map(bits_value)
    return t.sort_values([*keys, "bits_value"]).reset_index(drop=True)


def competitive_summary(df: pd.DataFrame, metric: str = "ate_rmse_m", tolerance: float = TOLERANCE) -> pd.DataFrame:
    """Competitive bit width per (param, scene, mode, cim_mode) and over all scenes (``scene="all"``)."""
    t = precision_table(df, metric)
    rows = []
    for (param, scene, mode, cim), g in t.groupby(["param", "scene", "mode", "cim_mode"], sort=False):
        fp = g.loc[np.isinf(g["bits_value"]), "mean"]
        rows.append(
            {
                "param": param,
                "scene": scene,
                "mode": mode,
                "cim_mode": cim,
                "fp_rmse_m": float(fp.mean()) if len(fp) else float("nan"),
                "competitive_bits": competitive_bits(g["bits"], g["mean"], tolerance),
            }
        )
    for (param, mode, cim), g in t.groupby(["param", "mode", "cim_mode"], sort=False):
        m = g.groupby("bits", sort=False)["mean"].mean()
        fp = [v for k, v in m.items() if math.isinf(bits_value(k))]
        rows.append(
            {
                "param": param,
                "scene": "all",
                "mode": mode,
                "cim_mode": cim,
                "fp_rmse_m": float(np.mean(fp)) if fp else float("nan"),
                "competitive_bits": competitive_bits(list(m.index), list(m.values), tolerance),
            }
        )
    return pd.DataFrame(rows)


def variability_summary(df: pd.DataFrame, metric: str = "ate_rmse_m", tolerance: float = TOLERANCE) -> pd.DataFrame:
    """Median RMSE per sigma and the tolerable sigma, per (scene, mode, cim_mode) and over all scenes."""
    rows = []
    df = with_cim_mode(df)
    keyed = list(df.groupby(["scene", "mode", "cim_mode"], sort=False)) + [
        (("all", mode, cim), g) for (mode, cim), g in df.groupby(["mode", "cim_mode"], sort=False)
    ]
    for (scene, mode, cim), g in keyed:
        med = g.groupby("vth_sigma_mV")[metric].median()
        rows.append(
            {
                "scene": scene,
                "mode": mode,
                "cim_mode": cim,
                "trials": int(g.groupby("vth_sigma_mV").size().min()),
                "rmse_at_0_m": float(med.get(0, np.nan)) if 0 in med.index else float("nan"),
                "tolerable_sigma_mV": tolerable_sigma(med.index.values, med.values, tolerance),
            }
        )
    return pd.DataFrame(rows)
