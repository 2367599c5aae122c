"""Latency, power and energy of the FG-CIM likelihood engine, and the digital baseline (Fig. 12b, 13).

Latency.  One pixel of one particle takes the DAC conversion, the array's settling and
one log-ADC conversion, one after another; a frame of K particles x N pixels takes
``K N`` such evaluations (the paper: 72 ns x 100 x ~185 = 1.33 ms).  The settling comes
from the device card's ngspice sweep at the config's stated array load
(``DeviceCard.settle_ns_at(array_load_F)``, Fig. 12a) unless ``array_settle_ns``
overrides it (:func:`array_settling`).

Energy per frame, by part:

- DACs: ``count * K N * fom_DAC * 2^b`` (Walden-style model, ``DACConfig``);
- log-ADC (with the TIA): ``K N * fom_ADC * 2^N`` (``ADCConfig``);
- array: computed, not assumed: ``VDD * mean(I_LL) * T_frame``, the mean of the summed
  column currents simulated over the actual inputs of a run (:func:`array_activity`; the
  array stays biased through the whole frame);
- banking (when enabled): a decode per evaluation plus ``C_switch VDD^2`` each time
  consecutive pixels select different banks (counted from the inputs).

The digital baseline of Fig. 13 processes every (pixel, particle, component) tuple with
8-bit arithmetic at 45 nm per-operation energies (``DigitalBaselineConfig``), for the same
workload at the same frame rate; it is reported with and without its memory reads (the
paper neglects them).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from cimloc.cim.config import CimConfig
from cimloc.cim.errors import CimError

__all__ = [
    "ArrayActivity",
    "EnergyReport",
    "array_activity",
    "array_settling",
    "pixel_latency_ns",
    "frame_time_s",
    "estimate_energy",
    "PAPER_REFERENCE",
]

#: What the paper reports (numbers recovered from its abstract and the journal version).
PAPER_REFERENCE = {
    "power_uW": 17.0,
    "frame_ms": 1.33,
    "particles": 100,
    "pixels": 185,
    "pixel_ns": 72.0,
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
    """

    mean_current_A: float
    evaluations: int
    bank_switch_fraction: float
    physical_columns: int
    n_banks: int
    n_components: int


def array_activity(array, points) -> ArrayActivity:
    """Simulate the array over ``points (K, N, 3)`` and summarize its currents and bank changes."""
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
    )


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


def pixel_latency_ns(config: CimConfig, card) -> dict:
    """Per-pixel latency parts (ns): DAC, array settling (:func:`array_settling`), log-ADC, total."""
    settle = array_settling(config, card)["settle_ns"]
    parts = {"dac": float(config.dac.latency_ns), "array_settle": settle, "log_adc": float(config.adc.latency_ns)}
    parts["total"] = parts["dac"] + parts["array_settle"] + parts["log_adc"]
    return parts


def frame_time_s(config: CimConfig, card, particles: int, pixels: int) -> float:
    """Time to evaluate ``particles x pixels`` pixel projections, one after another (s)."""
    return particles * pixels * pixel_latency_ns(config, card)["total"] * 1e-9


