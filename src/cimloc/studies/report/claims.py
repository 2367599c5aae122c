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


def _computed(ours: float, paper: float, tol: float) -> str:
    """``agrees`` for a computed quantity within ``tol`` (relative) of the paper's, else ``computed``."""
    return "agrees" if _rel(ours, paper) <= tol else "computed"


def _changes(chip: dict) -> dict[str, tuple[str, str]]:
    """For each energy row, the paper-calibrated preset's number on the same inputs and why ours differs."""
    old = chip.get("paper_calibrated")
    if not old or chip.get("from_paper"):
        return {}
    new_e, old_e = chip["per_eval_fJ"], old["per_eval_fJ"]
    lat, olat = chip.get("latency_ns", {}), old.get("latency_ns", {})

    def fj(d, *parts):
        return sum(d.get(p, 0.0) for p in parts)

    energy_why = (
        f"per pixel evaluation the DACs take {fj(new_e, 'dac'):.3g} fJ (calibrated {fj(old_e, 'dac'):.3g}), "
        f"the log-ADC and TIA {fj(new_e, 'log_adc', 'tia'):.3g} fJ (calibrated {fj(old_e, 'log_adc', 'tia'):.3g}), "
        f"the array {fj(new_e, 'array'):.3g} fJ (calibrated {fj(old_e, 'array'):.3g}: the same static current over "
        "a longer pixel, no output-node term)"
    )
    time_why = "per pixel " + ", ".join(
        f"{k} {lat.get(k, 0.0):.3g} ns (calibrated {olat.get(k, 0.0):.3g})"
        for k in ("dac", "array_settle", "tia", "log_adc")
    )
    osh = old["shares"]
    ratio_old = chip["ratio_vs_digital_arith"] * chip["energy_nJ"] / old["energy_nJ"]
    return {
        "power": (f"{old['power_uW']:.3g} uW", energy_why),
        "time": (f"{old['frame_ms']:.3g} ms ({old['pixel_ns']:.3g} ns per pixel)", time_why),
        "split": (f"{osh['adc']:.0f}% / {osh['dac']:.0f}% / {osh['array']:.1f}%", energy_why),
        "ratio": (f"{ratio_old:.3g}x arithmetic only", f"the CIM's energy per frame changed: {energy_why}"),
    }


