"""Typed, validated configuration of the FG-CIM likelihood engine, and its hardware presets.

A :class:`CimConfig` holds every design parameter of the array of Fig. 5: the input DACs,
the TIA and the logarithmic ADC (eq. 14), the column budget, threshold-voltage programming
(Fig. 6), device-to-device variability, banking, the lookup-table fast path, the energy
model and the digital GMM baseline of Fig. 13.  Presets are JSON files shipped in
``cimloc/data/presets/``: ``fgcim45``, the paper's design point with every converter and
array energy computed from stated circuit parameters (the default), and
``paper-calibrated``, the same array with the converter energies and latencies solved
from the paper's own power split and frame time; each preset has a ``sources`` table that
says where every number comes from.

Where a parameter exists in IBM's aihwkit (``IOParameters``), the config exposes the name a
user of that toolkit knows as a read-only property: ``inp_res`` / ``inp_bound`` for the
DACs, ``out_res`` / ``out_bound`` for the ADC (resolution = 1 / number of steps).

Every field is checked on construction; a bad value raises :class:`CimError` naming the
field (and the preset file when loaded from one) and what was expected.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from functools import partial
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from cimloc.cim.errors import CimError
from cimloc.fields import check_choice, check_flag, check_int, check_number, field_name
from cimloc.fileio import read_json, write_json

WIDTH_MODES = ("device", "metres")
#: What a column computes: the card's column model, or exactly the map's eq. 11 component.
COLUMN_MODELS = ("device", "map")

__all__ = [
    "DACConfig",
    "ADCConfig",
    "TIAConfig",
    "ProgrammingConfig",
    "VariabilityConfig",
    "BankingConfig",
    "LUTConfig",
    "DigitalBaselineConfig",
    "CimConfig",
    "WIDTH_MODES",
    "COLUMN_MODELS",
    "load_preset",
    "list_presets",
]


def _err(section: str, name: str, msg: str) -> CimError:
    return CimError(msg, field=field_name(section, name))


_int = partial(check_int, CimError)
_num = partial(check_number, CimError)


def _check_overrides(section: str, converter) -> None:
    """A converter's optional overrides, ``latency_ns`` and ``energy_fom_J_per_step``: non-negative where set."""
    for name in ("latency_ns", "energy_fom_J_per_step"):
        value = getattr(converter, name)
        if value is not None:
            _num(section, name, value, 0.0)


@dataclass(frozen=True)
class DACConfig:
    """The three input DACs (one per axis) that drive the shared gate lines V_X, V_Y, V_Z.

    Each DAC is a binary-weighted charge-redistribution capacitor array followed by a
    unity-gain buffer that drives its gate line across every column (the energy and
    latency model is :mod:`cimloc.cim.circuits`).

    Attributes
    ----------
    bits : int
        Resolution b (1-16); codes 0 .. 2^b - 1 map linearly onto ``[v_lo_V, v_hi_V]``.
    v_lo_V, v_hi_V : float
        Output range (V); the map's bounding box (or a bank's tile) fills it.
    count : int
        Number of DACs converting per pixel (3: one per axis).
    unit_capacitance_F : float
        Unit capacitor C_u of the capacitor array (F); the array holds 2^b C_u.
    buffer_bias_A : float
        Quiescent current of the line buffer (A), on while the DAC converts; it is also the
        buffer's slew current.
    buffer_gm_over_id : float
        Transconductance efficiency gm/I_D of the buffer's input pair (1/V).
    latency_ns : float or None
        Overrides the conversion time (ns); ``None`` computes it from the buffer's slewing
        and settling into the gate-line load.
    energy_fom_J_per_step : float or None
        Overrides the whole energy of one conversion with ``fom * 2^bits`` (J per step, the
        paper-calibrated preset); ``None`` computes it from the circuit.
    """

    bits: int = 8
    v_lo_V: float = 0.0
    v_hi_V: float = 1.0
    count: int = 3
    unit_capacitance_F: float = 1e-15
    buffer_bias_A: float = 20e-6
    buffer_gm_over_id: float = 15.0
    latency_ns: float | None = None
    energy_fom_J_per_step: float | None = None

    def __post_init__(self):
        s = "dac"
        _int(s, "bits", self.bits, 1, 16)
        _num(s, "v_lo_V", self.v_lo_V)
        _num(s, "v_hi_V", self.v_hi_V)
        if not self.v_hi_V > self.v_lo_V:
            raise _err(s, "v_hi_V", f"expected v_hi_V > v_lo_V, got [{self.v_lo_V}, {self.v_hi_V}] V")
        _int(s, "count", self.count, 1, 64)
        _num(s, "unit_capacitance_F", self.unit_capacitance_F, 0.0, 1e-9)
        _num(s, "buffer_bias_A", self.buffer_bias_A, 0.0, 1.0, lo_open=True)
        _num(s, "buffer_gm_over_id", self.buffer_gm_over_id, 0.0, 40.0, lo_open=True)
        _check_overrides(s, self)

    @property
    def levels(self) -> int:
        """Number of DAC codes, 2^bits."""
        return 1 << int(self.bits)

    @property
    def lsb_V(self) -> float:
        """Voltage step between adjacent codes (V)."""
        return (self.v_hi_V - self.v_lo_V) / (self.levels - 1)

    @property
    def inp_res(self) -> float:
        """aihwkit's ``inp_res``: resolution as 1 / number of steps (``1 / (2^bits - 1)``)."""
        return 1.0 / (self.levels - 1)

    @property
    def inp_bound(self) -> tuple[float, float]:
        """aihwkit's ``inp_bound``, here the DAC output range ``(v_lo_V, v_hi_V)`` in volts."""
        return (self.v_lo_V, self.v_hi_V)

    @property
    def calibrated_energy_J(self) -> float | None:
        """The overriding energy of one conversion, ``fom * 2^bits`` (J), or ``None``."""
        return None if self.energy_fom_J_per_step is None else self.energy_fom_J_per_step * self.levels


