"""Characterize one inverter design point with ngspice and turn it into a :class:`DeviceCard`.

The default design point is the one the shipped cards are made at:
- FreePDK45 ``NMOS_VTG``/``PMOS_VTG``, W = 90 nm (the PDK's minimum width), L = 50 nm
  (drawn gate length of the 45 nm node), 27 C;
- VDD = 1.0 V, the nominal supply of the PTM-45 cards FreePDK45's models derive from.
  The paper's Fig. 12a steps the inputs to 0.525 V, which would be VDD/2 of 1.05 V; 1 V
  is within 5 % of that and is where the DESIGN measurements were made;
- c_load = 10 fF on the output node: a column's output wire (about 50 um of lower metal
  at ~0.2 fF/um) with the six drain and source junctions on it.  The paper's ~11 ns
  settling is not used to choose it; the card reports what this load gives, and the
  settling time for 1-30 fF in ``curves["settle_vs_load"]`` (:data:`SETTLE_LOADS_F`),
  which :meth:`DeviceCard.settle_ns_at` interpolates for other array loads.
"""

from __future__ import annotations

import datetime as _dt
import sys
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from cimloc.device import analyses as an
from cimloc.device.card import DeviceCard
from cimloc.device.column_fit import fit_column_model, fit_peak_poly
from cimloc.device.column_table import TABLE_ANALYSIS, TABLE_STEP_V, measure_column_table, sample_errors, table_nodes
from cimloc.device.columns import column_peaks
from cimloc.device.fit import (
    compact_rms_log10,
    fit_compact,
    fit_gaussian_like,
    fit_hmg,
    rms_log10_error,
    tail_slopes,
)
from cimloc.device.model import peak_voltage
from cimloc.device.pdk import model_library_path
from cimloc.device.spice import INPUTS, InverterSpec, ngspice_version
from cimloc.progress import progress

__all__ = ["characterize", "add_column_table", "DEFAULT_SPEC", "MC_SIGMAS_V"]

DEFAULT_SPEC = InverterSpec(vdd_V=1.0, w_m=90e-9, l_m=50e-9, corner="nom", c_load_F=10e-15)
#: sigma(V_TH) values of the Monte Carlo summary in the card (V), the paper's Fig. 11 range.
MC_SIGMAS_V = (0.01, 0.03, 0.05)
#: Loads of the settling-time sweep (F): dense enough around 10-20 fF (where the paper's
#: ~11 ns of Fig. 12a falls) for log-log interpolation (its error: docs/measurements.md).
SETTLE_LOADS_F = (1e-15, 3e-15, 5e-15, 10e-15, 15e-15, 20e-15, 30e-15)
#: Pair shifts of the programmed-column grid (V, per axis): the 3-D peak is measured on
#: their 3 x 3 x 3 product (27 columns), enough for the quadratic ``peak_poly``; +-0.4 V
#: puts the peaks from ~0.05 to ~0.92 V (the polynomial extrapolates a little beyond).
PEAK_GRID_D_V = (-0.4, 0.0, 0.4)
#: Central-difference step of the 3-D peak's per-transistor sensitivities (V): it moves the
#: peak by ~25 mV, far above the ~1 mV to which the peak search resolves it (the peak is
#: linear in each shift to ~1 % over it, ``peak_poly``).
PEAK_SENS_STEP_V = 0.05
#: Programmed columns and input points per column that the column model is fitted to: pair
#: shifts uniform over the peak grid's +-0.4 V, inputs uniform over the range a DAC between
#: the rails drives, ``[0, VDD]^3`` (the range the array's inputs take).
COLUMN_FIT_COLUMNS = 24
COLUMN_FIT_POINTS = 100


