"""Lookup tables of the array: the ADC code of every DAC code triple, per bank, built on demand.

For DACs of up to 8 bits a bank's table of ``L^3`` codes (``L = 2^bits``) replaces its
columns: :class:`LookupTables` builds a bank's table the first time a point selects the
bank (from the per-column axis-factor rows of separable eq. 11, or from the columns' grids
of the card's 3-D column table, in a compiled, threaded kernel), keeps it within the
memory cap ``lut.max_MiB`` and reads the codes of the points from it.  The tables hold
exactly the codes of the direct path (:func:`cimloc.cim.evaluation.evaluate_direct`), so
the two paths agree bit for bit.
Tables are stored in Morton order (:func:`cimloc.cim.table_kernels.morton_index`).
"""

from __future__ import annotations

import numba
import numpy as np

from cimloc.cim import table_kernels
from cimloc.cim.errors import CimError
from cimloc.cim.evaluation import Columns, Evaluation, Readout, check_finite, quantizer_args
from cimloc.cim.mapping import DacMapping
from cimloc.threads import threads_for

__all__ = ["LookupTables", "PARALLEL_LOOKUPS", "MAX_TABLE_BITS"]

#: Lookups (points) below which the table path runs on one thread; from there the thread
#: count is the one measured fastest at the call site (:func:`cimloc.threads.threads_for`).
PARALLEL_LOOKUPS = 1 << 15

#: Largest DAC resolution a table covers.
MAX_TABLE_BITS = 8


