"""The plain-text energy report that ``cimloc energy`` prints: each term, then cimloc beside the paper."""

from __future__ import annotations

from cimloc.cim.energy import PAPER_REFERENCE

__all__ = ["report_table", "comparison_rows"]

_PAPER_PART = {"log_adc": "74% (TIA included)", "dac": "19%", "array": "7%"}


def _grid(head: tuple, rows: list) -> list[str]:
    w = [max(len(str(r[i])) for r in [head, *rows]) for i in range(len(head))]
    fmt = "  ".join(f"{{:<{x}}}" for x in w)
    line = fmt.format(*head)
    return [line, "-" * len(line)] + [fmt.format(*r) for r in rows]


def comparison_rows(rep) -> list[tuple[str, str, str, str]]:
    """``(quantity, cimloc, paper, status)`` rows; status ``calibrated`` when the preset took it from the paper."""
    P = PAPER_REFERENCE
    lat = rep.latency_ns
    e_cal = "calibrated" if rep.energy_calibrated else "computed"
    t_cal = "calibrated" if rep.latency_calibrated else "computed"
    pl = P["latency_ns"]
    rows = [
        (
            "per-pixel latency",
            f"{lat['total']:.1f} ns (DAC {lat['dac']:.2f} + array {lat['array_settle']:.2f} + TIA {lat['tia']:.2f}"
            f" + log-ADC {lat['log_adc']:.2f})",
            f"{P['pixel_ns']:.0f} ns ({pl['dac']:.0f} + {pl['array_settle']:.0f} + {pl['log_adc']:.0f})",
            t_cal,
        ),
        (
            "frame time",
            f"{rep.frame_time_s * 1e3:.3f} ms ({rep.particles} particles x {rep.pixels} pixels)",
            f"{P['frame_ms']} ms ({P['particles']} x ~{P['pixels']})",
            t_cal,
        ),
        ("total power", f"{rep.total_power_W * 1e6:.2f} uW", f"~{P['power_uW']:.0f} uW", e_cal),
        (
            "energy per frame",
            f"{rep.total_energy_J * 1e9:.2f} nJ",
            f"{P['power_uW'] * P['frame_ms']:.1f} nJ",
            e_cal,
        ),
    ]
    for k, v in rep.energy_J.items():
        rows.append(
            (
                f"  {k}",
                f"{rep.power_W[k] * 1e6:.3f} uW, {v * 1e9:.3f} nJ, {rep.shares[k] * 100:.1f}%",
                _PAPER_PART.get(k, "- (not in the paper's split)"),
                "computed" if k in ("array", "tia", "banking") else e_cal,
            )
        )
    rows += [
        (
            "digital GMM (Fig. 13)",
            f"{rep.digital_energy_J * 1e9:.1f} nJ/frame, {rep.digital_energy_J / rep.frame_time_s * 1e6:.1f} uW "
            f"({rep.digital_tuples} tuples), arithmetic only {rep.digital_arith_energy_J * 1e9:.1f} nJ",
            "-",
            "computed",
        ),
        (
            "ratio digital / CIM",
            f"{rep.ratio_vs_digital:.1f}x (arithmetic only {rep.ratio_vs_digital_arith:.1f}x)",
            f"~{P['ratio_vs_digital']:.0f}x",
            e_cal,
        ),
    ]
    return rows


def report_table(rep) -> str:
    """Every energy term (value, formula, source), the latency, and the comparison with the paper."""
    tot = rep.total_energy_J
    rows = [
        (
            t.part,
            t.name,
            f"{t.energy_J * 1e9:.4g}",
            f"{t.energy_J / rep.frame_time_s * 1e6:.4g}",
            f"{100 * t.energy_J / tot:.1f}%",
        )
        for t in rep.terms
    ]
    lines = ["energy per frame, term by term"]
    lines += _grid(("part", "term", "nJ/frame", "uW", "share"), rows)
    lines.append("")
    for t in rep.terms:
        lines.append(f"{t.part} / {t.name}: {t.formula}")
        lines.append(f"    source: {t.source}")
    st = rep.settling
    if st:
        how = (
            "array_settle_ns override"
            if st["source"] == "override"
            else f"device card {st['card']} ngspice settling sweep at {st['load_F'] * 1e15:g} fF per column output"
        )
        lines.append(f"array settling: {st['settle_ns']:.3g} ns ({how})")
    lines.append(
        f"array: {rep.activity.physical_columns} columns, mean I_LL {rep.activity.mean_current_A * 1e6:.4g} uA over "
        f"{rep.activity.evaluations} simulated evaluations"
    )
    if rep.from_paper:
        lines.append("taken from the paper (calibrated): " + "; ".join(sorted(rep.from_paper)))
    lines.append("")
    lines.append("cimloc beside the paper (the paper's numbers are comparisons, not inputs)")
    lines += _grid(("quantity", "cimloc", "paper", "ours is"), comparison_rows(rep))
    return "\n".join(lines)