@dataclass(frozen=True)
class EnergyReport:
    """Latency, energy and power of one frame, by part, beside the digital baseline and the paper.

    Attributes
    ----------
    particles, pixels : int
    latency_ns : dict
        Per-pixel latency parts (ns).
    frame_time_s : float
    energy_J : dict
        Energy per frame by part (``dac``, ``log_adc``, ``array``, ``banking``).
    digital_energy_J, digital_arith_energy_J : float
        Digital GMM pipeline per frame, with and without memory reads.
    digital_tuples : int
        (pixel, particle, component) tuples per frame.
    activity : ArrayActivity
    settling : dict
        The array's settling time, its load and its source (:func:`array_settling`).
    sources : dict
        Where each model parameter comes from.
    """

    particles: int
    pixels: int
    latency_ns: dict
    frame_time_s: float
    energy_J: dict
    digital_energy_J: float
    digital_arith_energy_J: float
    digital_tuples: int
    activity: ArrayActivity
    settling: dict = field(default_factory=dict)
    sources: dict = field(default_factory=dict)

    @property
    def total_energy_J(self) -> float:
        return float(sum(self.energy_J.values()))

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
            "paper": PAPER_REFERENCE,
            "sources": self.sources,
        }

    def _settling_text(self) -> str:
        st = self.settling
        if not st:
            return f"{self.latency_ns['array_settle']:.2f} ns"
        load = f"{st['load_F'] * 1e15:g} fF"
        if st["source"] == "override":
            return f"{st['settle_ns']:.2f} ns (array_settle_ns override; array load {load} unused)"
        return (
            f"{st['settle_ns']:.2f} ns at {load} (device card {st['card']}, ngspice settling sweep; "
            f"{st['card_settle_ns']:.2f} ns at the card's {st['card_load_F'] * 1e15:g} fF)"
        )

    def table(self) -> str:
        """A plain-text table: latency, power, energy, breakdown, baseline, ratio, beside the paper."""
        P = PAPER_REFERENCE
        lat = self.latency_ns
        rows = [
            (
                "per-pixel latency",
                f"{lat['total']:.1f} ns (DAC {lat['dac']:.1f} + array {lat['array_settle']:.1f}"
                f" + log-ADC {lat['log_adc']:.1f})",
                f"{P['pixel_ns']:.0f} ns (15 + 11 + 46)",
            ),
            ("array settling", self._settling_text(), "~11 ns (Fig. 12a, no load stated)"),
            (
                "frame time",
                f"{self.frame_time_s * 1e3:.3f} ms ({self.particles} particles x {self.pixels} pixels)",
                f"{P['frame_ms']} ms (100 x ~185)",
            ),
            ("total power", f"{self.total_power_W * 1e6:.2f} uW", f"~{P['power_uW']:.0f} uW"),
            ("energy per frame", f"{self.total_energy_J * 1e9:.2f} nJ", f"{P['power_uW'] * P['frame_ms']:.1f} nJ"),
        ]
        paper_share = {"log_adc": P["shares"]["log_adc"], "dac": P["shares"]["dac"], "array": P["shares"]["array"]}
        for k, v in self.energy_J.items():
            ps = paper_share.get(k)
            rows.append(
                (
                    f"  {k}",
                    f"{self.power_W[k] * 1e6:.3f} uW, {v * 1e9:.3f} nJ, {self.shares[k] * 100:.1f}%",
                    "-" if ps is None else f"{ps * 100:.0f}%",
                )
            )
        rows += [
            (
                "array mean current",
                f"{self.activity.mean_current_A * 1e6:.4f} uA over "
                f"{self.activity.evaluations} evaluations, {self.activity.physical_columns} columns",
                "-",
            ),
            (
                "digital GMM (Fig. 13)",
                f"{self.digital_energy_J * 1e9:.1f} nJ/frame, "
                f"{self.digital_energy_J / self.frame_time_s * 1e6:.1f} uW ({self.digital_tuples} tuples)",
                "-",
            ),
            ("  arithmetic only", f"{self.digital_arith_energy_J * 1e9:.1f} nJ/frame", "-"),
            (
                "ratio digital / CIM",
                f"{self.ratio_vs_digital:.1f}x (arithmetic only {self.ratio_vs_digital_arith:.1f}x)",
                f"~{P['ratio_vs_digital']:.0f}x",
            ),
        ]
        w0 = max(len(r[0]) for r in rows)
        w1 = max(len(r[1]) for r in rows)
        head = f"{'quantity':<{w0}}  {'cimloc':<{w1}}  paper"
        lines = [head, "-" * len(head)] + [f"{a:<{w0}}  {b:<{w1}}  {c}" for a, b, c in rows]
        return "\n".join(lines)


def estimate_energy(
    config: CimConfig, card, activity: ArrayActivity, particles: int, pixels: int, n_components: int | None = None
) -> EnergyReport:
    """Latency, energy and power of one frame of ``particles x pixels`` evaluations.

    Parameters
    ----------
    config : CimConfig
    card
        Device card (``vdd_V``, ``settle_ns_at``).
    activity : ArrayActivity
        Simulated array currents (:func:`array_activity`).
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
    n_eval = particles * pixels
    t_frame = frame_time_s(config, card, particles, pixels)
    e = {
        "log_adc": n_eval * config.adc.energy_per_conversion_J,
        "dac": n_eval * config.dac.count * config.dac.energy_per_conversion_J,
        "array": float(card.vdd_V) * activity.mean_current_A * t_frame,
    }
    if config.banking.enabled:
        e["banking"] = n_eval * (
            config.banking.decode_energy_J
            + activity.bank_switch_fraction * config.banking.switch_capacitance_F * float(card.vdd_V) ** 2
        )
    m = activity.n_components if n_components is None else int(n_components)
    tuples = n_eval * m
    d = config.digital
    keys = (
        "columns",
        "dac.latency_ns",
        "adc.latency_ns",
        "array_load_F",
        "array_settle_ns",
        "dac.energy_fom_J_per_step",
        "adc.energy_fom_J_per_step",
        "banking",
        "digital",
    )
    return EnergyReport(
        particles=int(particles),
        pixels=int(pixels),
        latency_ns=pixel_latency_ns(config, card),
        frame_time_s=t_frame,
        energy_J=e,
        digital_energy_J=tuples * d.energy_per_tuple_J(True),
        digital_arith_energy_J=tuples * d.energy_per_tuple_J(False),
        digital_tuples=tuples,
        activity=activity,
        settling=array_settling(config, card),
        sources={k: config.source_of(k) for k in keys} | {"digital_source": d.source},
    )
