"""The chip's energy numbers for the report (Fig. 12b and the claims table), from whatever measured them.

Two kinds of input carry them: sweep cells (variability at sigma = 0, or the banks sweep's
whole-map cells), whose rows hold the frame time, power, shares and digital ratio at the
paper's workload of 100 particles x 185 pixels; and localization runs of a CIM backend
(``cimloc localize --backend cim``, ``cimloc demo``), whose ``metrics.json`` holds the
chip's report of its last frame (``chip.last_frame``: frame time, power, energy by part,
digital ratio, the preset and which of its fields were solved from the paper).  Sweeps
win when both are present (they are at the paper's workload).
"""

from __future__ import annotations

import numpy as np

from cimloc.studies.report.inputs import Inputs
from cimloc.studies.report.model import Figure, Section, figure_png

__all__ = ["design_point", "chip_numbers", "chip_section"]

_PAPER_SHARES = {"log_adc": 74, "dac": 19, "array": 7}


def _sweep_rows(inputs: Inputs):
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


def _from_sweep(kind: str, rows) -> dict:
    from cimloc.cim import load_preset
    from cimloc.cim.energy import PAPER_REFERENCE, paper_inputs

    k, n = PAPER_REFERENCE["particles"], PAPER_REFERENCE["pixels"]
    parts = {c[6:]: float(rows[c].mean()) for c in rows.columns if c.startswith("share_") and rows[c].notna().any()}
    frame_ms = float(rows["frame_time_ms"].mean())
    return {
        "source": f"the {kind} sweep's {len(rows)} cells at {k} particles x {n} pixels",
        "power_uW": float(rows["power_uW"].mean()),
        "frame_ms": frame_ms,
        "pixel_ns": frame_ms * 1e6 / (k * n),
        "workload": f"{k} x {n}",
        "energy_nJ": float(rows["energy_per_frame_J"].mean()) * 1e9 if "energy_per_frame_J" in rows else None,
        "parts": parts,
        "ratio_vs_digital": float(rows["ratio_vs_digital"].mean()),
        "ratio_vs_digital_arith": float(rows["ratio_vs_digital_arith"].mean()),
        "from_paper": sorted(paper_inputs(load_preset("fgcim45"))),
        "columns": int(rows["physical_columns"].iloc[0]),
    }


def _summary(frames: list[dict]) -> dict:
    """Means over frames (each a chip report's ``brief``) of power, time, energy, shares and per-evaluation parts."""
    shares: dict = {}
    per_eval: dict = {}
    lat: dict = {}
    for f in frames:
        tot = sum(f["energy_J_by_part"].values())
        n = f["particles"] * f["pixels"]
        for p, v in f["energy_J_by_part"].items():
            shares.setdefault(p, []).append(v / tot)
            per_eval.setdefault(p, []).append(v / n)
        for p, v in (f.get("latency_ns") or {}).items():
            lat.setdefault(p, []).append(v)
    mean = lambda key: float(np.mean([f[key] for f in frames]))  # noqa: E731
    return {
        "power_uW": 1e6 * mean("power_W"),
        "frame_ms": 1e3 * mean("frame_time_s"),
        "pixel_ns": float(np.mean([1e9 * f["frame_time_s"] / (f["particles"] * f["pixels"]) for f in frames])),
        "energy_nJ": 1e9 * mean("energy_J"),
        "parts": {p: float(np.mean(v)) for p, v in shares.items()},
        "per_eval_fJ": {p: 1e15 * float(np.mean(v)) for p, v in per_eval.items()},
        "latency_ns": {p: float(np.mean(v)) for p, v in lat.items()},
    }