def peak_data(spec: InverterSpec, d_grid_V=PEAK_GRID_D_V, h_V: float = PEAK_SENS_STEP_V) -> dict:
    """The programmed columns' 3-D peaks in ngspice: the D grid, ``peak_poly``, ``dpeak_dD`` and sensitivities.

    Returns a dict with ``peak0_V``, ``i_peak0_A``, ``dpeak_dD`` (3, 3, the polynomial's
    Jacobian at 0), ``dpeak_dvth`` (3, 6), ``dlnIpeak_dvth`` (6,) (central differences of
    single-transistor ``delvto`` steps of ``h_V``), ``peak_poly`` and the raw ``grid``.
    """
    lin = np.asarray(d_grid_V, dtype=float)
    D = np.stack([x.ravel() for x in np.meshgrid(lin, lin, lin, indexing="ij")], axis=1)
    rows = [np.zeros(6)]
    for t in range(6):
        for sgn in (+1.0, -1.0):
            r = np.zeros(6)
            r[t] = sgn * h_V
            rows.append(r)
    sens_rows = np.array(rows)
    delvtos = np.vstack([sens_rows, np.concatenate([D, D], axis=1)])
    centre = np.full(3, spec.vdd_V / 2)
    guess = np.vstack([np.tile(centre, (len(sens_rows), 1)), centre + 1.09 * D])
    pk, ip = column_peaks(spec, delvtos, guess)
    pk0, ip0 = pk[0], ip[0]
    lnI = np.log(ip)
    dpk = np.empty((3, 6))
    dln = np.empty(6)
    for t in range(6):
        p, m = 1 + 2 * t, 2 + 2 * t
        dpk[:, t] = (pk[p] - pk[m]) / (2 * h_V)
        dln[t] = (lnI[p] - lnI[m]) / (2 * h_V)
    n_s = len(sens_rows)
    D_all = np.vstack([np.zeros((1, 3)), D])
    poly = fit_peak_poly(D_all, np.vstack([pk0[None], pk[n_s:]]), np.concatenate([[lnI[0]], lnI[n_s:]]))
    poly["d_max_V"] = float(np.abs(lin).max())
    coef = np.asarray(poly["peak_coef"])
    return {
        "peak0_V": pk0,
        "i_peak0_A": float(ip0),
        "dpeak_dD": coef[:, 1:4].copy(),
        "dpeak_dvth": dpk,
        "dlnIpeak_dvth": dln,
        "peak_poly": poly,
        "grid": {"d_V": _round(D), "peak_V": _round(pk[n_s:]), "i_peak_A": _round(ip[n_s:])},
    }


def column_samples(
    spec: InverterSpec, peak_poly: dict, n_columns: int = COLUMN_FIT_COLUMNS, points: int = COLUMN_FIT_POINTS, seed=0
) -> dict:
    """Programmed columns' currents in ngspice at input points uniform over ``[0, VDD]^3``.

    Pair shifts ``D`` uniform over ``+-peak_poly["d_max_V"]`` (``delvto = +D`` on both
    transistors of an input, :mod:`cimloc.device.spice`); each column's 3-D peak and peak
    current shift from ``peak_poly``.  Returns JSON-ready ``d_V (n, 3)``, ``v_V (n, P, 3)``,
    ``i_A (n, P)``, ``peak_V (n, 3)``, ``ln_ipeak_shift (n,)``.
    """
    from cimloc.device.column_fit import peak_poly_features
    from cimloc.device.columns import column_currents

    ss_d, ss_v = np.random.SeedSequence(seed).spawn(2)
    dmax = float(peak_poly["d_max_V"])
    D = np.random.default_rng(ss_d).uniform(-dmax, dmax, (int(n_columns), 3))
    v = np.random.default_rng(ss_v).uniform(0.0, spec.vdd_V, (int(n_columns), int(points), 3))
    i = column_currents(spec, np.concatenate([D, D], axis=1), v)
    F = peak_poly_features(D)
    ln_shift = (F - peak_poly_features(np.zeros(3))) @ np.asarray(peak_poly["ln_ipeak_coef"])
    return {
        "d_V": _round(D),
        "v_V": _round(v),
        "i_A": _round(i),
        "peak_V": _round(F @ np.asarray(peak_poly["peak_coef"]).T),
        "ln_ipeak_shift": _round(ln_shift),
        "seed": int(seed),
    }