@dataclass(frozen=True)
class ADCConfig:
    """The N-bit logarithmic pipelined ADC of Fig. 5b (eq. 14).

    A pipeline of 1.5-bit stages (two comparators and a gain-2 residue amplifier each)
    ending in a 2-bit flash; the energy and latency model is :mod:`cimloc.cim.circuits`.

    Attributes
    ----------
    bits : int
        Resolution N (1-16).
    code_efficiency : float
        The code efficiency factor C of eq. 14 (> 1): the ADC spans ``[V_range / C, V_range]``,
        so ``ln C`` is its dynamic range in nats and ``ln C / 2^N`` its step.
    v_range_V : float
        ``V_range`` of eq. 14 (V), the full-scale input.
    stage_capacitance_F : float
        Sampling capacitor of each stage, equal to its feedback capacitor (F).
    stage_bias_A : float
        Bias current of each stage's residue amplifier (A), on during the stage's slot.
    gm_over_id : float
        Transconductance efficiency of the residue amplifiers (1/V).
    comparator_capacitance_F : float
        Capacitance one comparator decision switches rail to rail (F).
    comparator_ns : float
        Decision time of one comparator (ns).
    latency_ns : float or None
        Overrides the conversion time (ns); ``None`` computes it from the stages.
    energy_fom_J_per_step : float or None
        Overrides the energy of one conversion, TIA included, with ``fom * 2^N`` (J per
        step, the paper-calibrated preset); ``None`` computes it from the stages.
    """

    bits: int = 8
    code_efficiency: float = 2.0**20
    v_range_V: float = 1.0
    stage_capacitance_F: float = 20e-15
    stage_bias_A: float = 5e-6
    gm_over_id: float = 15.0
    comparator_capacitance_F: float = 10e-15
    comparator_ns: float = 0.3
    latency_ns: float | None = None
    energy_fom_J_per_step: float | None = None

    def __post_init__(self):
        s = "adc"
        _int(s, "bits", self.bits, 1, 16)
        _num(s, "code_efficiency", self.code_efficiency, 1.0, lo_open=True)
        _num(s, "v_range_V", self.v_range_V, 0.0, lo_open=True)
        _num(s, "stage_capacitance_F", self.stage_capacitance_F, 0.0, 1e-9, lo_open=True)
        _num(s, "stage_bias_A", self.stage_bias_A, 0.0, 1.0, lo_open=True)
        _num(s, "gm_over_id", self.gm_over_id, 0.0, 40.0, lo_open=True)
        _num(s, "comparator_capacitance_F", self.comparator_capacitance_F, 0.0, 1e-9)
        _num(s, "comparator_ns", self.comparator_ns, 0.0)
        _check_overrides(s, self)

    @property
    def levels(self) -> int:
        """Number of ADC codes, 2^bits."""
        return 1 << int(self.bits)

    @property
    def nats_per_code(self) -> float:
        """Step of the log-ADC in natural-log units, ``ln C / 2^N``."""
        return float(np.log(self.code_efficiency)) / self.levels

    @property
    def out_res(self) -> float:
        """aihwkit's ``out_res``: resolution as 1 / number of steps (``1 / (2^bits - 1)``)."""
        return 1.0 / (self.levels - 1)

    @property
    def out_bound(self) -> float:
        """aihwkit's ``out_bound``, here the ADC full scale ``V_range`` (V)."""
        return self.v_range_V

    @property
    def calibrated_energy_J(self) -> float | None:
        """The overriding energy of one conversion, ``fom * 2^bits`` (J), or ``None``."""
        return None if self.energy_fom_J_per_step is None else self.energy_fom_J_per_step * self.levels


