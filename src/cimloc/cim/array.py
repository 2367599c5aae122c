"""An HMGM programmed onto the FG-CIM array, and its evaluation (Fig. 2, Fig. 5).

:func:`program_array` takes a fitted HMGM, a device card and a :class:`CimConfig` and
builds a :class:`ProgrammedArray`:

1. the DAC mapping of the map's box (or its tiles) onto the gate-voltage range and the
   width check of the chosen width mode (:mod:`cimloc.cim.mapping`);
2. weights to integer column counts (:func:`cimloc.cim.columns.allocate_columns`), using
   the component weights divided by their normalizers ``Z_j`` so that the summed current
   is proportional to the map's density;
3. banks (:mod:`cimloc.cim.banking`): the components each bank holds, laid out bank by
   bank as physical columns (a component held by two banks has columns in both);
4. means to pair shifts ``D`` (the card's ``programming_for``, Fig. 3c), rounded to the
   mean precision, programmed by ISPP with verify (:mod:`cimloc.cim.programming`);
5. device-to-device variability sampled per physical transistor from the seed
   (:mod:`cimloc.cim.variability`); programming errors and variability move each column's
   peaks and peak current through the card's sensitivities.

Evaluation of points ``(K particles, N pixels, 3)``: DAC quantization (clipped inputs
counted), column currents (eq. 10-11), the summed current, the TIA, the N-bit log-ADC of
eq. 14, and the codes summed per particle as the log-likelihood buffers of Fig. 2 do.  Two
implementations agree bit for bit: the direct one, column by column, and a lookup table
of ADC codes for every DAC code triple (DACs of up to 8 bits), built once per bank.

The per-particle log-likelihood is affine in the summed codes:
``ll_k = a * sum_n code_kn + N * b`` with ``a = ln C / 2^N`` and ``b`` the offset that
turns ``ln I_LL`` back into the map's log-density (``ln p = ln I_LL - ln(I0 T) + ln A``,
``T`` the column budget, ``A = sum_j lambda_j / Z_j``), so it is comparable with the float
HMGM's ``log_likelihood_sum``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from cimloc.cim import kernels
from cimloc.cim.banking import bank_members, truncation_bound
from cimloc.cim.columns import ColumnAllocation, allocate_columns
from cimloc.cim.config import CimConfig, load_preset
from cimloc.cim.converters import dac_locate, log_adc_level
from cimloc.cim.errors import CimError
from cimloc.cim.mapping import DacMapping, array_widths_V, dac_mapping
from cimloc.cim.programming import ProgramResult, ispp_program, pair_targets, quantize_shifts
from cimloc.cim.variability import perturb_columns, sample_vth_offsets
from cimloc.threads import threads_for

__all__ = ["ProgrammedArray", "Evaluation", "program_array", "load_card", "map_view", "MapView"]


# ----------------------------------------------------------------------------- inputs
def load_card(spec: str):
    """The device card named by a config's ``device_card``: ``"default:<corner>"`` or a path."""
    from cimloc.device.card import DeviceCard, load_default_card

    if spec.startswith("default:"):
        return load_default_card(spec.split(":", 1)[1])
    return DeviceCard.load(spec)


@dataclass(frozen=True)
class MapView:
    """The parameters of an HMGM the array needs, validated (any object with HMGM's attributes)."""

    means: np.ndarray
    weights: np.ndarray
    sigma: np.ndarray
    alpha: np.ndarray
    log_norm: np.ndarray
    bounds: np.ndarray
    width_mode: str | None