def energy_claims(chip: dict | None) -> list[Claim]:
    """Power, frame time, breakdown and the digital ratio from the CIM energy model.

    ``chip`` (see :func:`cimloc.studies.report.chip.chip_numbers`) holds ``power_uW``,
    ``frame_ms``, ``pixel_ns``, ``workload``, ``energy_nJ``, ``shares`` (``adc`` with the
    TIA, ``dac``, ``array`` in %), ``ratio_vs_digital(_arith)``, ``source`` and
    ``from_paper`` (the preset fields solved from the paper's results).  A quantity the
    preset took from the paper is ``calibrated``; a computed one ``agrees`` within the
    tolerance, else it is ``computed`` and the row says why it differs.
    """
    names = [
        "power while processing a frame",
        "frame time (100 particles)",
        "power split log-ADC / DAC / array",
        "energy efficiency against 8-bit digital GMM",
    ]
    paper = [
        f"~{PAPER['power_uW']:g} uW",
        f"{PAPER['frame_ms']} ms (72 ns per pixel)",
        "74% / 19% / 7%",
        f"~{PAPER['ratio_vs_digital']:g}x",
    ]
    if chip is None:
        return [
            Claim(
                n,
                p,
                "-",
                "not measured",
                "no CIM sweep cells and no CIM localization run with the chip's energy among the inputs "
                "(cimloc sweep variability, cimloc localize --backend cim or cimloc demo)",
            )
            for n, p in zip(names, paper)
        ]
    fp = chip.get("from_paper") or []
    e_cal = [k for k in fp if k.endswith("energy_fom_J_per_step")]
    t_cal = [k for k in fp if k in ("dac.latency_ns", "adc.latency_ns", "array_load_F", "array_settle_ns")]
    src = f"from {chip['source']}"
    paper_nJ = PAPER["power_uW"] * PAPER["frame_ms"]
    e = chip.get("energy_nJ")
    out = []
    v = chip["power_uW"]
    if e_cal:
        status, why = (
            "calibrated",
            (
                f"the preset solved {', '.join(e_cal)} from the paper's 74% / 19% of 17 uW, so most of the "
                "total is the paper's by construction; the array's share is computed"
            ),
        )
    else:
        status = _computed(v, PAPER["power_uW"], AGREE)
        why = (
            "every term computed from circuit parameters (cimloc energy lists each with its source); power is "
            f"energy over frame time: {e:.3g} nJ per frame against the paper's {paper_nJ:.3g} nJ, in "
            f"{chip['pixel_ns']:.3g} ns per pixel against its 72 ns"
            if e is not None
            else "every term computed from circuit parameters"
        )
    out.append(Claim(names[0], paper[0], f"{v:.3g} uW ({chip['workload']})", status, f"{why}; {src}"))
    v = chip["pixel_ns"]
    if t_cal:
        status, why = "calibrated", f"the preset took {', '.join(t_cal)} from the paper's 15 + 11 + 46 ns"
    else:
        status = _computed(v, 72.0, AGREE)
        why = (
            "per pixel: DAC buffer slewing and settling into the gate lines of every column, the card's ngspice "
            "settling at each column's output load, the TIA and the 1.5-bit pipeline stages, from their bias "
            "currents and capacitors; the paper gives no circuit parameters for its 15 ns DAC and 46 ns log-ADC"
        )
    out.append(
        Claim(
            names[1],
            paper[1],
            f"{chip['frame_ms']:.3g} ms at {chip['workload']} ({v:.3g} ns per pixel)",
            status,
            f"{why}; the paper's ~185 pixels are themselves implied by its 1.33 ms at 72 ns; {src}",
        )
    )
    sh = chip["shares"]
    if e_cal:
        status, why = "calibrated", "the log-ADC / DAC ratio is the calibration's; the array share is computed"
    else:
        status = (
            "agrees"
            if all(abs(sh[k] - p) <= 5.0 for k, p in zip(("adc", "dac", "array"), PAPER["split"]))
            else ("computed")
        )
        why = (
            "computed term by term; ours counts the TIA's bias with the log-ADC as the paper does, gives the "
            "DACs the gate-line load of every column they drive, and the array its static current (the card's "
            "column currents over the run's inputs) and the switching of every column output node"
        )
    out.append(
        Claim(
            names[2],
            paper[2],
            f"{sh['adc']:.0f}% / {sh['dac']:.0f}% / {sh['array']:.1f}%",
            status,
            f"{why}; {src}",
        )
    )
    v = chip["ratio_vs_digital"]
    va = chip.get("ratio_vs_digital_arith", float("nan"))
    status = "calibrated" if e_cal else _computed(va, PAPER["ratio_vs_digital"], 0.5)
    out.append(
        Claim(
            names[3],
            paper[3],
            f"{va:.3g}x arithmetic only, {v:.3g}x with memory reads",
            status,
            "the digital pipeline of Fig. 13 at Horowitz's 45 nm per-operation energies (ISSCC 2014) for the "
            "same K x N x M tuples at the same frame rate, M the map's components; the paper neglects memory "
            "reads and states neither its tuple count nor its per-operation energies"
            + ("; the CIM side is calibrated" if e_cal else "")
            + f"; {src}",
        )
    )
    changes = _changes(chip)
    for c, key in zip(out, ("power", "time", "split", "ratio")):
        ch = changes.get(key)
        if ch:
            c.ours += f"; paper-calibrated preset on the same inputs: {ch[0]}"
            c.explanation += f". Against the paper-calibrated preset on the same inputs: {ch[1]}"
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
