"""SPICE in the loop: the emulator's programmed columns against ngspice's full 6T netlist.

:func:`validate_columns` programs ``n`` columns the way :func:`cimloc.cim.array.program_array`
does (target peaks -> coupled pair shifts ``D`` -> mean-bit quantization -> ISPP with
verify -> the emulator's column through the card's coupled model, steps 5-6), then gives
ngspice exactly the transistors' programmed threshold shifts and compares

- the peak: the emulator's column peaks at its model centre ``mu``; ngspice's column at its
  3-D maximum (:func:`cimloc.device.columns.column_peaks`); error in mV per input;
- the current at random input points uniform over the DAC range (the range the array's
  inputs take): ``log10`` of the emulator's column current (the card's 3-D column table,
  :mod:`cimloc.device.column_table`, read where the column's programming puts it) minus
  ngspice's, in decades.

:data:`TARGETS` are the issue's goals; :data:`BOUNDS` what the shipped cards achieve (the
test suite fails beyond them, see ``tests/test_cim_validation.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cimloc.cim.errors import CimError

__all__ = ["ColumnValidation", "validate_columns", "TARGETS", "BOUNDS"]

#: Goals: peaks within 10 mV, currents within 0.1 decade RMS over the DAC range (every input
#: uniform over ``[dac.v_lo_V, dac.v_hi_V]``, the range the array's inputs take).
TARGETS = {"peak_max_mV": 10.0, "current_rms_dec": 0.1}
#: What the test suite holds the shipped nom card to (``cimloc validate``'s numbers are in
#: docs/hardware-validation.md): the goals themselves, and the same 0.1 decade near the peak.  The
#: peaks: the model's centre is the circuit's 3-D peak, moved by the coupled programming.  The
#: currents: the card's 3-D column table (:mod:`cimloc.device.column_table`), not separable into
#: one factor per input as eq. 11 is (whose best form stayed at 0.55 decade RMS over the range).
BOUNDS = {"peak_max_mV": 10.0, "current_rms_dec": 0.1, "current_rms_dec_above": 0.1}


@dataclass(frozen=True)
class ColumnValidation:
    """Emulator versus ngspice on programmed columns.

    Attributes
    ----------
    target_V, mu_V : numpy.ndarray, shape (C, 3)
        Target peaks and the emulator's programmed column centres (V).
    spice_peak_V : numpy.ndarray, shape (C, 3)
        ngspice's 3-D peak of each column (V).
    delvto_V : numpy.ndarray, shape (C, 6)
        The programmed threshold shifts given to ngspice (V).
    points_V : numpy.ndarray, shape (C, P, 3)
        The random input points (V).
    log10_emulator, log10_spice : numpy.ndarray, shape (C, P)
        log10 of the currents (A).
    i_peak_A : numpy.ndarray, shape (C,)
        ngspice's current at each column's peak (A).
    """

    target_V: np.ndarray
    mu_V: np.ndarray
    spice_peak_V: np.ndarray
    delvto_V: np.ndarray
    points_V: np.ndarray
    log10_emulator: np.ndarray
    log10_spice: np.ndarray
    i_peak_A: np.ndarray

    @property
    def peak_error_mV(self) -> np.ndarray:
        """Emulator's peak minus ngspice's (mV), (C, 3)."""
        return 1e3 * (self.mu_V - self.spice_peak_V)

    @property
    def current_error_dec(self) -> np.ndarray:
        """Emulator's minus ngspice's log10 current (decades), (C, P); NaN where ngspice's current is not positive."""
        return self.log10_emulator - self.log10_spice

    @property
    def resolved(self) -> np.ndarray:
        """Points where ngspice's current is positive (C, P): far from the peak the supply current is
        near ngspice's absolute tolerance (1 pA) and can come out at or below zero."""
        return np.isfinite(self.log10_spice)

    def summary(self, rel_floor: float = 1e-3) -> dict:
        """RMS and worst-case errors, JSON-ready; ``*_above`` over points at or above ``rel_floor`` of the peak."""
        pe = self.peak_error_mV
        ok = self.resolved
        ce = self.current_error_dec[ok]
        above = (self.log10_spice >= np.log10(rel_floor * self.i_peak_A)[:, None])[ok]
        ca = ce[above]
        return {
            "columns": int(pe.shape[0]),
            "points_per_column": int(ok.shape[1]),
            "points_unresolved": int((~ok).sum()),
            "peak_rms_mV": float(np.sqrt(np.mean(pe**2))),
            "peak_max_mV": float(np.abs(pe).max()),
            "peak_rms_mV_xyz": np.sqrt(np.mean(pe**2, axis=0)).tolist(),
            "peak_mean_mV_xyz": pe.mean(axis=0).tolist(),
            "current_rms_dec": float(np.sqrt(np.mean(ce**2))),
            "current_max_dec": float(np.abs(ce).max()),
            "current_mean_dec": float(ce.mean()),
            "current_rms_dec_above": float(np.sqrt(np.mean(ca**2))) if ca.size else float("nan"),
            "current_max_dec_above": float(np.abs(ca).max()) if ca.size else float("nan"),
            "points_above": int(ca.size),
            "rel_floor": rel_floor,
        }

    def within(self, bounds: dict) -> dict:
        """Which of ``bounds`` (``peak_max_mV``, ``current_rms_dec``) the errors meet: ``{name: bool}``."""
        s = self.summary()
        return {k: bool(s[k] <= v) for k, v in bounds.items()}