def map_view(hmgm) -> MapView:
    """Read ``means_, weights_, sigma_, alpha_, log_norm_, bounds_`` (and the width mode) of a map."""
    missing = [
        a for a in ("means_", "weights_", "sigma_", "alpha_", "log_norm_", "bounds_") if getattr(hmgm, a, None) is None
    ]
    if missing:
        raise CimError(f"the map lacks {missing}; program a fitted HMGM", field=missing[0])
    mu = np.asarray(hmgm.means_, dtype=np.float64)
    if mu.ndim != 2 or mu.shape[1] != 3 or mu.shape[0] == 0 or not np.all(np.isfinite(mu)):
        raise CimError(f"means_ must be a finite (M, 3) array, got shape {mu.shape}", field="means_")
    M = mu.shape[0]
    w = np.asarray(hmgm.weights_, dtype=np.float64)
    if w.shape != (M,):
        raise CimError(f"weights_ must have shape ({M},), got {w.shape}", field="weights_")
    sig = np.asarray(hmgm.sigma_, dtype=np.float64)
    alp = np.asarray(hmgm.alpha_, dtype=np.float64)
    for name, v in (("sigma_", sig), ("alpha_", alp)):
        if v.shape not in ((), (3,), (M, 3)) or not np.all(np.isfinite(v)):
            raise CimError(f"{name} must be a scalar, (3,) or ({M}, 3), got shape {v.shape}", field=name)
    if np.any(sig <= 0) or np.any(alp < 0):
        raise CimError(f"widths must be sigma_ > 0 and alpha_ >= 0, got {sig.tolist()}, {alp.tolist()}", field="sigma_")
    ln = np.broadcast_to(np.asarray(hmgm.log_norm_, dtype=np.float64), (M,)).copy()
    mode = getattr(hmgm, "width_mode_", None) or getattr(hmgm, "width_mode", None)
    return MapView(
        means=mu,
        weights=w,
        sigma=np.broadcast_to(sig, (M, 3)).copy(),
        alpha=np.broadcast_to(alp, (M, 3)).copy(),
        log_norm=ln,
        bounds=np.asarray(hmgm.bounds_, dtype=np.float64),
        width_mode=mode,
    )


def _points(points) -> np.ndarray:
    p = np.asarray(points)
    if p.dtype not in (np.float32, np.float64):
        p = p.astype(np.float64)
    if p.ndim == 2:
        p = p[None]
    if p.ndim != 3 or p.shape[2] != 3:
        raise CimError(f"points must be (K particles, N pixels, 3), got shape {p.shape}", field="points")
    return np.ascontiguousarray(p)


def _check_finite(nonfinite: np.ndarray) -> None:
    # the kernels quantize non-finite coordinates safely and count them per particle
    if nonfinite.any():
        raise CimError(f"points contain {int(nonfinite.sum())} points with non-finite coordinates", field="points")


