"""An HMGM programmed onto the FG-CIM array: the finished array and what it computes (Fig. 2, Fig. 5).

A :class:`ProgrammedArray` is made by :func:`cimloc.cim.array.program_array` and not
changed afterwards (its lookup tables are a cache, filled on demand).  It evaluates points
``(K particles, N pixels, 3)`` by the direct path (:mod:`cimloc.cim.evaluation`) or the
lookup tables (:mod:`cimloc.cim.lookup`), which agree bit for bit, under an out-of-range
policy, and turns the summed codes into log-likelihoods.

The per-particle log-likelihood is affine in the summed codes:
``ll_k = a * sum_n code_kn + N * b`` with ``a = ln C / 2^N`` and ``b`` the offset that
turns ``ln I_LL`` back into the map's log-density (``ln p = ln I_LL - ln(I0 T) + ln A``,
``T`` the column budget, ``A = sum_j lambda_j / Z_j``), so it is comparable with the float
HMGM's ``log_likelihood_sum``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cimloc.cim.columns import ColumnAllocation
from cimloc.cim.config import CimConfig
from cimloc.cim.converters import dac_locate, log_adc_level
from cimloc.cim.errors import CimError
from cimloc.cim.evaluation import (
    Columns,
    Evaluation,
    Readout,
    apply_out_of_range,
    as_points,
    check_policy,
    evaluate_direct,
)
from cimloc.cim.lookup import MAX_TABLE_BITS, LookupTables
from cimloc.cim.mapping import DacMapping
from cimloc.cim.noise import with_read_noise
from cimloc.cim.programming import ProgramResult

__all__ = ["ProgrammedArray"]


@dataclass(frozen=True, eq=False)
class ProgrammedArray:
    """An HMGM programmed onto banks of inverter columns; see the module docstring.

    Attributes
    ----------
    config : CimConfig
    card
        The device card used.
    mapping : DacMapping
    width_mode : str
        ``"device"`` (physically consistent) or ``"metres"`` (the paper's mode).
    allocation : ColumnAllocation
        Column counts per component (over the map's budget).
    members : list of numpy.ndarray
        Components held by each bank.
    component_of_column : numpy.ndarray of int64, shape (C,)
    columns : Columns
        The programmed physical columns (peaks, widths, ``I0``, bank layout).
    program : ProgramResult
        The ISPP run.
    dvth_variability_V : numpy.ndarray, shape (C, 6)
        Sampled device-to-device V_TH offsets.
    readout : Readout
        The TIA and the log-ADC.
    ln_density_offset : float
        ``ln p - ln I`` of a summed current ``I`` (A): ``-ln(I0 T) + ln A``.
    lookup : LookupTables
        The banks' lookup tables (built on demand).
    info : dict
        Summary numbers (weights, programming, clipping of shifts, truncation bounds).
    peak_residual_V : numpy.ndarray, shape (C, 3), optional
        Residual peak error of each column's programming in the card's coupled model (V):
        the solve's residual plus the mean-bit quantization (``info["peak_residual"]``
        summarizes it).
    noise_rng : numpy.random.Generator, optional
        With ``config.noise.enabled``: the stream the read noise of every evaluation is drawn
        from (:func:`cimloc.cim.noise.noisy_codes`); the ``"auto"`` and ``"direct"`` paths
        then convert the column currents with noise, and the tables (noiseless codes) are not
        used.  ``None``: noiseless conversions.
    """

    config: CimConfig
    card: object
    mapping: DacMapping
    width_mode: str
    allocation: ColumnAllocation
    members: list
    component_of_column: np.ndarray
    columns: Columns
    program: ProgramResult
    dvth_variability_V: np.ndarray
    readout: Readout
    ln_density_offset: float
    lookup: LookupTables
    info: dict
    peak_residual_V: np.ndarray | None = None
    noise_rng: np.random.Generator | None = None

    @property
    def read_noise(self) -> bool:
        """Whether the evaluations draw read noise (``config.noise.enabled``)."""
        return self.noise_rng is not None

    # ---- columns
    @property
    def mu_V(self) -> np.ndarray:
        """Programmed peak positions per physical column (V), (C, 3)."""
        return self.columns.mu_V

    @property
    def sigma_V(self) -> np.ndarray:
        return self.columns.sigma_V

    @property
    def alpha_V(self) -> np.ndarray:
        return self.columns.alpha_V

    @property
    def i0_A(self) -> np.ndarray:
        """Peak-current parameter ``I0`` of eq. 11 per column (A), (C,)."""
        return self.columns.i0_A

    @property
    def bank_start(self) -> np.ndarray:
        """Physical columns of bank ``b`` are ``bank_start[b]:bank_start[b + 1]``."""
        return self.columns.bank_start

    @property
    def i_ref_A(self) -> float:
        """Reference current (A) the compiled paths sum column currents in units of (the card's I0)."""
        return self.columns.i_ref_A

    @property
    def tia_gain_ohm(self) -> float:
        return self.readout.tia_gain_ohm

    # ---- sizes
    @property
    def n_columns(self) -> int:
        """Physical columns over all banks."""
        return int(self.bank_start[-1])

    @property
    def n_banks(self) -> int:
        return len(self.members)

    @property
    def bank_columns(self) -> np.ndarray:
        """Physical columns per bank."""
        return np.diff(self.bank_start)

    # ---- conversion constants
    @property
    def nats_per_code(self) -> float:
        """Slope ``a`` of the per-pixel log-likelihood against the ADC code (nats)."""
        return self.config.adc.nats_per_code

    @property
    def nats_offset(self) -> float:
        """Offset ``b``: per-pixel log-likelihood of code 0 (nats)."""
        adc = self.config.adc
        return float(
            log_adc_level(0, adc.v_range_V, adc.code_efficiency, adc.bits)
            - math.log(self.tia_gain_ohm)
            + self.ln_density_offset
        )

    # ---- lookup tables
    @property
    def table_dtype(self):
        return self.lookup.dtype.type

    @property
    def table_bytes_per_bank(self) -> int:
        return self.lookup.bytes_per_bank

    def build_tables(self, banks=None) -> int:
        """Build the lookup tables of ``banks`` (all banks by default); returns how many were built."""
        return self.lookup.build(banks)

    def table_codes(self, bank: int = 0) -> np.ndarray:
        """The built lookup table of ``bank`` in code order: ``(L, L, L)``, ``[c0, c1, c2]`` -> ADC code."""
        return self.lookup.codes(bank)

    # ---- evaluation
    def evaluate(
        self, points, path: str = "auto", return_codes: bool = False, out_of_range: str = "clip"
    ) -> Evaluation:
        """Run points ``(K, N, 3)`` (m, map frame) through the array.

        Parameters
        ----------
        points : array_like, shape (K, N, 3) or (N, 3)
        path : str
            ``"direct"`` (column by column), ``"lut"`` (lookup table) or ``"auto"`` (the
            table when the DACs have at most 8 bits).
        return_codes : bool
            Also return the per-pixel codes from the table path.
        out_of_range : str
            ``"clip"`` (the DACs clip coordinates outside the mapped box onto its faces) or
            ``"floor"`` (such pixels get code 0; :mod:`cimloc.cim.evaluation`).

        With read noise (:attr:`read_noise`) ``"auto"`` is the direct path, whose codes are
        then drawn with the noise, and ``"lut"`` is refused.

        Returns
        -------
        Evaluation
        """
        check_policy(out_of_range)
        p = as_points(points)
        if path == "auto":
            path = "lut" if self.mapping.bits <= MAX_TABLE_BITS and not self.read_noise else "direct"
        if path == "lut" and self.read_noise:
            raise CimError(
                "the lookup tables hold noiseless codes; with noise.enabled use path='auto' or 'direct'",
                field="noise.enabled",
            )
        if path == "direct":
            ev = evaluate_direct(p, self.mapping, self.columns, self.readout)
            if self.read_noise:
                ev = with_read_noise(ev, self, self.noise_rng)
        elif path == "lut":  # the table path applies the floor in its own pass
            return self.lookup.evaluate(p, return_codes, floor=out_of_range == "floor")
        else:
            raise CimError(f"path must be 'auto', 'direct' or 'lut', got {path!r}", field="path")
        return apply_out_of_range(ev, p, self.mapping, out_of_range, self.readout.top_code, return_codes)

    def log_likelihood(self, points, path: str = "auto", out_of_range: str = "clip") -> np.ndarray:
        """Per-particle log-likelihood (K,) in nats: ``a * sum of codes + N * b`` (eq. 12 on the chip).

        Comparable with the float HMGM's per-particle sum of ``score_samples``.
        """
        p = as_points(points)
        ev = self.evaluate(p, path=path, out_of_range=out_of_range)
        return ev.code_sum * self.nats_per_code + p.shape[1] * self.nats_offset

    def pixel_log_likelihood(self, points, path: str = "direct", out_of_range: str = "clip") -> np.ndarray:
        """Per-pixel log-likelihood (K, N) in nats from the ADC codes."""
        ev = self.evaluate(points, path=path, return_codes=True, out_of_range=out_of_range)
        return ev.codes * self.nats_per_code + self.nats_offset

    def analog_log_likelihood(self, points) -> np.ndarray:
        """Per-pixel log-likelihood (K, N) from the summed current before the ADC (nats)."""
        ev = self.evaluate(points, path="direct")
        with np.errstate(divide="ignore"):
            return np.log(ev.currents_A) + self.ln_density_offset

    def banks_of(self, points) -> np.ndarray:
        """Bank index selected by each point, (K, N)."""
        p = as_points(points).astype(np.float64)
        m = self.mapping
        t = np.stack(
            [dac_locate(p[..., a], m.lo_m[a], m.tile_m[a], int(m.tiles[a]), m.bits)[0] for a in range(3)], axis=-1
        )
        return m.bank_index(t)

    def summary(self) -> dict:
        """JSON-ready description of the programmed array."""
        return {
            "width_mode": self.width_mode,
            "banks": self.n_banks,
            "physical_columns": self.n_columns,
            "columns_per_bank_max": int(self.bank_columns.max()),
            "dac_scale_V_per_m": self.mapping.scale_V_per_m.tolist(),
            "tile_m": self.mapping.tile_m.tolist(),
            "tia_gain_ohm": self.tia_gain_ohm,
            "nats_per_code": self.nats_per_code,
            **self.info,
        }