@dataclass(frozen=True)
class TIAConfig:
    """The transimpedance amplifier that turns the summed column current ``I_LL`` into ``V_IN``.

    Attributes
    ----------
    gain_ohm : float or None
        Feedback resistance (ohm).  ``None``: chosen when the array is programmed so that
        ``headroom`` times the largest single-component peak current (``I0`` times its
        column count) reaches the ADC's ``V_range``.
    headroom : float
        Factor over the largest component peak kept below full scale (>= 1), for
        overlapping components.
    bias_A : float
        Quiescent current of the TIA's op-amp (A), on through the whole frame; 0 when its
        energy is counted elsewhere (the paper-calibrated preset counts it with the log-ADC).
    gm_over_id : float
        Transconductance efficiency of its input pair (1/V).
    """

    gain_ohm: float | None = None
    headroom: float = 2.0
    bias_A: float = 5e-6
    gm_over_id: float = 15.0

    def __post_init__(self):
        if self.gain_ohm is not None:
            _num("tia", "gain_ohm", self.gain_ohm, 0.0, lo_open=True)
        _num("tia", "headroom", self.headroom, 1.0)
        _num("tia", "bias_A", self.bias_A, 0.0, 1.0)
        _num("tia", "gm_over_id", self.gm_over_id, 0.0, 40.0, lo_open=True)


@dataclass(frozen=True)
class ProgrammingConfig:
    """Threshold-voltage programming of the floating gates (Fig. 6), program-and-verify ISPP.

    Attributes
    ----------
    mean_bits : int
        Programming precision of each pair's shift D: 2^mean_bits levels over
        ``[-dvth_max_V, +dvth_max_V]`` (1-16).
    dvth_max_V : float
        Largest |D| the floating gate is programmed to (V).
    step_V : float
        Threshold shift per coarse ISPP pulse in steady state (V): the pulse amplitude
        grows by this much each pulse, and so does V_TH.  Coarse pulses run until the cell
        is within ``step_V`` of its target.
    fine_step_V : float
        Shift per fine ISPP pulse (V), used inside the coarse window (two-step
        coarse/fine program-and-verify, as in multi-level NAND flash).
    verify_tol_V : float
        Verify tolerance (V): a cell passes verify when ``|V_TH - target| <= verify_tol_V``;
        must be at least ``fine_step_V / 2`` so a pulse cannot jump over the window.
    pulse_sigma : float
        Relative pulse-to-pulse spread of the shift (a Gaussian, dimensionless).
    max_pulses : int
        Pulses after which a cell that has not passed verify is reported unconverged.
    inhibit_disturb_V : float
        V_TH shift an inhibited (already verified or unselected) cell of the same row takes
        per pulse applied to its row (V, signed; 0 = perfect inhibit).
    """

    mean_bits: int = 8
    dvth_max_V: float = 0.6
    step_V: float = 0.01
    fine_step_V: float = 0.002
    verify_tol_V: float = 0.001
    pulse_sigma: float = 0.05
    max_pulses: int = 400
    inhibit_disturb_V: float = 0.0

    def __post_init__(self):
        s = "programming"
        _int(s, "mean_bits", self.mean_bits, 1, 16)
        _num(s, "dvth_max_V", self.dvth_max_V, 0.0, lo_open=True)
        _num(s, "step_V", self.step_V, 0.0, lo_open=True)
        _num(s, "fine_step_V", self.fine_step_V, 0.0, lo_open=True)
        if self.fine_step_V > self.step_V:
            raise _err(s, "fine_step_V", f"expected fine_step_V <= step_V = {self.step_V} V, got {self.fine_step_V} V")
        _num(s, "verify_tol_V", self.verify_tol_V, 0.0, lo_open=True)
        if self.fine_step_V > 2.0 * self.verify_tol_V:
            raise _err(
                s,
                "verify_tol_V",
                f"expected verify_tol_V >= fine_step_V / 2 = "
                f"{self.fine_step_V / 2} V (else a pulse can jump over the verify window), "
                f"got {self.verify_tol_V} V",
            )
        _num(s, "pulse_sigma", self.pulse_sigma, 0.0, 1.0)
        _int(s, "max_pulses", self.max_pulses, 1, 10**7)
        _num(s, "inhibit_disturb_V", self.inhibit_disturb_V)

    @property
    def mean_step_V(self) -> float:
        """Grid step of the programmed shifts (V): ``2 dvth_max_V / (2^mean_bits - 1)``."""
        return 2.0 * self.dvth_max_V / ((1 << int(self.mean_bits)) - 1)


