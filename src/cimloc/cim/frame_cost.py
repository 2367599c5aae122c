"""Latency and energy terms of one frame of the FG-CIM, from the config's circuit parameters.

The formulas are :mod:`cimloc.cim.circuits`; this module applies them to a
:class:`~cimloc.cim.config.CimConfig`, a device card and the array's simulated activity
(:class:`cimloc.cim.energy.ArrayActivity`), one :class:`EnergyTerm` per physical term, each
with its formula (numbers filled in) and the preset's source for its parameters.  A
converter whose preset gives ``energy_fom_J_per_step`` or ``latency_ns`` uses that instead
(the ``paper-calibrated`` preset).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cimloc.cim import circuits as cc
from cimloc.cim.config import CimConfig
from cimloc.cim.errors import CimError

__all__ = [
    "EnergyTerm",
    "array_settling",
    "gate_line_F",
    "adc_conversion_ns",
    "pixel_latency_ns",
    "frame_time_s",
    "card_output_swing_V",
    "energy_terms",
]


def array_settling(config: CimConfig, card) -> dict:
    """The array's settling time and where it comes from.

    Returns
    -------
    dict
        ``settle_ns`` (ns); ``load_F``, the config's ``array_load_F`` (F); ``source``:
        ``"card"`` (the card's ``settle_ns_at(load_F)``) or ``"override"``
        (``array_settle_ns``); ``card`` (``"<pdk> <corner>"``) and the card's own
        ``card_load_F`` and ``card_settle_ns``.

    Raises
    ------
    CimError
        When the card was not simulated at loads around ``array_load_F``.
    """
    from cimloc.errors import InputError

    out = {
        "load_F": float(config.array_load_F),
        "card": f"{card.pdk} {card.corner}",
        "card_load_F": float(card.c_load_F),
        "card_settle_ns": float(card.settle_ns),
    }
    if config.array_settle_ns is not None:
        return {"settle_ns": float(config.array_settle_ns), "source": "override", **out}
    try:
        t = card.settle_ns_at(config.array_load_F)
    except InputError as exc:
        raise CimError(str(exc), field="array_load_F") from None
    return {"settle_ns": float(t), "source": "card", **out}


def gate_line_F(config: CimConfig, columns: int) -> float:
    """Capacitance of one DAC's gate line across ``columns`` columns (F)."""
    return cc.gate_line_capacitance(
        columns, config.gate_capacitance_F, config.column_pitch_m, config.wire_capacitance_F_per_m
    )


def _dac_ns(config: CimConfig, columns: int) -> float:
    d = config.dac
    if d.latency_ns is not None:
        return float(d.latency_ns)
    c = gate_line_F(config, columns)
    tau = c / (d.buffer_gm_over_id * d.buffer_bias_A)
    return 1e9 * (cc.slew_time(c, d.v_hi_V - d.v_lo_V, d.buffer_bias_A) + cc.settling_time(tau, d.bits))


def _adc_stage_ns(config: CimConfig) -> float:
    a = config.adc
    tau = cc.residue_amp_time_constant(a.stage_capacitance_F, a.gm_over_id * a.stage_bias_A)
    return a.comparator_ns + 1e9 * cc.settling_time(tau, a.bits)


def adc_conversion_ns(config: CimConfig) -> float:
    """One log-ADC conversion (ns): ``adc.latency_ns`` if set, else its pipeline stages and flash decision."""
    a = config.adc
    if a.latency_ns is not None:
        return float(a.latency_ns)
    stages, _ = cc.pipeline_layout(a.bits)
    return stages * _adc_stage_ns(config) + a.comparator_ns


def _tia_ns(config: CimConfig) -> float:
    t, a = config.tia, config.adc
    if t.bias_A == 0.0:
        return 0.0
    return 1e9 * cc.settling_time(a.stage_capacitance_F / (t.gm_over_id * t.bias_A), a.bits)


def pixel_latency_ns(config: CimConfig, card, columns: int | None = None) -> dict:
    """Per-pixel latency parts (ns): DAC, array settling, TIA, log-ADC and their total.

    ``columns``: the columns the DACs drive (default the config's budget).
    """
    cols = config.columns if columns is None else int(columns)
    parts = {
        "dac": _dac_ns(config, cols),
        "array_settle": array_settling(config, card)["settle_ns"],
        "tia": _tia_ns(config),
        "log_adc": adc_conversion_ns(config),
    }
    parts["total"] = sum(parts.values())
    return parts


def frame_time_s(config: CimConfig, card, particles: int, pixels: int, columns: int | None = None) -> float:
    """Time to evaluate ``particles x pixels`` pixel projections, one after another (s)."""
    return particles * pixels * pixel_latency_ns(config, card, columns)["total"] * 1e-9


@dataclass(frozen=True)
class EnergyTerm:
    """One term of a frame's energy: its part, name, value, formula (with numbers) and source."""

    part: str
    name: str
    energy_J: float
    formula: str
    source: str


def card_output_swing_V(card) -> float:
    """The output swing of the card's ngspice transient (V): max - min of ``vout_V``."""
    tr = (getattr(card, "curves", None) or {}).get("transient") or {}
    v = tr.get("vout_V")
    if not v:
        raise CimError("the device card has no transient output curve (curves.transient.vout_V)", field="device_card")
    return float(np.max(v) - np.min(v))


def energy_terms(config: CimConfig, card, activity, particles: int, pixels: int) -> tuple[list[EnergyTerm], dict]:
    """Every energy term of one frame of ``particles x pixels`` evaluations, and the latency parts (ns)."""
    n = particles * pixels
    cols = int(activity.physical_columns)
    lat = pixel_latency_ns(config, card, cols)
    t_frame = n * lat["total"] * 1e-9
    vdd = float(card.vdd_V)
    src = config.source_of
    d, a, t = config.dac, config.adc, config.tia
    terms = []

    def add(part, name, e, formula, source):
        terms.append(EnergyTerm(part, name, float(e), formula, source))

    # DACs
    if d.calibrated_energy_J is not None:
        e = d.calibrated_energy_J
        add(
            "dac",
            "conversions",
            n * d.count * e,
            f"K N x {d.count} x fom 2^{d.bits} = {e * 1e15:.4g} fJ each",
            src("dac.energy_fom_J_per_step"),
        )
    else:
        span = d.v_hi_V - d.v_lo_V
        e_arr = cc.charge_redistribution_energy(d.bits, d.unit_capacitance_F, span)
        add(
            "dac",
            "capacitor arrays",
            n * d.count * e_arr,
            f"K N x {d.count} x V_ref^2 C_u (M^2-1)/(6M), C_u {d.unit_capacitance_F * 1e15:g} fF, M 2^{d.bits}: "
            f"{e_arr * 1e15:.4g} fJ each",
            src("dac.unit_capacitance_F"),
        )
        c_line = gate_line_F(config, cols)
        rises = activity.dac_rise_V or (cc.uniform_mean_rise(span),) * d.count
        rise = float(np.mean(rises))
        add(
            "dac",
            "gate lines",
            n * d.count * cc.line_charge_energy(c_line, vdd, rise),
            f"K N x {d.count} x C_line VDD mean rise {rise * 1e3:.4g} mV; C_line {c_line * 1e15:.4g} fF = {cols} "
            f"columns x (C_gate {config.gate_capacitance_F * 1e15:.3g} fF + {config.column_pitch_m * 1e6:g} um x "
            f"{config.wire_capacitance_F_per_m * 1e9:g} fF/um)",
            f"{src('gate_capacitance_F')}; rise "
            + ("counted from the inputs" if activity.dac_rise_V else "of uniform random codes (span/6)"),
        )
        e_buf = cc.bias_energy(vdd, d.buffer_bias_A, lat["dac"] * 1e-9)
        add(
            "dac",
            "line buffers",
            n * d.count * e_buf,
            f"K N x {d.count} x VDD I_buf t_DAC, I_buf {d.buffer_bias_A * 1e6:g} uA, t_DAC {lat['dac']:.3g} ns",
            src("dac.buffer_bias_A"),
        )
    # log-ADC
    if a.calibrated_energy_J is not None:
        e = a.calibrated_energy_J
        add(
            "log_adc",
            "conversions",
            n * e,
            f"K N x fom 2^{a.bits} = {e * 1e15:.4g} fJ each",
            src("adc.energy_fom_J_per_step"),
        )
    else:
        stages, comps = cc.pipeline_layout(a.bits)
        t_st = _adc_stage_ns(config) * 1e-9
        add(
            "log_adc",
            "residue amplifiers",
            n * stages * cc.bias_energy(vdd, a.stage_bias_A, t_st),
            f"K N x {stages} stages x VDD I_stage t_stage, I_stage {a.stage_bias_A * 1e6:g} uA, "
            f"t_stage {t_st * 1e9:.3g} ns",
            src("adc.stage_bias_A"),
        )
        add(
            "log_adc",
            "sampling capacitors",
            n * stages * a.stage_capacitance_F * a.v_range_V**2,
            f"K N x {stages} stages x C_s V_range^2, C_s {a.stage_capacitance_F * 1e15:g} fF",
            src("adc.stage_capacitance_F"),
        )
        add(
            "log_adc",
            "comparators",
            n * comps * cc.comparator_energy(a.comparator_capacitance_F, vdd),
            f"K N x {comps} comparators x C_comp VDD^2, C_comp {a.comparator_capacitance_F * 1e15:g} fF",
            src("adc.comparator_capacitance_F"),
        )
    # TIA
    if t.bias_A > 0.0:
        add(
            "tia",
            "op-amp bias",
            cc.bias_energy(vdd, t.bias_A, t_frame),
            f"VDD I_TIA T_frame, I_TIA {t.bias_A * 1e6:g} uA",
            src("tia.bias_A"),
        )
    # array
    add(
        "array",
        "static column current",
        vdd * activity.mean_current_A * t_frame,
        f"VDD mean(I_LL) T_frame, mean(I_LL) {activity.mean_current_A * 1e6:.4g} uA over {activity.evaluations} "
        "simulated evaluations",
        f"device card {card.pdk} {card.corner} (ngspice fit) over the run's inputs",
    )
    if config.output_toggle_rate > 0.0:
        swing = card_output_swing_V(card)
        c_node = config.array_load_F + config.output_node_capacitance_F
        add(
            "array",
            "column output nodes",
            n * config.output_toggle_rate * cols * c_node * vdd * swing,
            f"K N x {config.output_toggle_rate:g} rises x {cols} columns x C_node VDD dV, C_node "
            f"{c_node * 1e15:.3g} fF, dV {swing:.3g} V (card transient)",
            f"{src('output_node_capacitance_F')}; {src('output_toggle_rate')}",
        )
    if config.banking.enabled:
        b = config.banking
        add(
            "banking",
            "decode and bank switches",
            n * (b.decode_energy_J + activity.bank_switch_fraction * b.switch_capacitance_F * vdd**2),
            f"K N x (E_decode + {activity.bank_switch_fraction:.3g} x C_switch VDD^2)",
            src("banking"),
        )
    return terms, lat