#: Lookups (points) below which the table path runs on one thread; from there the thread
#: count is the one measured fastest at the call site (:func:`cimloc.threads.threads_for`).
PARALLEL_LOOKUPS = 1 << 15


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Evaluation:
    """Output of :meth:`ProgrammedArray.evaluate`.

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


@dataclass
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
    bank_start : numpy.ndarray of int64, shape (B + 1,)
        Physical columns of bank ``b`` are ``bank_start[b]:bank_start[b + 1]``.
    component_of_column : numpy.ndarray of int64, shape (C,)
    mu_V, sigma_V, alpha_V : numpy.ndarray, shape (C, 3)
        Programmed peak positions and widths per physical column (V).
    i0_A : numpy.ndarray, shape (C,)
        Peak-current parameter ``I0`` of eq. 11 per column (A).
    program : ProgramResult
        The ISPP run.
    dvth_variability_V : numpy.ndarray, shape (C, 6)
        Sampled device-to-device V_TH offsets.
    tia_gain_ohm : float
    info : dict
        Summary numbers (weights, programming, clipping of shifts, truncation bounds).
    """

    config: CimConfig
    card: object
    mapping: DacMapping
    width_mode: str
    allocation: ColumnAllocation
    members: list
    bank_start: np.ndarray
    component_of_column: np.ndarray
    mu_V: np.ndarray
    sigma_V: np.ndarray
    alpha_V: np.ndarray
    i0_A: np.ndarray
    program: ProgramResult
    dvth_variability_V: np.ndarray
    tia_gain_ohm: float
    ln_density_offset: float
    info: dict = field(default_factory=dict)
    _tables: np.ndarray | None = field(default=None, repr=False)
    _slot_of_bank: np.ndarray | None = field(default=None, repr=False)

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

    def _kernel_args(self):
        m = self.mapping
        return (
            m.lo_m.astype(np.float64),
            (1.0 / m.tile_m).astype(np.float64),
            m.tiles.astype(np.int64),
            (1 << m.bits) - 1,
        )

    @property
    def i_ref_A(self) -> float:
        """Reference current (A) the compiled paths sum column currents in units of (the card's I0)."""
        return float(self.info["i0_A"])

    @property
    def _i0_rel(self) -> np.ndarray:
        return (self.i0_A / self.i_ref_A).astype(np.float32)

    def _adc_args(self):
        adc = self.config.adc
        return (float(self.tia_gain_ohm), float(adc.v_range_V), 1.0 / math.log(adc.code_efficiency), int(adc.levels))

    # ---- lookup tables
    @property
    def table_dtype(self):
        return np.uint8 if self.config.adc.bits <= 8 else np.uint16

    @property
    def table_bytes_per_bank(self) -> int:
        L = 1 << self.mapping.bits
        return L**3 * np.dtype(self.table_dtype).itemsize

    def _ensure_table_store(self):
        if self._tables is not None:
            return
        if self.mapping.bits > 8:
            raise CimError(
                f"the lookup table covers DACs of up to 8 bits, this array has {self.mapping.bits}; use path='direct'",
                field="dac.bits",
            )
        cap = int(self.config.lut.max_MiB * 2**20)
        slots = min(self.n_banks, cap // self.table_bytes_per_bank)
        if slots < 1:
            raise CimError(
                f"one table needs {self.table_bytes_per_bank / 2**20:.1f} MiB, over the cap of "
                f"{self.config.lut.max_MiB} MiB",
                field="lut.max_MiB",
            )
        L = 1 << self.mapping.bits
        self._tables = np.empty((slots, L**3), dtype=self.table_dtype)
        self._slot_of_bank = np.full(self.n_banks, -1, dtype=np.int64)

    @property
    def _base_of_bank(self) -> np.ndarray:
        L = 1 << self.mapping.bits
        return np.where(self._slot_of_bank >= 0, self._slot_of_bank * L**3, -1).astype(np.int64)

    def build_tables(self, banks=None) -> int:
        """Build the lookup tables of ``banks`` (all banks by default); returns how many were built.

        Each table holds the ADC code of every DAC code triple, from the per-column
        axis-factor rows (separable eq. 11), in a compiled, threaded kernel; stored in
        Morton order (:func:`cimloc.cim.kernels.morton_index`, read in code order with
        :meth:`table_codes`).
        """
        self._ensure_table_store()
        banks = range(self.n_banks) if banks is None else banks
        L = 1 << self.mapping.bits
        built = 0
        for b in banks:
            b = int(b)
            if self._slot_of_bank[b] >= 0:
                continue
            used = int((self._slot_of_bank >= 0).sum())
            if used >= self._tables.shape[0]:
                raise CimError(
                    f"the points touch more banks than {self._tables.shape[0]} tables of "
                    f"{self.table_bytes_per_bank / 2**20:.1f} MiB fit in the cap of "
                    f"{self.config.lut.max_MiB} MiB; raise lut.max_MiB, use fewer DAC bits or "
                    f"path='direct'",
                    field="lut.max_MiB",
                )
            s0, s1 = self.bank_start[b], self.bank_start[b + 1]
            fac = kernels.axis_factor_table(
                self.mapping.v_lo_V, self.mapping.lsb_V, L, self.mu_V[s0:s1], self.sigma_V[s0:s1], self.alpha_V[s0:s1]
            )
            kernels.build_table_kernel(fac, self._i0_rel[s0:s1], self.i_ref_A, *self._adc_args(), self._tables[used])
            self._slot_of_bank[b] = used
            built += 1
        return built

    def table_codes(self, bank: int = 0) -> np.ndarray:
        """The built lookup table of ``bank`` in code order: ``(L, L, L)``, ``[c0, c1, c2]`` -> ADC code."""
        if self._tables is None or not 0 <= bank < self.n_banks or self._slot_of_bank[bank] < 0:
            raise CimError(
                f"the table of bank {bank} is not built (banks: {self.n_banks}); call build_tables([{bank}]) first",
                field="bank",
            )
        L = 1 << self.mapping.bits
        c = np.arange(L)
        j = kernels.morton_index(c[:, None, None], c[None, :, None], c[None, None, :])
        return self._tables[self._slot_of_bank[bank]][j]

    # ---- evaluation
    def evaluate(self, points, path: str = "auto", return_codes: bool = False) -> Evaluation:
        """Run points ``(K, N, 3)`` (m, map frame) through the array.

        Parameters
        ----------
        points : array_like, shape (K, N, 3) or (N, 3)
        path : str
            ``"direct"`` (column by column), ``"lut"`` (lookup table) or ``"auto"`` (the
            table when the DACs have at most 8 bits).
        return_codes : bool
            Also return the per-pixel codes from the table path.

        Returns
        -------
        Evaluation
        """
        p = _points(points)
        K, N = p.shape[:2]
        if path == "auto":
            path = "lut" if self.mapping.bits <= 8 else "direct"
        lo, inv_tile, ntiles, max_code = self._kernel_args()
        clipped = np.zeros(K, dtype=np.int64)
        nonfinite = np.empty(K, dtype=np.int64)
        top = self.config.adc.levels - 1
        if path == "direct":
            codes = np.empty((K, N), dtype=np.uint16)
            cur = np.empty((K, N), dtype=np.float64)
            kernels.direct_kernel(
                p,
                lo,
                inv_tile,
                ntiles,
                max_code,
                self.mapping.v_lo_V,
                self.mapping.lsb_V,
                self.mu_V,
                self.sigma_V,
                self.alpha_V,
                self._i0_rel,
                self.i_ref_A,
                self.bank_start,
                *self._adc_args(),
                codes,
                cur,
                clipped,
                nonfinite,
            )
            _check_finite(nonfinite)
            return Evaluation(
                code_sum=codes.sum(axis=1, dtype=np.int64),
                codes=codes,
                currents_A=cur,
                dac_clipped=clipped,
                adc_low=(codes == 0).sum(axis=1),
                adc_high=(codes == top).sum(axis=1),
                path="direct",
            )
        if path != "lut":
            raise CimError(f"path must be 'auto', 'direct' or 'lut', got {path!r}", field="path")
        self._ensure_table_store()
        if self.n_banks == 1:
            self.build_tables([0])
        else:
            hit = kernels.touched_banks_kernel(p, lo, inv_tile, ntiles, max_code, self.n_banks)
            need = [b for b in np.flatnonzero(hit) if self._slot_of_bank[b] < 0]
            if need:
                self.build_tables(need)
        codes = np.empty((K, N) if return_codes else (0, 0), dtype=np.uint16)
        code_sum = np.empty(K, dtype=np.int64)
        low = np.empty(K, dtype=np.int64)
        high = np.empty(K, dtype=np.int64)
        with threads_for(K * N, PARALLEL_LOOKUPS):
            kernels.lookup_kernel(
                p,
                lo,
                inv_tile,
                ntiles,
                max_code,
                self._tables.reshape(-1),
                self._base_of_bank,
                top,
                bool(return_codes),
                max(1, min(K, 4 * numba.get_num_threads())),
                codes,
                code_sum,
                clipped,
                low,
                high,
                nonfinite,
            )
        _check_finite(nonfinite)
        return Evaluation(
            code_sum=code_sum,
            codes=codes if return_codes else None,
            currents_A=None,
            dac_clipped=clipped,
            adc_low=low,
            adc_high=high,
            path="lut",
        )

    def log_likelihood(self, points, path: str = "auto") -> np.ndarray:
        """Per-particle log-likelihood (K,) in nats: ``a * sum of codes + N * b`` (eq. 12 on the chip).

        The likelihood backend of the particle filter; comparable with the float HMGM's
        per-particle sum of ``score_samples``.
        """
        p = _points(points)
        ev = self.evaluate(p, path=path)
        return ev.code_sum * self.nats_per_code + p.shape[1] * self.nats_offset

    def pixel_log_likelihood(self, points, path: str = "direct") -> np.ndarray:
        """Per-pixel log-likelihood (K, N) in nats from the ADC codes."""
        ev = self.evaluate(points, path=path, return_codes=True)
        return ev.codes * self.nats_per_code + self.nats_offset

    def analog_log_likelihood(self, points) -> np.ndarray:
        """Per-pixel log-likelihood (K, N) from the summed current before the ADC (nats)."""
        ev = self.evaluate(points, path="direct")
        with np.errstate(divide="ignore"):
            return np.log(ev.currents_A) + self.ln_density_offset

    def banks_of(self, points) -> np.ndarray:
        """Bank index selected by each point, (K, N)."""
        p = _points(points).astype(np.float64)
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


# ----------------------------------------------------------------------------- programming
def program_array(
    hmgm,
    card=None,
    config: CimConfig | str | None = None,
    *,
    seed=0,
    width_mode: str | None = None,
    variability: bool = True,
) -> ProgrammedArray:
    """Program a fitted HMGM onto the array (see the module docstring for the steps).

    Parameters
    ----------
    hmgm
        A fitted :class:`cimloc.maps.HMGM` (or any object with its attributes).
    card : DeviceCard, optional
        Device card; default: the one the config names (the shipped FreePDK45 card).
    config : CimConfig or str, optional
        A config or a preset name; default ``"fgcim45"``.
    seed : int or numpy.random.SeedSequence
        Seeds the ISPP pulse spread and the V_TH variability (independent streams).
    width_mode : str, optional
        Overrides ``config.width_mode``.
    variability : bool
        ``False`` skips sampling device variability altogether (``sigma(V_TH) = 0`` gives
        the identical array).

    Returns
    -------
    ProgrammedArray
    """
    if config is None:
        config = load_preset("fgcim45")
    elif isinstance(config, str):
        config = load_preset(config)
    if card is None:
        card = load_card(config.device_card)
    mode = width_mode or config.width_mode
    mv = map_view(hmgm)
    M = mv.means.shape[0]
    mapping = dac_mapping(mv.bounds, config)
    sig_V_comp, alp_V_comp = array_widths_V(mv.sigma, mv.alpha, card, mapping, mode, M)
    if config.dac.v_hi_V > float(card.vdd_V) + 1e-12 or config.dac.v_lo_V < -1e-12:
        raise CimError(
            f"DAC range [{config.dac.v_lo_V}, {config.dac.v_hi_V}] V leaves the supply "
            f"[0, {card.vdd_V}] V of the device card",
            field="dac.v_hi_V",
        )

    # weights -> columns (weights over normalizers so the current follows the density)
    eff = mv.weights * np.exp(-(mv.log_norm - mv.log_norm.min()))
    alloc = allocate_columns(eff, config.columns, config.min_columns_per_component)
    ln_A = float(np.log(np.sum(mv.weights * np.exp(-(mv.log_norm - mv.log_norm.min())))) - mv.log_norm.min())

    # banks
    if config.banking.enabled:
        members = bank_members(mv.means, mapping, config.banking.overlap_m)
    else:
        members = [np.arange(M, dtype=np.int64)]
    comp_cols, bank_of_col = [], []
    starts = [0]
    for b, mem in enumerate(members):
        cols = np.repeat(mem, alloc.counts[mem])
        comp_cols.append(cols)
        bank_of_col.append(np.full(cols.size, b, dtype=np.int64))
        starts.append(starts[-1] + cols.size)
    comp = np.concatenate(comp_cols) if comp_cols else np.zeros(0, np.int64)
    bank_of_col = np.concatenate(bank_of_col)
    bank_start = np.asarray(starts, dtype=np.int64)
    C = comp.size

    # means -> peak voltages in each bank's tile frame -> pair shifts -> ISPP
    tile_lo = np.stack([mapping.tile_lo_m(b) for b in range(len(members))]) if members else np.zeros((0, 3))
    peak_V = mapping.v_lo_V + mapping.scale_V_per_m * (mv.means[comp] - tile_lo[bank_of_col])
    D = card.programming_for(peak_V)
    D_q, shift_clipped = quantize_shifts(D, config.programming)
    if shift_clipped.any():
        worst = float(np.abs(D).max())
        raise CimError(
            f"{int(shift_clipped.sum())} peak positions need a V_TH shift beyond the programmable "
            f"+-{config.programming.dvth_max_V} V (largest |D| = {worst:.3f} V, peaks up to "
            f"{float(np.abs(peak_V).max()):.3f} V); raise programming.dvth_max_V to at least "
            f"{worst:.3f} or reduce banking.overlap_m",
            field="programming.dvth_max_V",
        )
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    ss_prog, ss_var = ss.spawn(2)
    targets = pair_targets(D_q)
    prog = ispp_program(targets, config.programming, np.random.default_rng(ss_prog))
    if not prog.all_converged:
        raise CimError(
            f"{int((~prog.converged).sum())} of {prog.converged.size} transistors did not "
            f"verify within {config.programming.verify_tol_V} V after "
            f"{config.programming.max_pulses} pulses (largest error "
            f"{prog.max_abs_error_V:.4g} V); raise programming.max_pulses or the step",
            field="programming.max_pulses",
        )
    if variability:
        dvar = sample_vth_offsets(C, config.variability.sigma_vth_V, np.random.default_rng(ss_var))
    else:
        dvar = np.zeros((C, 6))
    mu_nom = card.programmed_mu(D_q)
    eps = prog.error_V + dvar if variability else prog.error_V
    mu_V, ln_i0 = perturb_columns(mu_nom, math.log(float(card.i0_A)), eps, card.dmu_dvth, card.dlnI0_dvth)
    i0_A = np.exp(ln_i0)

    T = alloc.budget
    ln_offset = -math.log(float(card.i0_A) * T) + ln_A

    bounds = (
        truncation_bound(alloc.realized_weights, members, mv.sigma, mv.alpha, config.banking.overlap_m)
        if config.banking.enabled
        else np.zeros(1)
    )
    info = {
        "allocation": alloc.summary(),
        "programming": prog.summary(),
        "physically_consistent": mode == "device",
        "map_width_mode": mv.width_mode,
        "sigma_vth_V": config.variability.sigma_vth_V if variability else 0.0,
        "truncation_bound_max": float(bounds.max()),
        "i0_A": float(card.i0_A),
        "column_budget": T,
    }
    arr = ProgrammedArray(
        config=config,
        card=card,
        mapping=mapping,
        width_mode=mode,
        allocation=alloc,
        members=members,
        bank_start=bank_start,
        component_of_column=comp,
        mu_V=np.ascontiguousarray(mu_V),
        sigma_V=np.ascontiguousarray(sig_V_comp[comp]),
        alpha_V=np.ascontiguousarray(alp_V_comp[comp]),
        i0_A=np.ascontiguousarray(i0_A),
        program=prog,
        dvth_variability_V=dvar,
        tia_gain_ohm=1.0,
        ln_density_offset=ln_offset,
        info=info,
    )
    # TIA: a given feedback resistance, or full scale at `headroom` times the largest summed
    # current found at the component means (where the mixture peaks)
    if config.tia.gain_ohm is not None:
        arr.tia_gain_ohm = float(config.tia.gain_ohm)
    else:
        peak = float(arr.evaluate(mv.means[None], path="direct").currents_A.max())
        arr.tia_gain_ohm = float(config.adc.v_range_V / (config.tia.headroom * peak))
    return arr
