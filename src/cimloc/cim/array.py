"""Programming a fitted HMGM onto the FG-CIM array (Fig. 2, Fig. 5, Fig. 6).

:func:`program_array` takes a fitted HMGM, a device card and a :class:`CimConfig` and
returns a finished :class:`~cimloc.cim.programmed.ProgrammedArray`, in named steps:

1. :func:`map_view` -- the map's parameters, validated;
2. :func:`map_onto_dacs` -- the DAC mapping of the map's box (or its tiles) onto the
   gate-voltage range and the width check of the chosen width mode
   (:mod:`cimloc.cim.mapping`);
3. :func:`column_budget` -- weights to integer column counts
   (:func:`cimloc.cim.columns.allocate_columns`), using the component weights divided by
   their normalizers ``Z_j`` so that the summed current is proportional to the map's density;
4. :func:`bank_layout` -- the components each bank holds (:mod:`cimloc.cim.banking`), laid
   out bank by bank as physical columns (a component held by two banks has columns in both);
5. :func:`program_means` -- means to the three pair shifts ``D`` of each column, solved
   together through the card's coupled model of the 3-D peak (``programming_for``: a
   linear solve with the full 3 x 3 sensitivity, then Newton steps on the measured
   quadratic ``peak_poly``), rounded to the mean precision, programmed by ISPP with verify
   (:mod:`cimloc.cim.programming`); the residual peak error is kept;
6. :func:`vary_columns` -- device-to-device variability sampled per physical transistor
   from the seed (:mod:`cimloc.cim.variability`); the quantized shifts go through the same
   coupled model, and the ISPP errors and variability move each column's peaks and peak
   current through the card's 3-D peak sensitivities;
7. :func:`tia_readout` -- the TIA gain (given, or full scale at ``headroom`` times the
   largest summed current at the component means) and the log-ADC;
8. the lookup tables (:class:`~cimloc.cim.lookup.LookupTables`), built on demand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cimloc.cim.banking import bank_members, truncation_bound
from cimloc.cim.columns import ColumnAllocation, allocate_columns
from cimloc.cim.config import CimConfig, load_preset
from cimloc.cim.errors import CimError
from cimloc.cim.evaluation import Columns, Evaluation, Readout, evaluate_direct
from cimloc.cim.grid_columns import grid_columns, table_offsets
from cimloc.cim.lookup import LookupTables
from cimloc.cim.mapping import DacMapping, array_widths_V, dac_mapping
from cimloc.cim.programmed import ProgrammedArray
from cimloc.cim.programming import ProgramResult, ispp_program, pair_targets, quantize_shifts
from cimloc.cim.variability import perturb_columns, sample_vth_offsets
from cimloc.device.card import load_card

__all__ = [
    "program_array",
    "load_card",
    "map_view",
    "MapView",
    "BankLayout",
    "map_onto_dacs",
    "column_budget",
    "bank_layout",
    "program_means",
    "vary_columns",
    "tia_readout",
    # the array type and its evaluation, defined in cimloc.cim.programmed / .evaluation
    "ProgrammedArray",
    "Evaluation",
]


# ----------------------------------------------------------------------------- inputs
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


# ----------------------------------------------------------------------------- steps
def map_onto_dacs(view: MapView, card, config: CimConfig, width_mode: str):
    """Step 2: the DAC mapping of the map's box and the components' widths in volts (M, 3) each.

    Refuses widths that do not fit ``width_mode`` and a DAC range outside the card's supply.
    """
    mapping = dac_mapping(view.bounds, config)
    sigma_V, alpha_V = array_widths_V(view.sigma, view.alpha, card, mapping, width_mode, view.means.shape[0])
    if config.dac.v_hi_V > float(card.vdd_V) + 1e-12 or config.dac.v_lo_V < -1e-12:
        raise CimError(
            f"DAC range [{config.dac.v_lo_V}, {config.dac.v_hi_V}] V leaves the supply "
            f"[0, {card.vdd_V}] V of the device card",
            field="dac.v_hi_V",
        )
    return mapping, sigma_V, alpha_V


def column_budget(view: MapView, config: CimConfig) -> tuple[ColumnAllocation, float]:
    """Step 3: column counts per component and ``ln A``, ``A = sum_j lambda_j / Z_j``.

    The weights are divided by the normalizers so that the summed current follows the density.
    """
    ln_z = view.log_norm
    eff = view.weights * np.exp(-(ln_z - ln_z.min()))
    alloc = allocate_columns(eff, config.columns, config.min_columns_per_component)
    ln_A = float(np.log(np.sum(view.weights * np.exp(-(ln_z - ln_z.min())))) - ln_z.min())
    return alloc, ln_A


@dataclass(frozen=True)
class BankLayout:
    """Which components each bank holds and the physical columns that hold them, bank by bank.

    Attributes
    ----------
    members : list of numpy.ndarray
        Components held by each bank.
    component_of_column, bank_of_column : numpy.ndarray of int64, shape (C,)
    bank_start : numpy.ndarray of int64, shape (B + 1,)
    """

    members: list
    component_of_column: np.ndarray
    bank_of_column: np.ndarray
    bank_start: np.ndarray


def bank_layout(view: MapView, mapping: DacMapping, alloc: ColumnAllocation, config: CimConfig) -> BankLayout:
    """Step 4: the banks' members (one bank of every component when banking is off) and their columns."""
    if config.banking.enabled:
        members = bank_members(view.means, mapping, config.banking.overlap_m)
    else:
        members = [np.arange(view.means.shape[0], dtype=np.int64)]
    comp_cols, bank_of_col = [], []
    starts = [0]
    for b, mem in enumerate(members):
        cols = np.repeat(mem, alloc.counts[mem])
        comp_cols.append(cols)
        bank_of_col.append(np.full(cols.size, b, dtype=np.int64))
        starts.append(starts[-1] + cols.size)
    comp = np.concatenate(comp_cols) if comp_cols else np.zeros(0, np.int64)
    return BankLayout(members, comp, np.concatenate(bank_of_col), np.asarray(starts, dtype=np.int64))


