"""The array's evaluation: points in, ADC codes out, by the direct path; the out-of-range policy.

Points ``(K particles, N pixels, 3)`` go through the DACs (quantized, clipped inputs
counted), the columns of the bank each point selects (eq. 10-11, summed), the TIA and the
N-bit log-ADC of eq. 14.  :func:`evaluate_direct` does this column by column in a
compiled kernel; :mod:`cimloc.cim.lookup` reads the same codes from tables built per
bank.  Both return an :class:`Evaluation`.

Out of range.  A coordinate outside the mapped box is clipped by its DAC onto the box's
face, where the walls are, and scores as if it lay on it.  The digital front end
computes the coordinates before the DACs and knows they are out of range, so under the
``"floor"`` policy (:func:`apply_out_of_range`) such a pixel gets the log-ADC's floor
code (0) without a conversion; ``"clip"`` keeps the clipped conversion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cimloc.cim import direct_kernels
from cimloc.cim.errors import CimError
from cimloc.cim.mapping import DacMapping
from cimloc.threads import threads_for

__all__ = [
    "Evaluation",
    "Columns",
    "Readout",
    "OUT_OF_RANGE",
    "as_points",
    "check_finite",
    "evaluate_direct",
    "apply_out_of_range",
    "check_policy",
    "quantizer_args",
]

#: Policies for points outside the mapped box: clipped by the DACs, or floored to code 0.
OUT_OF_RANGE = ("clip", "floor")


@dataclass(frozen=True)
class Evaluation:
    """Output of an evaluation of the array.

    Attributes
    ----------
    code_sum : numpy.ndarray of int64, shape (K,)
        Sum of the ADC codes over each particle's pixels (the log-likelihood buffers).
    codes : numpy.ndarray of uint16, shape (K, N), or None
        Per-pixel ADC codes (always for the direct path; on request for the table path).
    currents_A : numpy.ndarray, shape (K, N), or None
        Summed column currents (direct path only).
    dac_clipped : numpy.ndarray of int64, shape (K,)
        Pixels with a coordinate outside the mapped box, per particle (clipped to its edge).
    adc_low, adc_high : numpy.ndarray of int64, shape (K,)
        Pixels whose code sits on the ADC's bottom (0) or top (2^N - 1) rail.
    path : str
        ``"direct"`` or ``"lut"``.
    """

    code_sum: np.ndarray
    codes: np.ndarray | None
    currents_A: np.ndarray | None
    dac_clipped: np.ndarray
    adc_low: np.ndarray
    adc_high: np.ndarray
    path: str

    def summary(self) -> dict:
        n = None if self.codes is None else int(self.codes.size)
        return {
            "path": self.path,
            "pixels": n,
            "dac_clipped": int(self.dac_clipped.sum()),
            "adc_low_rail": int(self.adc_low.sum()),
            "adc_high_rail": int(self.adc_high.sum()),
        }


@dataclass(frozen=True)
class Columns:
    """The programmed physical columns, laid out bank by bank, as the kernels read them.

    Attributes
    ----------
    mu_V, sigma_V, alpha_V : numpy.ndarray, shape (C, 3)
        Peak positions and widths per column (V); the widths below the peak when
        ``sigma_hi_V`` / ``alpha_hi_V`` are given.
    i0_A : numpy.ndarray, shape (C,)
        Peak-current parameter ``I0`` of eq. 11 per column (A).
    bank_start : numpy.ndarray of int64, shape (B + 1,)
        Columns of bank ``b`` are ``bank_start[b]:bank_start[b + 1]``.
    i_ref_A : float
        Reference current (the card's ``I0``) the kernels sum column currents in units of.
    leak_A : numpy.ndarray, shape (C,), optional
        Leakage floor of each column (A), added to its eq. 11 current; default none.
    sigma_hi_V, alpha_hi_V : numpy.ndarray, shape (C, 3), optional
        Widths above the peak (V) of a sided column model (:mod:`cimloc.device.sided`);
        default the same as below it (eq. 10).
    grid : numpy.ndarray, shape (C, m, m, m), float32, optional
        Columns of the card's 3-D column table (:func:`cimloc.cim.grid_columns.grid_columns`):
        each column's ln(I / i_ref) on its grid, which the kernels then evaluate instead of
        eq. 10-11 (``mu_V`` and the widths are kept as the columns' summary); ``leak_A`` is
        added to it.
    grid_base_V : numpy.ndarray, shape (C, 3), optional
        Input voltage of each grid's first node (V).
    grid_inv_step : float
        1 / the grids' step (1/V).
    grid_shift_V, grid_offset_V : numpy.ndarray, shape (C, 3), optional
        What each grid was made from: the column's pair shifts ``D`` and the input offset the
        card's table is read at (:func:`cimloc.cim.grid_columns.table_offsets`).
    grid_ln_shift : numpy.ndarray, shape (C,), optional
        The change of each grid column's ln peak current from programming errors and variability.
    """

    mu_V: np.ndarray
    sigma_V: np.ndarray
    alpha_V: np.ndarray
    i0_A: np.ndarray
    bank_start: np.ndarray
    i_ref_A: float
    leak_A: np.ndarray | None = None
    sigma_hi_V: np.ndarray | None = None
    alpha_hi_V: np.ndarray | None = None
    grid: np.ndarray | None = None
    grid_base_V: np.ndarray | None = None
    grid_inv_step: float = 0.0
    grid_shift_V: np.ndarray | None = None
    grid_offset_V: np.ndarray | None = None
    grid_ln_shift: np.ndarray | None = None

    @property
    def sigma_hi(self) -> np.ndarray:
        """Widths above the peak (C, 3), as the kernels take them."""
        return self.sigma_V if self.sigma_hi_V is None else self.sigma_hi_V

    @property
    def alpha_hi(self) -> np.ndarray:
        """Widths above the peak (C, 3), as the kernels take them."""
        return self.alpha_V if self.alpha_hi_V is None else self.alpha_hi_V

    @property
    def i0_rel(self) -> np.ndarray:
        """Each column's ``I0 / i_ref`` (float32), as the kernels take it."""
        return (self.i0_A / self.i_ref_A).astype(np.float32)

    @property
    def leak_rel(self) -> np.ndarray:
        """Each column's floor ``/ i_ref`` (float32), as the kernels take it."""
        if self.leak_A is None:
            return np.zeros(self.i0_A.shape, dtype=np.float32)
        return (np.broadcast_to(self.leak_A, self.i0_A.shape) / self.i_ref_A).astype(np.float32)


@dataclass(frozen=True)
class Readout:
    """The TIA and the log-ADC of eq. 14: feedback resistance and converter settings."""

    tia_gain_ohm: float
    v_range_V: float
    code_efficiency: float
    levels: int

    @classmethod
    def of(cls, adc, tia_gain_ohm: float) -> Readout:
        """The readout of an :class:`~cimloc.cim.config.AdcConfig`-like ``adc`` behind a TIA of ``tia_gain_ohm``."""
        return cls(float(tia_gain_ohm), float(adc.v_range_V), float(adc.code_efficiency), int(adc.levels))

    @property
    def top_code(self) -> int:
        return self.levels - 1

    def kernel_args(self) -> tuple:
        """``(gain, v_range, 1 / ln C, levels)`` of the compiled kernels."""
        return (self.tia_gain_ohm, self.v_range_V, 1.0 / math.log(self.code_efficiency), self.levels)


def quantizer_args(mapping: DacMapping) -> tuple:
    """``(lo, 1 / tile, tiles, max code)`` of the DAC quantization in the compiled kernels."""
    return (
        mapping.lo_m.astype(np.float64),
        (1.0 / mapping.tile_m).astype(np.float64),
        mapping.tiles.astype(np.int64),
        (1 << mapping.bits) - 1,
    )


def as_points(points) -> np.ndarray:
    """Points as a C-contiguous ``(K, N, 3)`` float array (a ``(N, 3)`` array is one particle).

    The particle filter's ``(K, N, 3)`` C-contiguous float32 points are taken without a copy.
    """
    p = np.asarray(points)
    if p.dtype not in (np.float32, np.float64):
        p = p.astype(np.float64)
    if p.ndim == 2:
        p = p[None]
    if p.ndim != 3 or p.shape[2] != 3:
        raise CimError(f"points must be (K particles, N pixels, 3), got shape {p.shape}", field="points")
    return np.ascontiguousarray(p)


def check_finite(nonfinite: np.ndarray) -> None:
    """Refuse points with a non-finite coordinate, given the kernels' per-particle counts."""
    if nonfinite.any():
        raise CimError(f"points contain {int(nonfinite.sum())} points with non-finite coordinates", field="points")


def evaluate_direct(points: np.ndarray, mapping: DacMapping, columns: Columns, readout: Readout) -> Evaluation:
    """Column-by-column evaluation of ``points`` (from :func:`as_points`): codes and summed currents."""
    K, N = points.shape[:2]
    codes = np.empty((K, N), dtype=np.uint16)
    cur = np.empty((K, N), dtype=np.float64)
    clipped = np.zeros(K, dtype=np.int64)
    nonfinite = np.empty(K, dtype=np.int64)
    if columns.grid is not None:  # card format 4: each column's grid of its ln current
        kernel = direct_kernels.direct_grid_kernel
        column_args = (columns.grid, columns.grid_base_V, columns.grid_inv_step, columns.leak_rel)
    else:  # the separable eq. 10/11 columns
        kernel = direct_kernels.direct_kernel
        column_args = (
            columns.mu_V,
            columns.sigma_V,
            columns.sigma_hi,
            columns.alpha_V,
            columns.alpha_hi,
            columns.i0_rel,
            columns.leak_rel,
        )
    kernel(
        points,
        *quantizer_args(mapping),
        mapping.v_lo_V,
        mapping.lsb_V,
        *column_args,
        columns.i_ref_A,
        columns.bank_start,
        *readout.kernel_args(),
        codes,
        cur,
        clipped,
        nonfinite,
    )
    check_finite(nonfinite)
    return Evaluation(
        code_sum=codes.sum(axis=1, dtype=np.int64),
        codes=codes,
        currents_A=cur,
        dac_clipped=clipped,
        adc_low=(codes == 0).sum(axis=1),
        adc_high=(codes == readout.top_code).sum(axis=1),
        path="direct",
    )


def apply_out_of_range(
    ev: Evaluation, points: np.ndarray, mapping: DacMapping, policy: str, top_code: int, return_codes: bool
) -> Evaluation:
    """The evaluation ``ev`` (which holds the per-pixel codes) under the out-of-range ``policy``.

    ``"floor"`` sets the codes of points outside the mapped box to 0 in place and recounts
    the sums and the rails in one compiled pass; ``"clip"`` keeps ``ev``.  The codes are
    kept when ``return_codes`` (the direct path always keeps them).
    """
    keep = return_codes or ev.path == "direct"
    if policy == "floor":
        codes = ev.codes
        K = codes.shape[0]
        code_sum, low, high = (np.empty(K, dtype=np.int64) for _ in range(3))
        lo, hi = (b.astype(points.dtype) for b in (mapping.lo_m, mapping.hi_m))
        with threads_for(codes.size, 1 << 15):  # points: one thread below, else the one measured faster
            direct_kernels.floor_outside_kernel(points, lo, hi, top_code, codes, code_sum, low, high)
        ev = replace(ev, code_sum=code_sum, adc_low=low, adc_high=high)
    return ev if keep else replace(ev, codes=None)


def check_policy(policy: str) -> str:
    """``policy`` if it is one of :data:`OUT_OF_RANGE`, else :class:`CimError`."""
    if policy not in OUT_OF_RANGE:
        raise CimError(f"out_of_range = {policy!r}; expected one of {OUT_OF_RANGE}", field="out_of_range")
    return policy