@dataclass(frozen=True)
class VariabilityConfig:
    """Device-to-device threshold-voltage variability (Fig. 11).

    Attributes
    ----------
    sigma_vth_V : float
        Standard deviation of each transistor's V_TH offset (V); 0 = no variability.
    """

    sigma_vth_V: float = 0.0

    def __post_init__(self):
        _num("variability", "sigma_vth_V", self.sigma_vth_V, 0.0, 1.0)


@dataclass(frozen=True)
class ReadNoiseConfig:
    """Read noise of one conversion: the column current's noise at the TIA and the log-ADC's errors.

    The formulas live in :mod:`cimloc.cim.noise`.

    Attributes
    ----------
    enabled : bool
        Draw the read noise in every conversion of the array's evaluation (seeded by
        ``program_array``'s seed, so a run is reproducible).  Off by default: a noisy
        conversion needs the column currents, i.e. the direct path, which is slower than the
        lookup tables (which hold noiseless codes).
    temp_C : float
        Temperature of the TIA's feedback resistor (degrees Celsius), 27 C as the card's simulations.
    bandwidth_Hz : float or None
        Noise bandwidth of the TIA (Hz).  ``None``: the equivalent noise bandwidth of a
        single pole that settles to 1 % within the log-ADC's conversion time ``t``,
        ``ln(100) / (4 t)`` (:func:`cimloc.cim.noise.noise_bandwidth_Hz`).
    adc_sigma_lsb : float
        RMS error of the log-ADC's conversion in LSB from its comparators and residue stages
        (after the 1.5-bit stages' digital redundancy corrects the comparator offsets, what is
        left is the stages' gain and settling error).  0.3 LSB, the DNL of 8-bit pipelined
        converters (ours: an assumption, not a measurement).
    """

    enabled: bool = False
    temp_C: float = 27.0
    bandwidth_Hz: float | None = None
    adc_sigma_lsb: float = 0.3

    def __post_init__(self):
        check_flag(CimError, "noise", "enabled", self.enabled)
        _num("noise", "temp_C", self.temp_C, -273.15, 500.0, lo_open=True)
        if self.bandwidth_Hz is not None:
            _num("noise", "bandwidth_Hz", self.bandwidth_Hz, 0.0, lo_open=True)
        _num("noise", "adc_sigma_lsb", self.adc_sigma_lsb, 0.0, 100.0)