def program_means(
    view: MapView, card, config: CimConfig, mapping: DacMapping, layout: BankLayout, rng: np.random.Generator
) -> tuple[np.ndarray, ProgramResult, np.ndarray]:
    """Step 5: each column's mean as a peak voltage in its bank's tile, pair shifts ``D``, ISPP.

    Returns the quantized shifts ``D_q``, the ISPP run and the residual peak error (C, 3)
    (V) of the quantized shifts in the card's coupled model (``programmed_mu(D_q) -
    target``: the solve's residual plus the mean-bit quantization); refuses shifts beyond
    the programmable range and transistors that do not verify.
    """
    n_banks = len(layout.members)
    tile_lo = np.stack([mapping.tile_lo_m(b) for b in range(n_banks)]) if n_banks else np.zeros((0, 3))
    peak_V = mapping.v_lo_V + mapping.scale_V_per_m * (
        view.means[layout.component_of_column] - tile_lo[layout.bank_of_column]
    )
    D, _ = card.programming_for(peak_V)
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
    prog = ispp_program(pair_targets(D_q), config.programming, rng)
    if not prog.all_converged:
        raise CimError(
            f"{int((~prog.converged).sum())} of {prog.converged.size} transistors did not "
            f"verify within {config.programming.verify_tol_V} V after "
            f"{config.programming.max_pulses} pulses (largest error "
            f"{prog.max_abs_error_V:.4g} V); raise programming.max_pulses or the step",
            field="programming.max_pulses",
        )
    return D_q, prog, card.programmed_mu(D_q) - peak_V