def _from_runs(inputs: Inputs) -> dict | None:
    frames = []
    for r in inputs.runs:
        chip = r.metrics.get("chip") if isinstance(r.metrics, dict) else None
        last = chip.get("last_frame") if isinstance(chip, dict) else None
        if isinstance(last, dict) and last.get("energy_J_by_part") and last.get("frame_time_s"):
            frames.append((r.path.name, last))
    if not frames:
        return None
    lasts = [f for _, f in frames]
    out = _summary(lasts)
    old = [
        dict(f["paper_calibrated"], particles=f["particles"], pixels=f["pixels"])
        for f in lasts
        if f.get("paper_calibrated")
    ]
    out.update(
        source=f"the last frame of {len(frames)} CIM localization run(s) ({', '.join(n for n, _ in frames)})",
        workload=", ".join(sorted({f"{f['particles']} x {f['pixels']}" for f in lasts})),
        ratio_vs_digital=float(np.mean([f["ratio_vs_digital"] for f in lasts])),
        ratio_vs_digital_arith=float(np.mean([f["ratio_vs_digital_arith"] for f in lasts])),
        from_paper=sorted({k for f in lasts for k in f.get("from_paper", [])}),
        presets=sorted({str(f.get("preset")) for f in lasts}),
        paper_calibrated=_summary(old) if len(old) == len(lasts) else None,
    )
    return out


def design_point(inputs: Inputs) -> dict | None:
    """The chip's numbers from the sweeps (preferred) or the CIM runs, or ``None`` when neither has them.

    Keys: ``source`` (what they come from), ``power_uW``, ``frame_ms``, ``pixel_ns``,
    ``workload``, ``energy_nJ``, ``parts`` (share of each part of the energy, fractions),
    ``ratio_vs_digital``, ``ratio_vs_digital_arith`` and ``from_paper`` (the preset's fields
    that were solved from the paper's results).
    """
    kind, rows = _sweep_rows(inputs)
    if rows is not None:
        return _from_sweep(kind, rows)
    return _from_runs(inputs)


def _split(parts: dict) -> dict:
    return {
        "adc": 100 * (parts.get("log_adc", 0.0) + parts.get("tia", 0.0)),
        "dac": 100 * parts.get("dac", 0.0),
        "array": 100 * parts.get("array", 0.0),
    }


def chip_numbers(inputs: Inputs) -> dict | None:
    """The chip's numbers for the claims table (:func:`design_point`; shares in %, log-ADC with the TIA).

    From runs, ``paper_calibrated`` holds the same numbers for the ``paper-calibrated``
    preset's converters on the same inputs (the earlier operating point), to show beside.
    """
    d = design_point(inputs)
    if d is None:
        return None
    d["shares"] = _split(d["parts"])
    if d.get("paper_calibrated"):
        d["paper_calibrated"]["shares"] = _split(d["paper_calibrated"]["parts"])
    return d


def chip_section(inputs: Inputs) -> Section:
    """Fig. 12(b): power breakdown of the CIM peripherals, from the sweeps or the runs."""
    from cimloc.plotting import pyplot

    sec = Section(
        "fig12",
        "Fig. 12(b) - power breakdown",
        paper="74% log-ADC, 19% DAC, 7% array of about 17 uW at 100 particles x ~185 pixels per 1.33 ms frame.",
    )
    d = design_point(inputs)
    if d is None:
        sec.missing.append(
            "no CIM sweep cells and no CIM localization run with the chip's energy by part among the inputs "
            "(a variability sweep at sigma = 0, or cimloc localize --backend cim)"
        )
        return sec
    shares = d["parts"]
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    names = list(shares)
    x = np.arange(len(names))
    axes[0].bar(x - 0.2, [100 * shares[n] for n in names], 0.4, label="ours")
    axes[0].bar(x + 0.2, [_PAPER_SHARES.get(n, 0) for n in names], 0.4, label="paper")
    axes[0].set_xticks(range(len(names)), names)
    axes[0].set_ylabel("share of power (%)")
    axes[0].legend()
    axes[0].grid(alpha=0.3)
    power = {n: shares[n] * d["power_uW"] for n in names}
    axes[1].pie([max(v, 1e-12) for v in power.values()], labels=[f"{n} {v:.3g} uW" for n, v in power.items()])
    axes[1].set_title(f"total {d['power_uW']:.3g} uW")
    fig.tight_layout()
    how = (
        "some converter energies or latencies solved from the paper (" + ", ".join(d["from_paper"]) + ")"
        if d["from_paper"]
        else "every term computed from the preset's circuit parameters (cimloc energy lists them)"
    )
    sec.figures.append(
        Figure(
            "power breakdown at the design point",
            figure_png(fig),
            f"From {d['source']} ({d['workload']} per frame): {how}; the array's current simulated over "
            "the run's depth points. The paper counts the TIA with its log-ADC.",
        )
    )
    return sec