@dataclass(frozen=True)
class BankingConfig:
    """Banked mapping of maps larger than one DAC range holds (ours; see docs/cim-modes.md).

    The map's bounding box is cut into ``tiles`` equal tiles per axis; the coarse part of
    each coordinate (the tile index) selects a bank of columns holding the components
    whose means lie within ``overlap_m`` of that tile, the fine part goes through the
    DACs, whose range spans one tile.

    Attributes
    ----------
    enabled : bool
        Use the banked path (with ``tiles = (1, 1, 1)`` it holds one bank).
    tiles : tuple of 3 int
        Tiles per axis.
    overlap_m : tuple of 3 float
        Margin around each tile (m) within which neighbours' components are also held.
    decode_energy_J : float
        Digital energy to decode the coarse bits and select a bank, per pixel (J).
    switch_capacitance_F : float
        Capacitance switched when consecutive pixels select different banks (the gate
        lines and supply header of the bank), charged to VDD (F).
    """

    enabled: bool = False
    tiles: tuple[int, int, int] = (1, 1, 1)
    overlap_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    decode_energy_J: float = 0.0
    switch_capacitance_F: float = 0.0

    def __post_init__(self):
        s = "banking"
        check_flag(CimError, s, "enabled", self.enabled)
        tiles = self.tiles
        if np.ndim(tiles) == 0:
            tiles = (tiles,) * 3
        if len(tiles) != 3:
            raise _err(s, "tiles", f"expected 3 tile counts, got {list(tiles)}")
        for t in tiles:
            _int(s, "tiles", t, 1, 4096)
        object.__setattr__(self, "tiles", tuple(int(t) for t in tiles))
        ov = self.overlap_m
        if np.ndim(ov) == 0:
            ov = (ov,) * 3
        if len(ov) != 3:
            raise _err(s, "overlap_m", f"expected 3 overlaps (m), got {list(ov)}")
        for o in ov:
            _num(s, "overlap_m", o, 0.0)
        object.__setattr__(self, "overlap_m", tuple(float(o) for o in ov))
        _num(s, "decode_energy_J", self.decode_energy_J, 0.0)
        _num(s, "switch_capacitance_F", self.switch_capacitance_F, 0.0)

    @property
    def n_banks(self) -> int:
        """Number of banks (1 when banking is disabled)."""
        return int(np.prod(self.tiles)) if self.enabled else 1


@dataclass(frozen=True)
class LUTConfig:
    """The bit-exact lookup-table fast path.

    Attributes
    ----------
    max_MiB : float
        Memory cap for all banks' tables together (MiB); building past it raises.
    """

    max_MiB: float = 2048.0

    def __post_init__(self):
        _num("lut", "max_MiB", self.max_MiB, 0.0, lo_open=True)


@dataclass(frozen=True)
class DigitalBaselineConfig:
    """The 8-bit digital GMM pipeline of Fig. 13, costed per (pixel, particle, component) tuple.

    Attributes
    ----------
    op_energy_pJ : dict
        Energy per operation (pJ) by operation name.
    ops_per_tuple : dict
        Operations per tuple by name (keys of ``op_energy_pJ``).
    memory_ops : tuple of str
        Which of ``ops_per_tuple`` are memory accesses (the paper neglects them; both
        totals are reported).
    source : str
        Where the per-operation energies come from.
    """

    op_energy_pJ: dict = field(default_factory=lambda: {"add8": 0.03, "mult8": 0.2, "sram_read64": 10.0})
    ops_per_tuple: dict = field(default_factory=lambda: {"add8": 7, "mult8": 6, "sram_read64": 2})
    memory_ops: tuple = ("sram_read64",)
    source: str = ""

    def __post_init__(self):
        s = "digital"
        for k, v in self.op_energy_pJ.items():
            _num(s, f"op_energy_pJ.{k}", v, 0.0)
        for k, v in self.ops_per_tuple.items():
            if k not in self.op_energy_pJ:
                raise _err(
                    s, f"ops_per_tuple.{k}", f"no energy for operation {k!r}; known: {sorted(self.op_energy_pJ)}"
                )
            _num(s, f"ops_per_tuple.{k}", v, 0.0)
        object.__setattr__(self, "memory_ops", tuple(self.memory_ops))
        for k in self.memory_ops:
            if k not in self.ops_per_tuple:
                raise _err(s, "memory_ops", f"{k!r} is not one of ops_per_tuple {sorted(self.ops_per_tuple)}")

    def energy_per_tuple_J(self, include_memory: bool = True) -> float:
        """Energy of one (pixel, particle, component) tuple (J)."""
        pj = sum(
            n * self.op_energy_pJ[k]
            for k, n in self.ops_per_tuple.items()
            if include_memory or k not in self.memory_ops
        )
        return pj * 1e-12


_SECTIONS = {
    "dac": DACConfig,
    "adc": ADCConfig,
    "tia": TIAConfig,
    "programming": ProgrammingConfig,
    "variability": VariabilityConfig,
    "banking": BankingConfig,
    "lut": LUTConfig,
    "digital": DigitalBaselineConfig,
    "noise": ReadNoiseConfig,
}


