"""Programming the component means into threshold-voltage shifts (Sec. III-D, Fig. 6).

A column's peak (the 3-D maximum of its current) moves when the pair driven by input
``a`` is programmed ``V_TH,n -> V_TH,n + D_a``, ``V_TH,p -> V_TH,p - D_a`` (``V_TH,p`` a
magnitude).  In BSIM4 terms that is ``delvto = +D`` on both transistors: ``delvto`` adds
to the signed ``vth0``, which is negative for the PMOS, so ``+D`` lowers its magnitude by
``D``.  The three peaks depend on all three shifts together, and not quite linearly; the
device card holds that dependence as measured in ngspice (``peak_poly``, ``dpeak_dD``).
Three steps:

1. the shifts ``D`` (C, 3) that put each column's peaks on their targets, solved for all
   three pairs together (``DeviceCard.programming_for``: a linear solve with the card's
   full 3 x 3 sensitivity, then Newton steps on its quadratic peak model);
2. :func:`quantize_shifts` -- the finite programming precision ("mean bits"): ``D`` on a
   grid of ``2^mean_bits`` levels over ``[-dvth_max_V, +dvth_max_V]``;
3. :func:`ispp_program` -- incremental-step-pulse program-and-verify: every transistor
   of a row (one of ``MN_X .. MP_Z``, shared by all columns) receives pulses that move its
   V_TH by one step towards its target (up by hot-electron injection, down by drain
   ejection / tunnelling, Fig. 6) until it verifies within the tolerance; coarse pulses
   first, fine pulses inside the coarse window.  Verified and unselected columns are
   inhibited (``V_inhibit``) and take only the configured disturb per pulse on their row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cimloc.cim.config import ProgrammingConfig
from cimloc.cim.errors import CimError

__all__ = ["TRANSISTORS", "ProgramResult", "quantize_shifts", "ispp_program", "pair_targets"]

#: Transistor order of the card's sensitivities and of every (C, 6) array here.
TRANSISTORS = ("MN_X", "MN_Y", "MN_Z", "MP_X", "MP_Y", "MP_Z")


def quantize_shifts(D, config: ProgrammingConfig):
    """Round shifts onto the programming grid of ``2^mean_bits`` levels over ``+-dvth_max_V``.

    Parameters
    ----------
    D : array_like
        Wanted shifts (V).
    config : ProgrammingConfig

    Returns
    -------
    D_q : numpy.ndarray
        Programmable shifts (V).
    clipped : numpy.ndarray of bool
        Where ``|D| > dvth_max_V`` and the shift was clipped to the range.
    """
    D = np.asarray(D, dtype=np.float64)
    m = config.dvth_max_V
    clipped = np.abs(D) > m
    step = config.mean_step_V
    idx = np.round((np.clip(D, -m, m) + m) / step)
    return idx * step - m, clipped


def pair_targets(D_q):
    """Per-transistor ``delvto`` targets (C, 6) for pair shifts ``D_q`` (C, 3): ``+D`` on both."""
    D_q = np.asarray(D_q, dtype=np.float64)
    return np.concatenate([D_q, D_q], axis=1)


@dataclass(frozen=True)
class ProgramResult:
    """Outcome of :func:`ispp_program`.

    Attributes
    ----------
    target_V : numpy.ndarray, shape (C, 6)
        Wanted V_TH shifts per transistor (V).
    vth_shift_V : numpy.ndarray, shape (C, 6)
        Shifts reached (V).
    pulses : numpy.ndarray of int64, shape (C, 6)
        Pulses each transistor received.
    row_pulses : numpy.ndarray of int64, shape (6,)
        Pulse slots each row needed (a row's columns are pulsed together, verified ones
        inhibited), i.e. the programming time in pulses.
    converged : numpy.ndarray of bool, shape (C, 6)
        Whether each transistor ended within the verify tolerance.
    verify_tol_V : float
    """

    target_V: np.ndarray
    vth_shift_V: np.ndarray
    pulses: np.ndarray
    row_pulses: np.ndarray
    converged: np.ndarray
    verify_tol_V: float

    @property
    def error_V(self) -> np.ndarray:
        """Reached minus wanted shift (V)."""
        return self.vth_shift_V - self.target_V

    @property
    def max_abs_error_V(self) -> float:
        return float(np.abs(self.error_V).max()) if self.error_V.size else 0.0

    @property
    def all_converged(self) -> bool:
        return bool(self.converged.all())

    def summary(self) -> dict:
        """Pulse counts and errors as a JSON-ready dict."""
        return {
            "transistors": int(self.pulses.size),
            "total_pulses": int(self.pulses.sum()),
            "mean_pulses_per_transistor": float(self.pulses.mean()) if self.pulses.size else 0.0,
            "row_pulses": self.row_pulses.tolist(),
            "unconverged": int((~self.converged).sum()),
            "max_abs_error_V": self.max_abs_error_V,
            "verify_tol_V": self.verify_tol_V,
        }


def ispp_program(target_V, config: ProgrammingConfig, rng: np.random.Generator) -> ProgramResult:
    """Program every transistor to its V_TH shift by coarse/fine ISPP with verify (Fig. 6).

    Each round, every transistor that does not verify (``|V_TH - target| >
    verify_tol_V``) gets one pulse towards its target: a coarse pulse of ``step_V`` until it
    has once come within ``step_V`` of the target, fine pulses of ``fine_step_V`` after.
    The shift of each pulse is ``step * (1 + pulse_sigma * z)``, ``z`` standard normal
    clipped to +-3 (pulse-to-pulse spread).  Cells that verify are inhibited; every
    inhibited cell of a row that was pulsed in a round shifts by ``inhibit_disturb_V``
    (and is pulsed again if that takes it out of the window).  The loop stops when all
    cells verify or after ``max_pulses`` rounds.

    Parameters
    ----------
    target_V : array_like, shape (C, 6)
        Wanted ``delvto`` per column and transistor (V), transistors in :data:`TRANSISTORS`
        order; programming starts from the fabricated state, 0.
    config : ProgrammingConfig
    rng : numpy.random.Generator
        Source of the pulse-to-pulse spread.

    Returns
    -------
    ProgramResult
    """
    target = np.asarray(target_V, dtype=np.float64)
    if target.ndim != 2 or target.shape[1] != 6 or not np.all(np.isfinite(target)):
        raise CimError(f"expected finite (C, 6) V_TH targets, got shape {target.shape}", field="target_V")
    v = np.zeros_like(target)
    pulses = np.zeros(target.shape, dtype=np.int64)
    row_pulses = np.zeros(6, dtype=np.int64)
    fine = np.zeros(target.shape, dtype=bool)
    tol = config.verify_tol_V
    for _ in range(config.max_pulses):
        err = target - v
        fine |= np.abs(err) <= config.step_V
        need = np.abs(err) > tol
        if not need.any():
            break
        z = np.clip(rng.standard_normal(target.shape), -3.0, 3.0)
        size = np.where(fine, config.fine_step_V, config.step_V) * (1.0 + config.pulse_sigma * z)
        v += np.where(need, np.sign(err) * size, 0.0)
        pulses += need
        active_rows = need.any(axis=0)
        row_pulses += active_rows
        if config.inhibit_disturb_V != 0.0:
            v += np.where(~need & active_rows[None, :], config.inhibit_disturb_V, 0.0)
    converged = np.abs(target - v) <= tol
    return ProgramResult(
        target_V=target, vth_shift_V=v, pulses=pulses, row_pulses=row_pulses, converged=converged, verify_tol_V=tol
    )
