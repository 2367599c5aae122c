"""The table of the paper's numbers beside ours, each difference explained.

The paper's numbers (abstract, Sec. IV-VI; the ~25x from its journal version): average
localization error ~0.08 m in software and ~0.1125 m with the hardware model; ~17 uW
while processing a depth frame in 1.33 ms over 100 pose hypotheses; power split 74%
log-ADC / 19% DAC / 7% array; ~25x more energy efficient than an 8-bit digital GMM
processor; 2-bit mean, 8-bit DAC and 8-bit ADC competitive with floating point;
sigma(V_TH) below 20 mV tolerable.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from cimloc.studies import analysis
from cimloc.studies.report.inputs import Inputs
from cimloc.studies.report.model import Claim

PAPER = {
    "error_software_m": 0.08,
    "error_hardware_m": 0.1125,
    "power_uW": 17.0,
    "frame_ms": 1.33,
    "split": (74.0, 19.0, 7.0),
    "ratio_vs_digital": 25.0,
    "bits": {"mean": 2, "dac": 8, "adc": 8},
    "sigma_mV": 20.0,
}

#: Relative difference under which a measured number "agrees" with the paper's.
AGREE = 0.25

_SCENES_NOTE = (
    "the paper used RGB-D Scenes v2 scenes 01, 05 and 09 with their real Kinect frames; "
    "we use the procedural scene and/or scene 03 with depth rendered from the reconstructed "
    "cloud along the real trajectory (synthetic Kinect-like noise), so the maps, the depth "
    "noise and the trajectories differ"
)


def _rel(ours: float, paper: float) -> float:
    return abs(ours - paper) / abs(paper)


def localization_rows(inputs: Inputs) -> pd.DataFrame:
    """Every localization result among the inputs: backend, mode, scene, ATE RMSE, source.

    From ``cimloc localize`` runs (``metrics.json``) and from the sweeps whose rows carry
    ``backend`` and ``ate_rmse_m`` columns (precision at floating point, variability at
    sigma = 0, components), so the table uses whatever was measured.
    """
    rows = []
    for r in inputs.runs:
        m = r.metrics
        if "ate_rmse_m" in m and "backend" in m:
            rows.append(
                {
                    "backend": m["backend"],
                    "mode": m.get("mode", "?"),
                    "scene": m.get("scene", r.path.name),
                    "ate_rmse_m": float(m["ate_rmse_m"]),
                    "source": f"run {r.path.name}",
                }
            )
    for kind, df in ((k, inputs.kind(k)) for k in inputs.kinds()):
        if df.empty or "backend" not in df.columns or "ate_rmse_m" not in df.columns:
            continue
        sel = df
        if kind == "precision":
            sel = df[df["bits"].map(analysis.bits_value) == np.inf]
        elif kind == "variability":
            sel = df[df["vth_sigma_mV"] == 0]
        elif kind in ("components", "banks"):
            continue  # grids of model size / tiling: not the paper's operating point
        for _, x in sel.iterrows():
            rows.append(
                {
                    "backend": x["backend"],
                    "mode": x["mode"],
                    "scene": x["scene"],
                    "ate_rmse_m": float(x["ate_rmse_m"]),
                    "source": f"sweep {kind}",
                }
            )
    return pd.DataFrame(rows, columns=["backend", "mode", "scene", "ate_rmse_m", "source"])


def _error_claim(rows: pd.DataFrame, backends: tuple[str, ...], quantity: str, paper_m: float, how: str) -> Claim:
    sel = rows[rows["backend"].isin(backends)]
    if sel.empty:
        return Claim(
            quantity,
            f"~{paper_m:g} m",
            "-",
            "not measured",
            f"no {'/'.join(backends)} localization among the inputs ({how})",
        )
    parts = []
    for mode, g in sel.groupby("mode", sort=False):
        parts.append(f"{mode}: {g['ate_rmse_m'].mean():.3f} m (mean of {len(g)}, {', '.join(sorted(set(g['scene'])))})")
    ours = float(sel["ate_rmse_m"].mean())
    status = "agrees" if _rel(ours, paper_m) <= AGREE else "gap"
    direction = "lower" if ours < paper_m else "higher"
    expl = (
        f"ours {ours:.3f} m is {abs(ours - paper_m) / paper_m:.0%} {direction} than the paper's; "
        f"{_SCENES_NOTE}. ATE RMSE without alignment (the map frame is the ground-truth frame)."
    )
    return Claim(quantity, f"~{paper_m:g} m", "; ".join(parts), status, expl)


def _bits_claims(inputs: Inputs) -> list[Claim]:
    df = inputs.kind("precision")
    out = []
    comp = analysis.competitive_summary(df) if not df.empty else pd.DataFrame()
    for param, label in (("mean", "mean (threshold programming)"), ("dac", "DAC"), ("adc", "log-ADC")):
        paper_b = PAPER["bits"][param]
        q = f"{label} bits competitive with floating point"
        c = comp[(comp["param"] == param) & (comp["scene"] == "all")] if len(comp) else comp
        if c.empty:
            out.append(
                Claim(
                    q,
                    f"{paper_b}-bit",
                    "-",
                    "not measured",
                    f"no precision sweep over {param} among the inputs (cimloc sweep precision --param {param})",
                )
            )
            continue
        parts, vals = [], []
        for _, r in c.iterrows():
            b = r["competitive_bits"]
            vals.append(b)
            parts.append(
                f"{r['mode']}, {r['cim_mode']}'s array: "
                + ("none of the widths tried" if b is None or pd.isna(b) else f"{b:g}-bit")
                + f" (fp RMSE {r['fp_rmse_m']:.3f} m)"
            )
        ok = [v for v in vals if v is not None and not pd.isna(v)]
        status = "agrees" if ok and all(v <= paper_b for v in ok) else "gap"
        if status == "agrees":
            expl = f"within {analysis.TOLERANCE:.0%} of floating point at {paper_b} bits or fewer, as the paper finds"
        elif not ok:
            expl = (
                f"no width tried stays within {analysis.TOLERANCE:.0%} of floating point; "
                "the sweep's other converters or its trials may limit it"
            )
        else:
            expl = f"we need more than {paper_b} bits to stay within {analysis.TOLERANCE:.0%}: " + (
                "our DAC range spans the whole map bounding box, so one code step is "
                "(map size)/2^b, coarse against cm-scale components"
                if param == "dac"
                else "the log-ADC step must resolve per-pixel log-likelihood differences between "
                "particles, which on our maps are small"
                if param == "adc"
                else "mean programming error moves every component; with narrow components a "
                "quantization step comparable to the width is visible"
            )
        out.append(
            Claim(
                q,
                f"{paper_b}-bit",
                "; ".join(parts),
                status,
                expl + f" (criterion: smallest width from which every wider one is within "
                f"{analysis.TOLERANCE:.0%} of fp, mean over scenes)",
            )
        )
    return out


def _sigma_claim(inputs: Inputs) -> Claim:
    df = inputs.kind("variability")
    q = "tolerable sigma(V_TH)"
    if df.empty:
        return Claim(
            q, "< 20 mV", "-", "not measured", "no variability sweep among the inputs (cimloc sweep variability)"
        )
    s = analysis.variability_summary(df)
    s = s[s["scene"] == "all"]
    parts = [
        f"{r['mode']}, {r['cim_mode']}'s array: up to {r['tolerable_sigma_mV']:g} mV (median RMSE "
        f"at 0 mV {r['rmse_at_0_m']:.3f} m, {r['trials']} runs per sigma over the scenes)"
        for _, r in s.iterrows()
        if r["tolerable_sigma_mV"] is not None
    ]
    vals = [r["tolerable_sigma_mV"] for _, r in s.iterrows() if r["tolerable_sigma_mV"] is not None]
    if not vals:
        return Claim(q, "< 20 mV", "-", "not measured", "the variability sweep lacks sigma = 0")
    lo = min(vals)
    status = "agrees" if lo >= 10 and lo <= 30 else "gap"
    if status == "agrees":
        expl = "the RMSE stays within 25% of the no-variability baseline up to about the paper's bound"
    elif lo > 30:
        expl = (
            "more tolerant than the paper: our card's sensitivities dmu/dVth spread each "
            "component's peak by about sigma(V_TH) in volts, small against the component width "
            "the DAC scale gives our maps"
        )
    else:
        expl = (
            "less tolerant than the paper: a peak shift of sigma(V_TH) is a larger fraction of "
            "our components' width in volts than in the paper's design"
        )
    return Claim(
        q,
        "< 20 mV",
        "; ".join(parts),
        status,
        expl + f" (criterion: median RMSE within {analysis.TOLERANCE:.0%} of sigma = 0)",
    )


def energy_claims(chip: dict | None) -> list[Claim]:
    """Power, frame time, breakdown and the digital ratio from the CIM energy model.

    ``chip`` (see :func:`cimloc.studies.report.pipeline.chip_numbers`) holds ``power_uW``,
    ``frame_ms``, ``shares`` (``adc``, ``dac``, ``array`` in %), ``ratio_vs_digital`` and
    ``from_paper`` (which parameters the preset took from the paper).
    """
    names = [
        "power while processing a frame",
        "frame time (100 particles)",
        "power split log-ADC / DAC / array",
        "energy efficiency against 8-bit digital GMM",
    ]
    paper = [
        f"~{PAPER['power_uW']:g} uW",
        f"{PAPER['frame_ms']} ms",
        "74% / 19% / 7%",
        f"~{PAPER['ratio_vs_digital']:g}x",
    ]
    if chip is None:
        return [
            Claim(n, p, "-", "not measured", "the CIM energy model is not available in this install")
            for n, p in zip(names, paper)
        ]
    src = chip.get("from_paper", "")
    out = []
    v = chip["power_uW"]
    out.append(
        Claim(
            names[0],
            paper[0],
            f"{v:.3g} uW",
            "agrees" if _rel(v, PAPER["power_uW"]) <= AGREE else "gap",
            f"converter energies per conversion are calibrated to the paper ({src}); the array's "
            f"power is computed from the card's column currents, so the total agrees to the "
            f"extent the computed array share matches",
        )
    )
    v = chip["frame_ms"]
    out.append(
        Claim(
            names[1],
            paper[1],
            f"{v:.3g} ms",
            "agrees" if _rel(v, PAPER["frame_ms"]) <= 0.05 else "gap",
            "per-pixel latency = DAC + array settling (from our ngspice card) + log-ADC, at the "
            f"paper's ~185 non-zero pixels; {chip.get('latency_note', '')}".strip(),
        )
    )
    sh = chip["shares"]
    arr_ok = abs(sh["array"] - PAPER["split"][2]) <= 3.5
    out.append(
        Claim(
            names[2],
            paper[2],
            f"{sh['adc']:.0f}% / {sh['dac']:.0f}% / {sh['array']:.1f}%",
            "agrees" if arr_ok else "gap",
            "the ADC/DAC ratio follows from the calibration; the array share is ours, from "
            "simulated currents x VDD over a localization's actual inputs"
            + (
                ""
                if arr_ok
                else " and differs from 7% because our card's peak current and "
                "the inputs' distance to the components set it"
            ),
        )
    )
    v = chip["ratio_vs_digital"]
    out.append(
        Claim(
            names[3],
            paper[3],
            f"{v:.3g}x",
            "agrees" if _rel(v, PAPER["ratio_vs_digital"]) <= 0.5 else "gap",
            chip.get(
                "digital_note",
                "the digital pipeline of Fig. 13 at 45 nm per-operation energies for the same workload and frame rate",
            ),
        )
    )
    return out


def build_claims(inputs: Inputs, chip: dict | None) -> list[Claim]:
    """All rows of the paper-vs-ours table."""
    rows = localization_rows(inputs)
    claims = [
        _error_claim(
            rows,
            ("hmgm",),
            "localization error, software (float HMGM)",
            PAPER["error_software_m"],
            "cimloc localize --backend hmgm, or a precision sweep",
        ),
        _error_claim(
            rows,
            ("cim",),
            "localization error, hardware model (CIM)",
            PAPER["error_hardware_m"],
            "cimloc localize --backend cim, or a variability sweep",
        ),
    ]
    claims += energy_claims(chip)
    claims += _bits_claims(inputs)
    claims.append(_sigma_claim(inputs))
    return claims