@dataclass(frozen=True)
class CimConfig:
    """The whole FG-CIM design point.

    Attributes
    ----------
    name, description : str
        Preset name and a sentence about it.
    technology_nm : int
        CMOS node (nm).
    device_card : str
        ``"default:<corner>"`` for a card shipped with cimloc, or a path to a card JSON.
    columns : int
        Column budget: the number of inverter columns the map's weights are spread over
        (Fig. 5a; per map, shared out over banks when banking).
    min_columns_per_component : int
        Columns every component gets before the proportional share (0 or 1).
    width_mode : str
        ``"device"``: the physically consistent mode, the map's widths must be the card's
        widths divided by the DAC scale; ``"metres"``: the paper's mode, the map's widths
        are chosen in metres and the array is given them at the DAC scale.
    array_load_F : float
        Capacitance on each column's output node beyond its own transistors' (F): the
        card's ``CL``.  The array's settling time is the device card's
        ``settle_ns_at(array_load_F)`` (its ngspice settling sweep, Fig. 12a).
    array_settle_ns : float or None
        Overrides the array settling time (ns); ``None`` (the default) takes it from the
        card at ``array_load_F``.
    gate_capacitance_F : float
        Charge one column's two gates of one input take per volt of a full input step (F),
        Miller effect included (measured in ngspice, :mod:`cimloc.cim.loads`).
    output_node_capacitance_F : float
        Capacitance of a column's output node from its own transistors (F; ngspice AC).
    column_pitch_m : float
        Pitch of the columns along the gate lines (m).
    wire_capacitance_F_per_m : float
        Capacitance of the gate-line wire per metre (F/m).
    output_toggle_rate : float
        Rising transitions of each column's output node per pixel evaluation (0-1); each
        draws ``C V_DD dV`` with dV the card's transient output swing.
    dac, adc, tia, programming, variability, banking, lut, digital
        The sections (see their classes).
    sources : dict
        Field name -> where its value comes from ("paper: ...", "ours: ...").
    noise : ReadNoiseConfig
        Read noise of a conversion (:mod:`cimloc.cim.noise`).
    column_model : str
        ``"device"`` (default): in device width mode each column is the card's column
        model (eq. 11 with the card's per-input widths and I0 from its ngspice grid, plus
        the leakage floor; in the paper's width mode the columns stay the map's, whose
        widths are not the device's); ``"map"``: each column is exactly the map's eq. 11 component
        (the widths the map was fitted with, the card's tied I0, no floor), the paper's
        idealization, under which the array computes the map's density.
    """

    name: str = "custom"
    description: str = ""
    technology_nm: int = 45
    device_card: str = "default:nom"
    columns: int = 100
    min_columns_per_component: int = 0
    width_mode: str = "device"
    array_load_F: float = 1e-15
    array_settle_ns: float | None = None
    gate_capacitance_F: float = 0.25e-15
    output_node_capacitance_F: float = 0.17e-15
    column_pitch_m: float = 1e-6
    wire_capacitance_F_per_m: float = 0.2e-9
    output_toggle_rate: float = 0.5
    dac: DACConfig = field(default_factory=DACConfig)
    adc: ADCConfig = field(default_factory=ADCConfig)
    tia: TIAConfig = field(default_factory=TIAConfig)
    programming: ProgrammingConfig = field(default_factory=ProgrammingConfig)
    variability: VariabilityConfig = field(default_factory=VariabilityConfig)
    banking: BankingConfig = field(default_factory=BankingConfig)
    lut: LUTConfig = field(default_factory=LUTConfig)
    digital: DigitalBaselineConfig = field(default_factory=DigitalBaselineConfig)
    sources: dict = field(default_factory=dict)
    noise: ReadNoiseConfig = field(default_factory=ReadNoiseConfig)
    column_model: str = "device"

    def __post_init__(self):
        if self.column_model not in COLUMN_MODELS:
            raise _err("", "column_model", f"expected one of {COLUMN_MODELS}, got {self.column_model!r}")
        _int("", "technology_nm", self.technology_nm, 1, 10000)
        _int("", "columns", self.columns, 1, 10**7)
        _int("", "min_columns_per_component", self.min_columns_per_component, 0, 1)
        check_choice(CimError, "", "width_mode", self.width_mode, WIDTH_MODES)
        _num("", "array_load_F", self.array_load_F, 0.0, 1e-9, lo_open=True)
        if self.array_settle_ns is not None:
            _num("", "array_settle_ns", self.array_settle_ns, 0.0)
        _num("", "gate_capacitance_F", self.gate_capacitance_F, 0.0, 1e-9)
        _num("", "output_node_capacitance_F", self.output_node_capacitance_F, 0.0, 1e-9)
        _num("", "column_pitch_m", self.column_pitch_m, 0.0, 1.0)
        _num("", "wire_capacitance_F_per_m", self.wire_capacitance_F_per_m, 0.0, 1e-6)
        _num("", "output_toggle_rate", self.output_toggle_rate, 0.0, 1.0)
        if not isinstance(self.device_card, str) or not self.device_card:
            raise _err("", "device_card", f"expected 'default:<corner>' or a path, got {self.device_card!r}")
        for name, cls in _SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise _err("", name, f"expected a {cls.__name__}, got {type(getattr(self, name)).__name__}")

    # ---- dict / file round trips -------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (the preset file format)."""
        d = dataclasses.asdict(self)
        d["banking"]["tiles"] = list(self.banking.tiles)
        d["banking"]["overlap_m"] = list(self.banking.overlap_m)
        d["digital"]["memory_ops"] = list(self.digital.memory_ops)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, path: str | os.PathLike | None = None) -> CimConfig:
        """Build a config from a dict, rejecting unknown fields and bad values (naming them)."""
        if not isinstance(data, dict):
            raise CimError(f"expected a JSON object, got {type(data).__name__}", path=path)
        known = {f.name for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {}
        try:
            for key, value in data.items():
                if key not in known:
                    raise CimError(f"unknown field (known: {sorted(known)})", field=key)
                if key in _SECTIONS:
                    sec = _SECTIONS[key]
                    if not isinstance(value, dict):
                        raise CimError(f"expected an object, got {value!r}", field=key)
                    sknown = {f.name for f in dataclasses.fields(sec)}
                    for k in value:
                        if k not in sknown:
                            raise CimError(f"unknown field (known: {sorted(sknown)})", field=f"{key}.{k}")
                    try:
                        kwargs[key] = sec(**value)
                    except TypeError as exc:
                        raise CimError(str(exc), field=key) from None
                else:
                    kwargs[key] = value
            return cls(**kwargs)
        except CimError as exc:
            if path is None:
                raise
            raise CimError(str(exc), path=path) from None

    def save(self, path: str | os.PathLike) -> Path:
        """Write the config as a preset JSON file (atomically)."""
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike) -> CimConfig:
        """Read a preset JSON file; errors name the file and the field."""
        return cls.from_dict(read_json(path), path=path)

    def with_overrides(self, overrides: dict[str, Any]) -> CimConfig:
        """A copy with fields replaced; keys are ``"columns"`` or dotted ``"dac.bits"``."""
        d = self.to_dict()
        for key, value in overrides.items():
            parts = key.split(".")
            node = d
            for p in parts[:-1]:
                if p not in node or not isinstance(node[p], dict):
                    raise CimError(f"no such section {p!r}", field=key)
                node = node[p]
            if parts[-1] not in node:
                raise CimError(f"no such field (known: {sorted(node)})", field=key)
            node[parts[-1]] = value
        return CimConfig.from_dict(d)

    def source_of(self, key: str) -> str:
        """Where the value of field ``key`` comes from (``"ours"`` when the preset does not say)."""
        return self.sources.get(key, "ours")


def _presets_dir():
    return resources.files("cimloc").joinpath("data", "presets")


def list_presets() -> list[str]:
    """Names of the presets shipped with cimloc."""
    return sorted(p.name[:-5] for p in _presets_dir().iterdir() if p.name.endswith(".json"))


def load_preset(name: str) -> CimConfig:
    """Load a shipped preset by name (``"fgcim45"``) or a preset JSON file by path."""
    if name.endswith(".json") or os.sep in name:
        return CimConfig.load(name)
    res = _presets_dir().joinpath(f"{name}.json")
    if not res.is_file():
        raise CimError(f"unknown preset {name!r}; shipped presets: {list_presets()}", field="preset")
    with resources.as_file(res) as p:
        return CimConfig.load(p)
