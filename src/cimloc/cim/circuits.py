"""Energy and latency of the array's periphery from circuit parameters, one formula per function.

Each function is one textbook relation, named for what it computes and citing where it
comes from; :mod:`cimloc.cim.energy` adds them up into a frame.  Units are SI (F, V, A, s, J).

- DAC: a binary-weighted charge-redistribution capacitor array (McCreary and Gray, IEEE
  JSSC 10(6), 1975) whose output a unity-gain buffer drives onto the gate line of every
  column; the line is charged from the supply (:func:`line_charge_energy`) and the buffer
  slews and then settles into it (:func:`slew_time`, :func:`settling_time`).
- log-ADC: a pipeline of 1.5-bit stages with digital correction (Lewis et al., IEEE JSSC
  27(3), 1992), each two comparators and a gain-2 residue amplifier, ending in a 2-bit flash
  (:func:`pipeline_layout`); each residue amplifier settles its load in closed loop with
  feedback factor 1/2 (:func:`residue_amp_time_constant`).
- Comparators: dynamic latches switching their nodes rail to rail once per decision,
  ``C V_DD^2`` (Razavi, "The StrongARM latch", IEEE SSC Magazine 7(2), 2015).
- Bias currents: ``V_DD I t`` while on; transconductance ``gm = (gm/I_D) I``
  (Jespers and Murmann, *Systematic Design of Analog CMOS Circuits*, 2017).
"""

from __future__ import annotations

import math

__all__ = [
    "charge_redistribution_energy",
    "line_charge_energy",
    "gate_line_capacitance",
    "slew_time",
    "settling_time",
    "bias_energy",
    "comparator_energy",
    "pipeline_layout",
    "residue_amp_time_constant",
    "uniform_mean_rise",
]


def charge_redistribution_energy(bits: int, c_unit_F: float, v_ref_V: float) -> float:
    """Mean energy the reference delivers per conversion of a b-bit charge-redistribution DAC (J).

    After a reset, the capacitors of the code's one-bits (``code C_u``) go to ``V_ref`` and the
    rest to ground; the floating top plate settles at ``V_ref code / 2^b``, so the reference
    delivers ``C_u code (V_ref - V_out)`` of charge: ``E = V_ref^2 C_u code (1 - code / 2^b)``.
    Averaged over equally likely codes 0 .. M-1 (M = 2^b): ``V_ref^2 C_u (M^2 - 1) / (6 M)``.
    """
    m = float(1 << int(bits))
    return v_ref_V**2 * c_unit_F * (m * m - 1.0) / (6.0 * m)


def line_charge_energy(c_F: float, vdd_V: float, mean_rise_V: float) -> float:
    """Energy drawn from the supply to raise a capacitive line by ``mean_rise_V`` on average (J).

    Charging ``C`` by ``dV`` through a driver from ``V_DD`` takes ``C dV`` of charge from the
    supply, ``C V_DD dV`` of energy (half of it, for a full swing, lost in the driver);
    discharging takes none.
    """
    return c_F * vdd_V * mean_rise_V


def gate_line_capacitance(columns: int, c_gate_F: float, pitch_m: float, c_wire_F_per_m: float) -> float:
    """Load of one input's gate line across ``columns`` columns: the gates plus the wire (F)."""
    return columns * (c_gate_F + pitch_m * c_wire_F_per_m)


def slew_time(c_F: float, step_V: float, current_A: float) -> float:
    """Time a driver of at most ``current_A`` takes to move ``c_F`` by ``step_V`` (s): ``C dV / I``."""
    return c_F * step_V / current_A


def settling_time(tau_s: float, bits: int) -> float:
    """Single-pole settling to half an LSB of ``bits`` bits: ``tau ln(2^(b+1))`` (s)."""
    return tau_s * (int(bits) + 1) * math.log(2.0)


def bias_energy(vdd_V: float, current_A: float, on_s: float) -> float:
    """Energy of a bias current drawn from the supply while on: ``V_DD I t`` (J)."""
    return vdd_V * current_A * on_s


def comparator_energy(c_F: float, vdd_V: float) -> float:
    """Energy of one dynamic-latch decision that switches ``c_F`` rail to rail: ``C V_DD^2`` (J)."""
    return c_F * vdd_V**2


def pipeline_layout(bits: int) -> tuple[int, int]:
    """``(stages, comparators)`` of an N-bit pipeline of 1.5-bit stages and a final 2-bit flash.

    Each 1.5-bit stage resolves one bit after digital correction with two comparators; the
    2-bit flash that ends the pipeline has three.  N = 1 or 2: the flash alone (2^N - 1).
    """
    n = int(bits)
    if n <= 2:
        return 0, (1 << n) - 1
    return n - 2, 2 * (n - 2) + 3


def residue_amp_time_constant(c_stage_F: float, gm_S: float) -> float:
    """Closed-loop time constant of a gain-2 1.5-bit stage's residue amplifier (s).

    With sampling and feedback capacitors both ``C`` (gain 2) the feedback factor is
    ``beta = 1/2``; the amplifier's load is the next stage's sampling capacitor ``C`` plus the
    feedback capacitor in series with the sampling one, ``C (1 - beta)``: ``C_L = 1.5 C``, so
    ``tau = C_L / (beta gm) = 3 C / gm``.
    """
    return 3.0 * c_stage_F / gm_S


def uniform_mean_rise(span_V: float) -> float:
    """Mean of ``max(V' - V, 0)`` for two independent uniform voltages over ``span_V``: ``span / 6``.

    The expected ``|V' - V|`` of two independent uniforms is ``span / 3``; half of it is rises.
    """
    return span_V / 6.0