def validate_columns(
    card,
    config,
    n_columns: int = 8,
    points_per_column: int = 64,
    seed: int = 0,
    margin_V: float = 0.1,
    spec=None,
) -> ColumnValidation:
    """Program ``n_columns`` random columns as the emulator does and compare them with ngspice.

    Parameters
    ----------
    card : DeviceCard
        Card of the emulator's columns (format version 4).
    config : CimConfig
        Array settings (DAC range, mean bits, ISPP).
    n_columns, points_per_column : int
        Columns and random input points per column.
    seed : int
        Seeds the target peaks, the ISPP pulse spread and the input points.
    margin_V : float
        Target peaks are drawn uniformly ``margin_V`` inside the DAC range.
    spec : InverterSpec, optional
        The netlist's design point; default the card's (PDK, corner, VDD, W, L, temperature).

    Returns
    -------
    ColumnValidation
    """
    from cimloc.cim.array import vary_columns
    from cimloc.cim.grid_columns import table_offsets
    from cimloc.cim.programming import ispp_program, pair_targets, quantize_shifts
    from cimloc.device.columns import column_currents, column_peaks
    from cimloc.device.spice import InverterSpec

    n, P = int(n_columns), int(points_per_column)
    if n < 1 or P < 1:
        raise CimError(f"need at least one column and one point, got {n_columns}, {points_per_column}", field="columns")
    lo, hi = float(config.dac.v_lo_V), float(config.dac.v_hi_V)
    if not hi - lo > 2 * margin_V:
        raise CimError(f"DAC range [{lo}, {hi}] V is narrower than twice the margin {margin_V} V", field="dac")
    if spec is None:
        spec = InverterSpec(
            vdd_V=card.vdd_V, w_m=card.w_m, l_m=card.l_m, corner=card.corner, pdk=card.pdk, temp_C=card.temp_C
        )
    ss_t, ss_p, ss_v = np.random.SeedSequence(seed).spawn(3)
    target = np.random.default_rng(ss_t).uniform(lo + margin_V, hi - margin_V, (n, 3))
    D, _ = card.programming_for(target)
    D_q, clipped = quantize_shifts(D, config.programming)
    if clipped.any():
        raise CimError(f"target peaks need shifts beyond +-{config.programming.dvth_max_V} V", field="programming")
    prog = ispp_program(pair_targets(D_q), config.programming, np.random.default_rng(ss_p))
    mu, i0, _ = vary_columns(card, D_q, prog, None, np.random.default_rng(0))
    delvto = prog.vth_shift_V
    guess = mu + (card.peak0_V - card.column_mu0_V)  # where the circuit's peak should be (the centre, format 3)
    spice_peak, i_peak = column_peaks(spec, delvto, guess)
    pts = np.random.default_rng(ss_v).uniform(lo, hi, (n, P, 3))
    i_spice = column_currents(spec, delvto, pts)
    if card.column_table is not None:
        offset, ln_shift = table_offsets(card, D_q, mu, i0)
        ln_emu = card.column_log_current(pts, D_q, offset, ln_shift)
    else:  # a format 3 card: the separable fit
        ln_emu = card.column_fit_log_current(pts, mu[:, None, :], np.log(i0 / card.column_i0_A)[:, None])
    return ColumnValidation(
        target_V=target,
        mu_V=mu,
        spice_peak_V=spice_peak,
        delvto_V=delvto,
        points_V=pts,
        log10_emulator=ln_emu / math.log(10.0),
        log10_spice=np.log10(np.where(i_spice > 0, i_spice, np.nan)),
        i_peak_A=i_peak,
    )