class LookupTables:
    """The lookup tables of one programmed array's banks, a cache filled bank by bank.

    Parameters
    ----------
    mapping : DacMapping
    columns : Columns
    readout : Readout
    adc_bits : int
        ADC resolution (tables of 8-bit codes take one byte per entry, else two).
    max_MiB : float
        Memory cap of all tables together.
    """

    def __init__(self, mapping: DacMapping, columns: Columns, readout: Readout, adc_bits: int, max_MiB: float):
        self.mapping = mapping
        self.columns = columns
        self.readout = readout
        self.dtype = np.dtype(np.uint8 if adc_bits <= 8 else np.uint16)
        self.max_MiB = max_MiB
        self.n_banks = len(columns.bank_start) - 1
        self._tables: np.ndarray | None = None
        self._flat: np.ndarray | None = None
        self._slot_of_bank: np.ndarray | None = None

    @property
    def bytes_per_bank(self) -> int:
        """Size of one bank's table (bytes)."""
        return (1 << self.mapping.bits) ** 3 * self.dtype.itemsize

    @property
    def n_built(self) -> int:
        """Tables built so far."""
        return 0 if self._slot_of_bank is None else int((self._slot_of_bank >= 0).sum())

    def clear(self) -> None:
        """Drop every built table (they are rebuilt on the next lookup)."""
        self._tables = None
        self._flat = None
        self._slot_of_bank = None

    def _ensure_store(self) -> None:
        if self._tables is not None:
            return
        if self.mapping.bits > MAX_TABLE_BITS:
            raise CimError(
                f"the lookup table covers DACs of up to {MAX_TABLE_BITS} bits, this array has {self.mapping.bits}; "
                "use path='direct'",
                field="dac.bits",
            )
        cap = int(self.max_MiB * 2**20)
        slots = min(self.n_banks, cap // self.bytes_per_bank)
        if slots < 1:
            raise CimError(
                f"one table needs {self.bytes_per_bank / 2**20:.1f} MiB, over the cap of {self.max_MiB} MiB",
                field="lut.max_MiB",
            )
        L = 1 << self.mapping.bits
        # the tables end to end and one 0 after them: the out-of-range floor's code (the sentinel)
        self._flat = np.empty(slots * L**3 + 1, dtype=self.dtype)
        self._flat[-1] = 0
        self._tables = self._flat[:-1].reshape(slots, L**3)
        self._slot_of_bank = np.full(self.n_banks, -1, dtype=np.int64)

    def _base_of_bank(self) -> np.ndarray:
        L = 1 << self.mapping.bits
        return np.where(self._slot_of_bank >= 0, self._slot_of_bank * L**3, -1).astype(np.int64)

    def build(self, banks=None) -> int:
        """Build the tables of ``banks`` (all banks by default) not built yet; returns how many were built."""
        self._ensure_store()
        banks = range(self.n_banks) if banks is None else banks
        L = 1 << self.mapping.bits
        col = self.columns
        built = 0
        for b in banks:
            b = int(b)
            if self._slot_of_bank[b] >= 0:
                continue
            used = self.n_built
            if used >= self._tables.shape[0]:
                raise CimError(
                    f"the points touch more banks than {self._tables.shape[0]} tables of "
                    f"{self.bytes_per_bank / 2**20:.1f} MiB fit in the cap of "
                    f"{self.max_MiB} MiB; raise lut.max_MiB, use fewer DAC bits or path='direct'",
                    field="lut.max_MiB",
                )
            s0, s1 = col.bank_start[b], col.bank_start[b + 1]
            if col.grid is not None:
                table_kernels.build_grid_table_kernel(
                    col.grid[s0:s1],
                    col.grid_base_V[s0:s1],
                    col.grid_inv_step,
                    col.leak_rel[s0:s1],
                    self.mapping.v_lo_V,
                    self.mapping.lsb_V,
                    L,
                    col.i_ref_A,
                    *self.readout.kernel_args(),
                    self._tables[used],
                )
            else:
                fac = table_kernels.axis_factor_table(
                    self.mapping.v_lo_V,
                    self.mapping.lsb_V,
                    L,
                    col.mu_V[s0:s1],
                    col.sigma_V[s0:s1],
                    col.sigma_hi[s0:s1],
                    col.alpha_V[s0:s1],
                    col.alpha_hi[s0:s1],
                )
                table_kernels.build_table_kernel(
                    fac,
                    col.i0_rel[s0:s1],
                    col.leak_rel[s0:s1],
                    col.i_ref_A,
                    *self.readout.kernel_args(),
                    self._tables[used],
                )
            self._slot_of_bank[b] = used
            built += 1
        return built

    def codes(self, bank: int = 0) -> np.ndarray:
        """The built table of ``bank`` in code order: ``(L, L, L)``, ``[c0, c1, c2]`` -> ADC code."""
        if self._tables is None or not 0 <= bank < self.n_banks or self._slot_of_bank[bank] < 0:
            raise CimError(
                f"the table of bank {bank} is not built (banks: {self.n_banks}); call build_tables([{bank}]) first",
                field="bank",
            )
        L = 1 << self.mapping.bits
        c = np.arange(L)
        j = table_kernels.morton_index(c[:, None, None], c[None, :, None], c[None, None, :])
        return self._tables[self._slot_of_bank[bank]][j]

    def box(self, dtype) -> tuple[np.ndarray, np.ndarray]:
        """The mapped box ``(lo, hi)`` in the points' precision ``dtype``, as the out-of-range floor compares."""
        return self.mapping.lo_m.astype(dtype), self.mapping.hi_m.astype(dtype)

    def evaluate(self, points: np.ndarray, return_codes: bool, floor: bool = False) -> Evaluation:
        """Codes of ``points`` (from :func:`~cimloc.cim.evaluation.as_points`) read from the tables.

        Builds the tables of the banks the points select first.  With ``floor`` the points
        outside the mapped box read code 0 (the ``"floor"`` policy of
        :mod:`cimloc.cim.evaluation`, applied in the lookup's own pass).
        """
        K, N = points.shape[:2]
        q = quantizer_args(self.mapping)
        self._ensure_store()
        if self.n_banks == 1:
            self.build([0])
        else:
            hit = table_kernels.touched_banks_kernel(points, *q, self.n_banks)
            need = [b for b in np.flatnonzero(hit) if self._slot_of_bank[b] < 0]
            if need:
                self.build(need)
        codes = np.empty((K, N) if return_codes else (0, 0), dtype=np.uint16)
        code_sum, clipped, low, high, nonfinite = (np.empty(K, dtype=np.int64) for _ in range(5))
        with threads_for(K * N, PARALLEL_LOOKUPS) as n_threads:
            kernel = table_kernels.lookup_kernel if n_threads > 1 else table_kernels.lookup_kernel_serial
            kernel(
                points,
                *q,
                self._flat,
                self._base_of_bank(),
                self.readout.top_code,
                bool(floor),
                *self.box(points.dtype),
                self._flat.size - 1,
                bool(return_codes),
                max(1, min(K, 4 * numba.get_num_threads())),
                codes,
                code_sum,
                clipped,
                low,
                high,
                nonfinite,
            )
        check_finite(nonfinite)
        return Evaluation(
            code_sum=code_sum,
            codes=codes if return_codes else None,
            currents_A=None,
            dac_clipped=clipped,
            adc_low=low,
            adc_high=high,
            path="lut",
        )

    def kernel_params(self, floor: bool) -> tuple | None:
        """The arguments of :func:`cimloc.cim.table_kernels.lookup_particle_nb` after the points, or None.

        ``(lo, 1 / tile, tiles, max code, tables, offset of each bank, top code, floor, box lo,
        box hi, offset of the floor's 0)`` for float32 points, with every bank's table built; None when the tables of
        all banks do not fit in the memory cap (the caller then goes through :meth:`evaluate`,
        which builds only the banks the points touch).
        """
        if self.mapping.bits > MAX_TABLE_BITS or self.n_banks * self.bytes_per_bank > self.max_MiB * 2**20:
            return None
        self.build()
        return (
            *quantizer_args(self.mapping),
            self._flat,
            self._base_of_bank(),
            self.readout.top_code,
            bool(floor),
            *self.box(np.float32),
            self._flat.size - 1,
        )
