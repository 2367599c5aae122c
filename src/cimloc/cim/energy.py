"""Latency, power and energy of the FG-CIM likelihood engine, and the digital baseline (Fig. 12b, 13).

Latency.  One pixel of one particle takes the DAC conversion, the array's settling, the
TIA's settling and one log-ADC conversion, one after another; a frame of K particles x N
pixels takes ``K N`` such evaluations.  The DAC's time is its buffer slewing and settling
into the gate lines of every column; the array's comes from the device card's ngspice
sweep at each column's output load (``DeviceCard.settle_ns_at(array_load_F)``, Fig. 12a);
the TIA's and the log-ADC's from their bias currents and capacitors
(:mod:`cimloc.cim.circuits`).

Energy per frame, term by term (:func:`energy_terms`; each has a formula and a source):

- DACs: the capacitor array's reference charge, the gate lines charged from the supply
  (``C_line V_DD`` times the mean rise of each DAC's voltage between consecutive pixels,
  counted from the inputs; ``C_line`` grows with the columns) and the buffer's bias while
  it converts;
- log-ADC: each 1.5-bit stage's residue amplifier while it amplifies, its sampling
  capacitor, and every comparator decision;
- TIA: its op-amp's bias through the frame;
- array: ``VDD * mean(I_LL) * T_frame``, the mean summed column current simulated over the
  actual inputs (:func:`array_activity`; the columns stay biased through the frame), and
  the ``C V_DD dV`` of each column's output node, dV the card's transient swing;
- banking (when enabled): a decode per evaluation plus ``C_switch VDD^2`` each time
  consecutive pixels select different banks (counted from the inputs).

A preset may instead give a converter's energy per conversion as ``fom * 2^b`` and its
latency directly (the ``paper-calibrated`` preset solves both from the paper's power split
and frame time); those terms are then marked as taken from the preset.  The paper's own
figures (:data:`PAPER_REFERENCE`) are only ever compared with.

The digital baseline of Fig. 13 processes every (pixel, particle, component) tuple with
8-bit arithmetic at 45 nm per-operation energies (``DigitalBaselineConfig``), for the same
workload at the same frame rate; it is reported with and without its memory reads (the
paper neglects them).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import asdict, dataclass, field

import numpy as np

from cimloc.cim.config import CimConfig
from cimloc.cim.errors import CimError
from cimloc.cim.frame_cost import (
    EnergyTerm,
    array_settling,
    card_output_swing_V,
    energy_terms,
    frame_time_s,
    gate_line_F,
    pixel_latency_ns,
)

__all__ = [
    "ArrayActivity",
    "EnergyReport",
    "EnergyTerm",
    "array_activity",
    "array_settling",
    "energy_terms",
    "pixel_latency_ns",
    "frame_time_s",
    "estimate_energy",
    "gate_line_F",
    "card_output_swing_V",
    "paper_inputs",
    "paper_calibrated_counterpart",
    "PAPER_REFERENCE",
]

#: What the paper reports (abstract, Sec. VI, Fig. 12; the ~25x from its journal version),
#: for comparison only: nothing in the physical model is solved from these.
PAPER_REFERENCE = {
    "power_uW": 17.0,
    "frame_ms": 1.33,
    "particles": 100,
    "pixels": 185,
    "pixel_ns": 72.0,
    "latency_ns": {"dac": 15.0, "array_settle": 11.0, "log_adc": 46.0},
    "columns": 100,
    "shares": {"log_adc": 0.74, "dac": 0.19, "array": 0.07},
    "ratio_vs_digital": 25.0,
}


@dataclass(frozen=True)
class ArrayActivity:
    """What the array did over a set of inputs (from simulated column currents).

    Attributes
    ----------
    mean_current_A : float
        Mean summed column current per pixel evaluation (A).
    evaluations : int
        Pixel evaluations the mean is over.
    bank_switch_fraction : float
        Fraction of consecutive evaluations (pixels of one particle, in order) that select
        a different bank (0 without banking).
    physical_columns : int
    n_banks : int
    n_components : int
        Components of the programmed map (the digital baseline's workload per tuple).
    dac_rise_V : tuple of 3 float, optional
        Mean rise ``max(V_t - V_(t-1), 0)`` of each DAC's output between consecutive
        evaluations (V); ``None``: that of independent uniform codes (span / 6).
    """

    mean_current_A: float
    evaluations: int
    bank_switch_fraction: float
    physical_columns: int
    n_banks: int
    n_components: int
    dac_rise_V: tuple | None = None


def _dac_rises(array, points) -> tuple:
    from cimloc.cim.converters import dac_locate, dac_voltage

    m = array.mapping
    lsb = (m.v_hi_V - m.v_lo_V) / ((1 << int(m.bits)) - 1)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)  # evaluation order: particle, then pixel
    out = []
    for a in range(3):
        code = dac_locate(p[:, a], m.lo_m[a], m.tile_m[a], int(m.tiles[a]), m.bits)[1]
        v = dac_voltage(code, m.v_lo_V, lsb)
        out.append(float(np.maximum(np.diff(v), 0.0).mean()) if v.size > 1 else 0.0)
    return tuple(out)


def array_activity(array, points) -> ArrayActivity:
    """Simulate the array over ``points (K, N, 3)``: its currents, bank changes and DAC steps."""
    ev = array.evaluate(points, path="direct")
    banks = array.banks_of(points)
    switches = float(np.mean(banks[:, 1:] != banks[:, :-1])) if banks.shape[1] > 1 else 0.0
    return ArrayActivity(
        mean_current_A=float(ev.currents_A.mean()),
        evaluations=int(ev.currents_A.size),
        bank_switch_fraction=switches if array.n_banks > 1 else 0.0,
        physical_columns=array.n_columns,
        n_banks=array.n_banks,
        n_components=int(array.allocation.counts.size),
        dac_rise_V=_dac_rises(array, points),
    )


@functools.lru_cache(maxsize=1)
def _paper_calibrated() -> CimConfig:
    from cimloc.cim.config import load_preset

    return load_preset("paper-calibrated")


#: The fields the ``paper-calibrated`` preset solves from the paper or turns off.
CALIBRATED_FIELDS = (
    "array_load_F",
    "array_settle_ns",
    "output_toggle_rate",
    "dac.latency_ns",
    "dac.energy_fom_J_per_step",
    "adc.latency_ns",
    "adc.energy_fom_J_per_step",
    "tia.bias_A",
)


def paper_calibrated_counterpart(config: CimConfig) -> CimConfig:
    """``config`` with the ``paper-calibrated`` preset's :data:`CALIBRATED_FIELDS` (the earlier operating point).

    The same array, converter resolutions and workload, so a report can show the
    calibrated numbers beside the computed ones for the same inputs.
    """
    cal = _paper_calibrated()
    rep = dataclasses.replace
    return rep(
        config,
        array_load_F=cal.array_load_F,
        array_settle_ns=cal.array_settle_ns,
        output_toggle_rate=cal.output_toggle_rate,
        dac=rep(config.dac, latency_ns=cal.dac.latency_ns, energy_fom_J_per_step=cal.dac.energy_fom_J_per_step),
        adc=rep(config.adc, latency_ns=cal.adc.latency_ns, energy_fom_J_per_step=cal.adc.energy_fom_J_per_step),
        tia=rep(config.tia, bias_A=cal.tia.bias_A),
        sources=config.sources | {k: cal.source_of(k) for k in CALIBRATED_FIELDS if k in cal.sources},
    )


def paper_inputs(config: CimConfig) -> dict:
    """The config fields whose values were solved from the paper's results (``"paper (calibrated)..."``)."""
    return {k: v for k, v in config.sources.items() if str(v).startswith("paper (calibrated)")}


@dataclass(frozen=True)
class EnergyReport:
    """Latency, energy and power of one frame, by term, beside the digital baseline and the paper.

    Attributes
    ----------
    particles, pixels : int
    latency_ns : dict
        Per-pixel latency parts (ns).
    frame_time_s : float
    terms : tuple of EnergyTerm
        Every energy term of the frame.
    digital_energy_J, digital_arith_energy_J : float
        Digital GMM pipeline per frame, with and without memory reads.
    digital_tuples : int
        (pixel, particle, component) tuples per frame.
    activity : ArrayActivity
    settling : dict
        The array's settling time, its load and its source (:func:`array_settling`).
    sources : dict
        Where each model parameter comes from.
    from_paper : dict
        Config fields solved from the paper's results (empty for a physical preset).
    """

    particles: int
    pixels: int
    latency_ns: dict
    frame_time_s: float
    terms: tuple
    digital_energy_J: float
    digital_arith_energy_J: float
    digital_tuples: int
    activity: ArrayActivity
    settling: dict = field(default_factory=dict)
    sources: dict = field(default_factory=dict)
    from_paper: dict = field(default_factory=dict)

    @property
    def energy_J(self) -> dict:
        """Energy per frame by part (J)."""
        out: dict = {}
        for t in self.terms:
            out[t.part] = out.get(t.part, 0.0) + t.energy_J
        return out

    @property
    def total_energy_J(self) -> float:
        return float(sum(t.energy_J for t in self.terms))

    @property
    def power_W(self) -> dict:
        return {k: v / self.frame_time_s for k, v in self.energy_J.items()}

    @property
    def total_power_W(self) -> float:
        return self.total_energy_J / self.frame_time_s

    @property
    def shares(self) -> dict:
        tot = self.total_energy_J
        return {k: v / tot for k, v in self.energy_J.items()}

    @property
    def ratio_vs_digital(self) -> float:
        """Digital energy per frame (with memory) over the CIM's."""
        return self.digital_energy_J / self.total_energy_J

    @property
    def ratio_vs_digital_arith(self) -> float:
        """Digital energy per frame (arithmetic only, as the paper counts) over the CIM's."""
        return self.digital_arith_energy_J / self.total_energy_J

    @property
    def energy_calibrated(self) -> bool:
        """Whether a converter energy was taken from the paper's power split."""
        return any(k.endswith("energy_fom_J_per_step") for k in self.from_paper)

    @property
    def latency_calibrated(self) -> bool:
        """Whether a latency or the array's load was taken from the paper's timing."""
        return any(
            k in self.from_paper for k in ("dac.latency_ns", "adc.latency_ns", "array_load_F", "array_settle_ns")
        )

    def brief(self) -> dict:
        """Frame time (s), power (W), energy (J) in total and by part, and the latency parts (ns)."""
        return {
            "frame_time_s": float(self.frame_time_s),
            "power_W": float(self.total_power_W),
            "energy_J": float(self.total_energy_J),
            "energy_J_by_part": {k: float(v) for k, v in self.energy_J.items()},
            "latency_ns": {k: float(v) for k, v in self.latency_ns.items()},
        }

    def to_dict(self) -> dict:
        return {
            "particles": self.particles,
            "pixels": self.pixels,
            "latency_ns": self.latency_ns,
            "frame_time_ms": self.frame_time_s * 1e3,
            "energy_nJ": {k: v * 1e9 for k, v in self.energy_J.items()},
            "power_uW": {k: v * 1e6 for k, v in self.power_W.items()},
            "total_energy_nJ": self.total_energy_J * 1e9,
            "total_power_uW": self.total_power_W * 1e6,
            "shares": self.shares,
            "terms": [{**asdict(t), "energy_nJ": t.energy_J * 1e9} for t in self.terms],
            "digital": {
                "tuples": self.digital_tuples,
                "energy_nJ": self.digital_energy_J * 1e9,
                "arith_energy_nJ": self.digital_arith_energy_J * 1e9,
                "power_uW": self.digital_energy_J / self.frame_time_s * 1e6,
                "ratio": self.ratio_vs_digital,
                "ratio_arith": self.ratio_vs_digital_arith,
            },
            "activity": asdict(self.activity),
            "settling": self.settling,
            "from_paper": self.from_paper,
            "paper": PAPER_REFERENCE,
            "sources": self.sources,
        }


def estimate_energy(
    config: CimConfig, card, activity: ArrayActivity, particles: int, pixels: int, n_components: int | None = None
) -> EnergyReport:
    """Latency, energy and power of one frame of ``particles x pixels`` evaluations.

    Parameters
    ----------
    config : CimConfig
    card
        Device card (``vdd_V``, ``settle_ns_at``, its transient curve).
    activity : ArrayActivity
        Simulated array currents and DAC steps (:func:`array_activity`).
    particles, pixels : int
        Workload per frame.
    n_components : int, optional
        Components per tuple of the digital baseline (default: the activity's map).

    Returns
    -------
    EnergyReport
    """
    if particles < 1 or pixels < 1:
        raise CimError(f"particles and pixels must be >= 1, got {particles} and {pixels}", field="particles")
    terms, lat = energy_terms(config, card, activity, particles, pixels)
    n_eval = particles * pixels
    m = activity.n_components if n_components is None else int(n_components)
    tuples = n_eval * m
    d = config.digital
    return EnergyReport(
        particles=int(particles),
        pixels=int(pixels),
        latency_ns=lat,
        frame_time_s=n_eval * lat["total"] * 1e-9,
        terms=tuple(terms),
        digital_energy_J=tuples * d.energy_per_tuple_J(True),
        digital_arith_energy_J=tuples * d.energy_per_tuple_J(False),
        digital_tuples=tuples,
        activity=activity,
        settling=array_settling(config, card),
        sources=dict(config.sources) | {"digital_source": d.source},
        from_paper=paper_inputs(config),
    )