def _round(a, digits: int = 7):
    """Nested lists of ``a`` rounded to ``digits`` significant digits (keeps the JSON small)."""
    arr = np.asarray(a, dtype=float)
    out = np.vectorize(lambda x: float(f"{x:.{digits}g}"))(arr) if arr.size else arr
    return np.asarray(out).tolist()


def characterize(
    spec: InverterSpec = DEFAULT_SPEC,
    *,
    mc_trials: int = 30,
    mc_sigmas_V: Sequence[float] = MC_SIGMAS_V,
    seed: int = 20240611,
    grid3d_step_V: float = 0.1,
    grid2d_step_V: float = 0.025,
    table_step_V: float = TABLE_STEP_V,
    settle_loads_F: Sequence[float] = SETTLE_LOADS_F,
    command: str | None = None,
    show_progress: bool = True,
) -> DeviceCard:
    """Run every analysis on ``spec`` and fit the results into a :class:`DeviceCard`.

    Parameters
    ----------
    spec : InverterSpec
        Design point (its ``delvto`` should be zero: the card describes the unprogrammed
        inverter).
    mc_trials : int
        Monte Carlo trials per sigma(V_TH); 0 skips the Monte Carlo summary.
    mc_sigmas_V : sequence of float
        sigma(V_TH) values (V).
    seed : int
        Seed of the Monte Carlo offsets.
    grid3d_step_V, grid2d_step_V : float
        Steps of the 3-D grid (eq. 11 fit) and of the 2-D sweep (Fig. 3d-e) (V).
    table_step_V : float
        Grid step of the column table (V); 0.1 V samples every other node of the shipped cards' grid.
    settle_loads_F : sequence of float
        Extra loads for the settling-time sweep (F); empty skips it.
    command : str, optional
        Command line recorded in ``meta``.
    show_progress : bool
        Show a progress bar over the steps.

    Returns
    -------
    DeviceCard
    """
    steps = [
        "1-D sweeps",
        "programming",
        "2-D sweep",
        "3-D grid",
        "transient",
        "sensitivities",
        "3-D peaks",
        "programmed columns",
        "column table",
        "Monte Carlo",
        "fits",
    ]
    bar = progress(
        total=len(steps), desc=f"characterize {spec.pdk} {spec.corner}", disable=None if show_progress else True
    )

    def step(name):
        bar.set_postfix_str(name)

    step(steps[0])
    sweeps = [an.dc_sweep_1d(spec, a) for a in INPUTS]
    bar.update()
    step(steps[1])
    prog = an.programming_sweep(spec, d_V=np.linspace(-0.1, 0.1, 11))
    bar.update()
    step(steps[2])
    s2 = an.dc_sweep_2d(spec, step_V=grid2d_step_V)
    bar.update()
    step(steps[3])
    g3 = an.dc_grid_3d(spec, step_V=grid3d_step_V)
    bar.update()
    step(steps[4])
    tr = an.transient_step(spec)
    loads = sorted(set(float(c) for c in settle_loads_F) | {spec.c_load_F})
    settle = [
        tr.settle_ns if c == spec.c_load_F else an.transient_step(replace(spec, c_load_F=c)).settle_ns for c in loads
    ]
    bar.update()
    step(steps[5])
    sens = an.vth_sensitivities(spec)
    bar.update()
    step(steps[6])
    peaks = peak_data(spec)
    bar.update()
    step(steps[7])
    csamples = column_samples(spec, peaks["peak_poly"], seed=seed)
    bar.update()
    step(steps[8])
    table = measure_column_table(spec, step_V=table_step_V, n=table_nodes(table_step_V))
    bar.update()
    step(steps[9])
    mc_rows = []
    for k, sig in enumerate(mc_sigmas_V if mc_trials else ()):
        mc = an.monte_carlo_vth(sig, mc_trials, seed=seed + k, spec=spec)
        mc_rows.append(mc)
    bar.update()
    step(steps[10])
    fit1 = {a: fit_gaussian_like(s.v_V, s.i_A) for a, s in zip(INPUTS, sweeps)}
    tails = tail_slopes(sweeps[0].v_V, sweeps[0].i_A, temp_C=spec.temp_C)
    h3 = fit_hmg(g3.points(), g3.i_A.ravel(), p0=fit1["X"])
    h2 = fit_hmg(s2.points(), s2.i_A.ravel(), p0=h3)
    compact = fit_compact(sweeps[0].v_V, sweeps[0].i_A, spec.vdd_V, spec.temp_C)
    col = fit_column_model(g3, peaks["peak0_V"], csamples)
    bar.update()
    bar.close()

    fits = {f"eq10_1d_{a}": f.to_dict() for a, f in fit1.items()}
    fits["eq11_3d"] = h3.to_dict()
    fits["eq11_2d"] = h2.to_dict()
    fits["eq11_3d_on_2d_rms_log10"] = rms_log10_error(h3.log_current(s2.points()), s2.i_A.ravel())
    fits["eq11_3d_on_1d_X_rms_log10"] = rms_log10_error(h3.log_current(_line_points(sweeps[0])), sweeps[0].i_A)
    fits["compact"] = {
        **compact.to_dict(),
        "rms_log10": compact_rms_log10(sweeps[0].v_V, sweeps[0].i_A, compact),
        "peak_V": float(peak_voltage(compact.vdd_V, compact.vth_n_V, compact.vth_p_V)),
        "dmu_dD": 1.0,
    }
    fits["tails_X"] = tails.to_dict()
    fits["peaks_1d"] = {a: {"mu_V": s.peak[0], "i_peak_A": s.peak[1]} for a, s in zip(INPUTS, sweeps)}
    fits["column"] = col.to_dict()
    fits["column_on_2d_rms_log10"] = rms_log10_error(col.log_current(s2.points()), s2.i_A.ravel())
    fits["floor_1d"] = {
        a: {"i_min_A": float(s.i_A.min()), "rel_to_peak": float(s.i_A.min() / s.i_A.max())}
        for a, s in zip(INPUTS, sweeps)
    }

    curves = {
        "dc_1d": {
            "v_V": _round(sweeps[0].v_V),
            **{f"i_{a}_A": _round(s.i_A) for a, s in zip(INPUTS, sweeps)},
            "fixed_V": spec.vdd_V / 2,
        },
        "programming": {
            "input": "X",
            "d_V": _round(prog.d_V),
            "mu_V": _round(prog.mu_V),
            "i_peak_A": _round(prog.i_peak_A),
            "v_V": _round(prog.v_V),
            "curve_d_V": _round(prog.d_V[:: len(prog.d_V) // 4 or 1]),
            "curves_A": _round(prog.i_A[:: len(prog.d_V) // 4 or 1]),
        },
        "dc_2d": {"vx_V": _round(s2.vx_V), "vy_V": _round(s2.vy_V), "vz_V": s2.vz_V, "i_A": _round(s2.i_A)},
        "grid_3d": {"v_V": _round(g3.v_V), "i_A": _round(g3.i_A)},
        "transient": _transient_curve(tr),
        "settle_vs_load": {"c_load_F": loads, "settle_ns": [float(x) for x in settle]},
        "monte_carlo": _mc_summary(mc_rows, sens),
        "programming_3d": peaks["grid"],
        "column_samples": csamples,
    }
    meta = {
        "ngspice": ngspice_version(),
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command": command or " ".join(sys.argv),
        "model_file": str(model_library_path(spec.pdk, spec.model_file).name),
        "models": ["NMOS_VTG", "PMOS_VTG"],
        "current": "supply current from VDD into the stack (A)",
        "settle": {
            "step_V": [tr.v_from_V, tr.v_to_V],
            "rise_s": tr.rise_s,
            "tol": tr.tol,
            "reference": "DC operating point at the final inputs",
        },
        "fit_region": "samples with I >= 1e-3 of the peak (eq. 10/11 fits); the column model: every sample of "
        "the 3-D grid and of curves.column_samples (inputs over [0, VDD]); errors are RMS of log10 I",
        "sensitivity_step_V": sens.h_V,
        "peak_sensitivity_step_V": PEAK_SENS_STEP_V,
        "peak": "3-D peak: quadratic fit of ln I over 7^3-sample cubes of +-80 then +-30 mV around it",
        "seed": seed,
    }
    card = DeviceCard(
        pdk=spec.pdk,
        corner=spec.corner,
        vdd_V=spec.vdd_V,
        w_m=spec.w_m,
        l_m=spec.l_m,
        c_load_F=spec.c_load_F,
        temp_C=spec.temp_C,
        i0_A=h3.i0_A,
        mu0_V=float(np.mean(h3.mu_V)),
        mu0_xyz_V=np.asarray(h3.mu_V, dtype=float),
        sigma_V=h3.sigma_V,
        alpha_V=h3.alpha_V,
        dmu_dD=prog.dmu_dD,
        dmu_dvth=sens.dmu_dvth,
        dlnI0_dvth=sens.dlnI0_dvth,
        settle_ns=tr.settle_ns,
        fit_rms_log10=h3.rms_log10,
        fits=fits,
        curves=curves,
        meta=meta,
        column_i0_A=col.i0_A,
        column_mu0_V=col.mu_V,
        column_sigma_V=col.sigma_V,
        column_alpha_V=col.alpha_V,
        leak_A=col.leak_A,
        column_fit_rms_log10=col.rms_log10,
        peak0_V=peaks["peak0_V"],
        i_peak0_A=peaks["i_peak0_A"],
        dpeak_dD=peaks["dpeak_dD"],
        dpeak_dvth=peaks["dpeak_dvth"],
        dlnIpeak_dvth=peaks["dlnIpeak_dvth"],
        peak_poly=peaks["peak_poly"],
    )
    return add_column_table(card, table)


def add_column_table(card: DeviceCard, table=None, workers: int | None = None) -> DeviceCard:
    """``card`` with the column table of its design point (format 4), the table step of :func:`characterize`.

    ``table`` (default: :func:`measure_column_table` in ngspice, ``workers`` runs at a time), its errors on
    the card's ``curves.column_samples`` in ``fits.column_table``, its analysis in ``meta.column_table``;
    also for a card an earlier characterize made without the step (format 3), whose other fields stay.
    """
    keys = ("pdk", "corner", "vdd_V", "w_m", "l_m", "c_load_F", "temp_C")
    if table is None:
        table = measure_column_table(replace(DEFAULT_SPEC, **{k: getattr(card, k) for k in keys}), workers=workers)
    fits = {**card.fits, "column_table": sample_errors(table, card.curves["column_samples"])}
    return replace(card, column_table=table, fits=fits, meta={**card.meta, "column_table": TABLE_ANALYSIS})


def _line_points(s: an.Sweep1D) -> np.ndarray:
    pts = np.tile(np.asarray(s.fixed_V, dtype=float), (len(s.v_V), 1))
    pts[:, INPUTS.index(s.input)] = s.v_V
    return pts


def _transient_curve(tr: an.TransientStep, dt_s: float = 0.1e-9) -> dict:
    t = np.arange(0.0, tr.t_s[-1] + 0.5 * dt_s, dt_s)
    return {
        "t_ns": _round(t * 1e9),
        "i_A": _round(np.interp(t, tr.t_s, tr.i_A)),
        "vout_V": _round(np.interp(t, tr.t_s, tr.vout_V)),
        "i_final_A": tr.i_final_A,
        "t_step_ns": tr.t_step_s * 1e9,
        "settle_ns": tr.settle_ns,
    }


def _mc_summary(rows: list[an.MonteCarloVth], sens: an.VthSensitivity) -> dict:
    if not rows:
        return {}
    sig = np.array([r.sigma_vth_V for r in rows])
    lin_mu = np.sqrt((sens.dmu_dvth**2).sum(axis=1))
    lin_ln = float(np.sqrt((sens.dlnI0_dvth**2).sum()))
    return {
        "sigma_vth_V": sig.tolist(),
        "n_trials": int(len(rows[0].mu_V)),
        "std_mu_V": _round([r.std_mu_V for r in rows]),
        "std_ln_ipeak": _round([r.std_ln_ipeak for r in rows]),
        "std_mu_linear_V": _round(sig[:, None] * lin_mu[None, :]),
        "std_ln_ipeak_linear": _round(sig * lin_ln),
    }