def vary_columns(
    card,
    D_q: np.ndarray,
    prog: ProgramResult,
    sigma_vth_V: float | None,
    rng: np.random.Generator,
    column_model: str = "device",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 6: programmed peaks ``mu_V`` (C, 3) and ``I0`` (C,) moved by programming errors and variability.

    The quantized pair shifts ``D_q`` give each column's centre and peak current through
    the card's coupled quadratic model (``programmed_mu``, ``ln_ipeak_shift``); the
    per-transistor ISPP errors and variability offsets then move them through the 3-D
    peak's sensitivities (``dpeak_dvth``, ``dlnIpeak_dvth``).  Under ``column_model = "map"``
    (the map's own components) the nominal peak current does not follow ``D``.  ``sigma_vth_V = None``
    samples no variability (zero offsets).  Returns ``mu_V, i0_A, dvth_variability_V (C, 6)``.
    """
    C = D_q.shape[0]
    if sigma_vth_V is not None:
        dvar = sample_vth_offsets(C, sigma_vth_V, rng)
        eps = prog.error_V + dvar
    else:
        dvar = np.zeros((C, 6))
        eps = prog.error_V
    mu_nom = card.programmed_mu(D_q)
    ln_i0_nom = math.log(float(card.column_i0_A))
    if column_model == "device":
        ln_i0_nom = ln_i0_nom + card.ln_ipeak_shift(D_q)
    mu_V, ln_i0 = perturb_columns(mu_nom, ln_i0_nom, eps, card.dpeak_dvth, card.dlnIpeak_dvth)
    return mu_V, np.exp(ln_i0), dvar


def tia_readout(config: CimConfig, mapping: DacMapping, columns: Columns, means_m: np.ndarray) -> Readout:
    """Step 7: the TIA and log-ADC readout.

    A given feedback resistance (``tia.gain_ohm``), or full scale at ``tia.headroom`` times
    the largest summed current found at the component means (where the mixture peaks).
    """
    if config.tia.gain_ohm is not None:
        return Readout.of(config.adc, config.tia.gain_ohm)
    # the summed currents do not depend on the TIA: evaluate behind a unit gain
    at_means = evaluate_direct(np.ascontiguousarray(means_m[None]), mapping, columns, Readout.of(config.adc, 1.0))
    peak = float(at_means.currents_A.max())
    return Readout.of(config.adc, config.adc.v_range_V / (config.tia.headroom * peak))


def _residual_summary(residual_V: np.ndarray) -> dict:
    """RMS and largest residual peak error (mV) per input and overall, JSON-ready."""
    r = 1e3 * np.asarray(residual_V, dtype=np.float64).reshape(-1, 3)
    if r.size == 0:
        return {"rms_mV": 0.0, "max_mV": 0.0, "rms_mV_xyz": [0.0] * 3, "max_mV_xyz": [0.0] * 3}
    return {
        "rms_mV": float(np.sqrt(np.mean(r * r))),
        "max_mV": float(np.abs(r).max()),
        "rms_mV_xyz": np.sqrt(np.mean(r * r, axis=0)).tolist(),
        "max_mV_xyz": np.abs(r).max(axis=0).tolist(),
    }


# ----------------------------------------------------------------------------- the builder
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
        Seeds the ISPP pulse spread, the V_TH variability and, with ``noise.enabled``, the
        read noise of the evaluations (independent streams).
    width_mode : str, optional
        Overrides ``config.width_mode``.
    variability : bool
        ``False`` skips sampling device variability altogether (``sigma(V_TH) = 0`` gives
        the identical array).

    Returns
    -------
    ProgrammedArray
    """
    if not isinstance(config, CimConfig):
        config = load_preset("fgcim45" if config is None else config)
    if card is None:
        card = load_card(config.device_card)
    mode = width_mode or config.width_mode
    view = map_view(hmgm)
    mapping, sigma_V, alpha_V = map_onto_dacs(view, card, config, mode)
    alloc, ln_A = column_budget(view, config)
    layout = bank_layout(view, mapping, alloc, config)
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    ss_prog, ss_var, ss_noise = ss.spawn(3)  # the first two streams as before the noise had one
    D_q, prog, residual_V = program_means(view, card, config, mapping, layout, np.random.default_rng(ss_prog))
    sigma_vth = config.variability.sigma_vth_V if variability else None
    # the card's column model in device width mode; the paper's mode (widths in metres) keeps
    # the map's components, whose widths are not the device's either
    device_columns = config.column_model == "device" and mode == "device"
    mu_V, i0_A, dvar = vary_columns(
        card, D_q, prog, sigma_vth, np.random.default_rng(ss_var), column_model="device" if device_columns else "map"
    )
    comp = layout.component_of_column
    hi = {}
    if device_columns:  # the columns the device has: the card's per-input widths below and above the peak
        sigma_V = np.broadcast_to(card.column_sigma_V[:, 0], sigma_V.shape)
        alpha_V = np.broadcast_to(card.column_alpha_V[:, 0], alpha_V.shape)
        hi = {
            "sigma_hi_V": np.ascontiguousarray(np.broadcast_to(card.column_sigma_V[:, 1], (len(comp), 3))),
            "alpha_hi_V": np.ascontiguousarray(np.broadcast_to(card.column_alpha_V[:, 1], (len(comp), 3))),
        }
    i_ref = float(card.column_i0_A if device_columns else card.i0_A)
    grids = device_columns and card.column_table is not None
    if grids:  # the card's 3-D column table, translated with each column's peak
        offset, ln_shift = table_offsets(card, D_q, mu_V, i0_A)
        grid, base, inv_step = grid_columns(
            card.column_table, D_q, offset, ln_shift, mapping.v_lo_V, mapping.v_hi_V, i_ref
        )
        hi.update(
            grid=grid,
            grid_base_V=base,
            grid_inv_step=inv_step,
            grid_shift_V=D_q,
            grid_offset_V=offset,
            grid_ln_shift=ln_shift,
        )
    columns = Columns(
        mu_V=np.ascontiguousarray(mu_V),
        sigma_V=np.ascontiguousarray(sigma_V[comp]),
        alpha_V=np.ascontiguousarray(alpha_V[comp]),
        **hi,
        i0_A=np.ascontiguousarray(i0_A * (i_ref / float(card.column_i0_A))),
        bank_start=layout.bank_start,
        i_ref_A=i_ref,
        # the grids hold the measured floor; a format 3 card's separable fit has its own; the map's columns none
        leak_A=np.full(len(comp), float(card.leak_A) if device_columns and not grids else 0.0),
    )
    readout = tia_readout(config, mapping, columns, view.means)
    bounds = (
        truncation_bound(alloc.realized_weights, layout.members, view.sigma, view.alpha, config.banking.overlap_m)
        if config.banking.enabled
        else np.zeros(1)
    )
    info = {
        "allocation": alloc.summary(),
        "programming": prog.summary(),
        "peak_residual": _residual_summary(residual_V),
        "physically_consistent": mode == "device",
        "map_width_mode": view.width_mode,
        "sigma_vth_V": config.variability.sigma_vth_V if variability else 0.0,
        "truncation_bound_max": float(bounds.max()),
        "i0_A": i_ref,
        "column_model": "device" if device_columns else "map",
        "leak_A": float(columns.leak_A[0]) if len(comp) else 0.0,
        "column_budget": alloc.budget,
    }
    return ProgrammedArray(
        config=config,
        card=card,
        mapping=mapping,
        width_mode=mode,
        allocation=alloc,
        members=layout.members,
        component_of_column=comp,
        columns=columns,
        program=prog,
        dvth_variability_V=dvar,
        readout=readout,
        ln_density_offset=-math.log(i_ref * alloc.budget) + ln_A,
        lookup=LookupTables(mapping, columns, readout, config.adc.bits, config.lut.max_MiB),
        info=info,
        peak_residual_V=residual_V,
        noise_rng=np.random.default_rng(ss_noise) if config.noise.enabled else None,
    )
