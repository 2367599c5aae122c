"""ngspice analyses of the three-input inverter: the data behind Fig. 3(b)-(e) and Fig. 12(a).

Each analysis is one function that builds a :class:`~cimloc.device.spice.SpiceDeck`
(many sweeps in one ngspice process), runs it and returns a small frozen dataclass of
arrays and metadata.  The current is always the supply current (A), positive from VDD
into the stack: the current a column injects into the I_LL line of Fig. 5.

All functions take the design point as ``spec`` (default :class:`InverterSpec()`:
FreePDK45 NOM, VDD = 1 V, W = 90 nm, L = 50 nm).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cimloc.device.errors import DeviceInputError, SpiceError
from cimloc.device.spice import INPUTS, TRANSISTORS, InverterSpec, SpiceDeck, spice_number

__all__ = [
    "Sweep1D",
    "ProgrammingSweep",
    "Sweep2D",
    "Grid3D",
    "TransientStep",
    "VthSensitivity",
    "MonteCarloVth",
    "dc_sweep_1d",
    "programming_sweep",
    "dc_sweep_2d",
    "dc_grid_3d",
    "transient_step",
    "settling_time",
    "vth_sensitivities",
    "monte_carlo_vth",
    "peak_of",
    "peaks_of_inputs",
]


def _spec(spec: InverterSpec | None) -> InverterSpec:
    return InverterSpec() if spec is None else spec


def _input_index(inp: str) -> int:
    s = str(inp).upper()
    if s not in INPUTS:
        raise DeviceInputError(f"unknown input {inp!r}; expected one of X, Y, Z", field="input")
    return INPUTS.index(s)


def _meta(spec: InverterSpec, **extra) -> dict:
    return {
        "pdk": spec.pdk,
        "corner": spec.corner,
        "vdd_V": spec.vdd_V,
        "w_m": spec.w_m,
        "l_m": spec.l_m,
        "c_load_F": spec.c_load_F,
        "temp_C": spec.temp_C,
        "delvto_V": list(spec.delvto),
        **extra,
    }


def peak_of(v_V: np.ndarray, i_A: np.ndarray) -> tuple[float, float]:
    """Peak position (V) and peak current (A) of a sampled curve.

    The maximum sample is refined by a parabola through ``ln I`` at it and its two
    neighbours (``ln I`` is quadratic near the peak, eq. 10), so the result is far finer
    than the sweep step.

    Raises
    ------
    SpiceError
        When the maximum lies on the first or last sample (the sweep missed the peak).
    """
    v = np.asarray(v_V, dtype=float)
    lnI = np.log(np.maximum(np.asarray(i_A, dtype=float), 1e-300))
    k = int(np.argmax(lnI))
    if k == 0 or k == len(v) - 1:
        raise SpiceError(
            f"current peaks at the sweep's edge (V = {v[k]:.4g} V, sweep {v[0]:.4g}..{v[-1]:.4g} V); widen the sweep"
        )
    a, b, c = lnI[k - 1], lnI[k], lnI[k + 1]
    curv = a - 2 * b + c
    h = 0.5 * (v[k + 1] - v[k - 1])
    if curv >= 0:
        return float(v[k]), float(np.exp(b))
    off = 0.5 * (a - c) / curv
    return float(v[k] + off * h), float(np.exp(b - 0.125 * (a - c) ** 2 / curv))


@dataclass(frozen=True)
class Sweep1D:
    """A DC sweep of one input with the other two fixed (Fig. 3b).

    Attributes
    ----------
    input : str
        Swept input, ``"X"``, ``"Y"`` or ``"Z"``.
    v_V : numpy.ndarray, shape (n,)
        Swept gate voltage (V).
    i_A : numpy.ndarray, shape (n,)
        Supply current (A).
    fixed_V : numpy.ndarray, shape (3,)
        DC values of the three inputs (the swept one's entry is unused).
    meta : dict
        Design point and sweep settings.
    """

    input: str
    v_V: np.ndarray
    i_A: np.ndarray
    fixed_V: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def log10_i(self) -> np.ndarray:
        """``log10`` of the current (A), the log-scale curve of Fig. 3b."""
        return np.log10(self.i_A)

    @property
    def peak(self) -> tuple[float, float]:
        """(peak position in V, peak current in A), see :func:`peak_of`."""
        return peak_of(self.v_V, self.i_A)


def _grid(start_V: float, stop_V: float, step_V: float) -> np.ndarray:
    if not step_V > 0 or not stop_V > start_V:
        raise DeviceInputError(f"need start < stop and step > 0, got {start_V}, {stop_V}, {step_V}", field="step_V")
    n = int(round((stop_V - start_V) / step_V)) + 1
    return start_V + step_V * np.arange(n)


def _table_1d(table: np.ndarray, expect: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    if table.shape[0] != expect:
        raise SpiceError(f"{what}: ngspice returned {table.shape[0]} points, expected {expect}")
    return table[:, 0], table[:, 1]


def dc_sweep_1d(
    spec: InverterSpec | None = None,
    inp: str = "X",
    start_V: float = 0.0,
    stop_V: float | None = None,
    step_V: float = 0.005,
    fixed_V: Sequence[float] | None = None,
    timeout_s: float = 60.0,
) -> Sweep1D:
    """DC sweep of input ``inp`` with the other inputs fixed (Fig. 3b).

    Parameters
    ----------
    spec : InverterSpec, optional
        Design point.
    inp : {"X", "Y", "Z"}
        Swept input.
    start_V, stop_V, step_V : float
        Sweep range and step (V); ``stop_V`` defaults to VDD.
    fixed_V : sequence of 3 float, optional
        DC values of the inputs (V); default VDD/2 for all.
    timeout_s : float
        ngspice wall-clock limit (s).
    """
    spec = _spec(spec)
    inp = INPUTS[_input_index(inp)]
    stop_V = spec.vdd_V if stop_V is None else float(stop_V)
    fixed = np.full(3, spec.vdd_V / 2) if fixed_V is None else np.asarray(fixed_V, dtype=float)
    grid = _grid(start_V, stop_V, step_V)
    deck = SpiceDeck(spec)
    deck.set_inputs(fixed)
    name = deck.dc(inp, start_V, stop_V, step_V)
    v, i = _table_1d(deck.run(timeout_s)[name], len(grid), f"sweep of V_{inp}")
    return Sweep1D(inp, v, i, fixed, _meta(spec, step_V=step_V))


@dataclass(frozen=True)
class ProgrammingSweep:
    """Peak position versus programmed threshold shift D (Fig. 3c).

    Input ``input`` is programmed by D (V_TH,n + D, V_TH,p - D on its two transistors) and
    swept with the others at VDD/2.

    Attributes
    ----------
    d_V : numpy.ndarray, shape (m,)
        Programmed shifts D (V).
    mu_V : numpy.ndarray, shape (m,)
        Peak position of each curve (V).
    i_peak_A : numpy.ndarray, shape (m,)
        Peak current of each curve (A).
    v_V : numpy.ndarray, shape (n,)
        Sweep voltages (V).
    i_A : numpy.ndarray, shape (m, n)
        The swept curves (A).
    dmu_dD : float
        Least-squares slope of mu(D) (V/V).
    """

    input: str
    d_V: np.ndarray
    mu_V: np.ndarray
    i_peak_A: np.ndarray
    v_V: np.ndarray
    i_A: np.ndarray
    dmu_dD: float
    meta: dict = field(default_factory=dict)


def programming_sweep(
    spec: InverterSpec | None = None,
    d_V: Sequence[float] | None = None,
    inp: str = "X",
    step_V: float = 0.005,
    timeout_s: float = 120.0,
) -> ProgrammingSweep:
    """mu(D) for D in [-0.1, 0.1] V applied as V_TH,n + D, V_TH,p - D (Fig. 3c).

    Parameters
    ----------
    spec : InverterSpec, optional
        Design point (its own ``delvto`` is the D = 0 state).
    d_V : sequence of float, optional
        The shifts D (V); default 21 values from -0.1 to 0.1 V.
    inp : {"X", "Y", "Z"}
        Programmed and swept input.
    step_V : float
        Sweep step (V).
    """
    spec = _spec(spec)
    a = _input_index(inp)
    d = np.linspace(-0.1, 0.1, 21) if d_V is None else np.asarray(d_V, dtype=float)
    grid = _grid(0.0, spec.vdd_V, step_V)
    copies = []
    for dk in d:
        prog = np.zeros(3)
        prog[a] = dk
        copies.append(spec.programmed(prog))
    deck = SpiceDeck(spec, delvtos=np.array(copies))
    deck.set_inputs(np.full(3, spec.vdd_V / 2))
    name = deck.dc(INPUTS[a], 0.0, spec.vdd_V, step_V)
    table = deck.run(timeout_s)[name]
    if table.shape != (len(grid), len(d) + 1):
        raise SpiceError(
            f"programming sweep: ngspice returned a {table.shape} table, expected {(len(grid), len(d) + 1)}"
        )
    v, curves = table[:, 0], table[:, 1:].T
    peaks = np.array([peak_of(v, c) for c in curves])
    slope = float(np.polyfit(d, peaks[:, 0], 1)[0]) if len(d) > 1 else float("nan")
    return ProgrammingSweep(INPUTS[a], d, peaks[:, 0], peaks[:, 1], v, curves, slope, _meta(spec, step_V=step_V))


@dataclass(frozen=True)
class Sweep2D:
    """DC sweep of V_X and V_Y with V_Z fixed (Fig. 3d-e).

    Attributes
    ----------
    vx_V, vy_V : numpy.ndarray, shapes (nx,), (ny,)
        Gate voltages (V).
    i_A : numpy.ndarray, shape (ny, nx)
        Supply current (A); ``i_A[j, k]`` is at ``V_Y = vy_V[j]``, ``V_X = vx_V[k]``.
    vz_V : float
        Fixed V_Z (V).
    """

    vx_V: np.ndarray
    vy_V: np.ndarray
    i_A: np.ndarray
    vz_V: float
    meta: dict = field(default_factory=dict)

    def points(self) -> np.ndarray:
        """The sample points as an (ny * nx, 3) array of (V_X, V_Y, V_Z), rows as ``i_A.ravel()``."""
        vy, vx = np.meshgrid(self.vy_V, self.vx_V, indexing="ij")
        return np.stack([vx.ravel(), vy.ravel(), np.full(vx.size, self.vz_V)], axis=1)


def dc_sweep_2d(
    spec: InverterSpec | None = None, step_V: float = 0.02, vz_V: float | None = None, timeout_s: float = 120.0
) -> Sweep2D:
    """Nested DC sweep of V_X (inner) and V_Y (outer) over [0, VDD] (Fig. 3d-e).

    Parameters
    ----------
    spec : InverterSpec, optional
        Design point.
    step_V : float
        Grid step of both inputs (V).
    vz_V : float, optional
        Fixed V_Z (V), default VDD/2.
    """
    spec = _spec(spec)
    vz = spec.vdd_V / 2 if vz_V is None else float(vz_V)
    grid = _grid(0.0, spec.vdd_V, step_V)
    deck = SpiceDeck(spec)
    deck.set_inputs([spec.vdd_V / 2, spec.vdd_V / 2, vz])
    name = deck.dc("X", 0.0, spec.vdd_V, step_V, "Y", 0.0, spec.vdd_V, step_V)
    table = deck.run(timeout_s)[name]
    n = len(grid)
    if table.shape[0] != n * n:
        raise SpiceError(f"2-D sweep: ngspice returned {table.shape[0]} points, expected {n * n}")
    return Sweep2D(grid, grid.copy(), table[:, 1].reshape(n, n), vz, _meta(spec, step_V=step_V))


@dataclass(frozen=True)
class Grid3D:
    """Current on a full V_X x V_Y x V_Z grid (the 3-D data the HMG of eq. 11 is fitted to).

    Attributes
    ----------
    v_V : numpy.ndarray, shape (n,)
        Grid voltages, the same on every axis (V).
    i_A : numpy.ndarray, shape (n, n, n)
        Supply current (A), indexed ``[ix, iy, iz]``.
    """

    v_V: np.ndarray
    i_A: np.ndarray
    meta: dict = field(default_factory=dict)

    def points(self) -> np.ndarray:
        """(n**3, 3) array of (V_X, V_Y, V_Z), rows as ``i_A.ravel()``."""
        g = np.meshgrid(self.v_V, self.v_V, self.v_V, indexing="ij")
        return np.stack([x.ravel() for x in g], axis=1)


def dc_grid_3d(spec: InverterSpec | None = None, step_V: float = 0.05, timeout_s: float = 180.0) -> Grid3D:
    """The current on a cubic grid over [0, VDD]^3: one 2-D sweep per V_Z value, one ngspice run."""
    spec = _spec(spec)
    grid = _grid(0.0, spec.vdd_V, step_V)
    n = len(grid)
    deck = SpiceDeck(spec)
    names = []
    for vz in grid:
        deck.set_inputs([spec.vdd_V / 2, spec.vdd_V / 2, vz])
        names.append(deck.dc("X", 0.0, spec.vdd_V, step_V, "Y", 0.0, spec.vdd_V, step_V))
    tables = deck.run(timeout_s)
    cube = np.empty((n, n, n))
    for iz, name in enumerate(names):
        t = tables[name]
        if t.shape[0] != n * n:
            raise SpiceError(f"3-D grid: ngspice returned {t.shape[0]} points, expected {n * n}")
        cube[:, :, iz] = t[:, 1].reshape(n, n).T  # rows (iy, ix) -> [ix, iy]
    return Grid3D(grid, cube, _meta(spec, step_V=step_V))


def settling_time(t_s: np.ndarray, i_A: np.ndarray, i_final_A: float, t_start_s: float, tol: float = 0.01) -> float:
    """Time after ``t_start_s`` from which ``|I - I_final| <= tol |I_final|`` for good (s).

    The last crossing of the tolerance band is interpolated linearly between samples.

    Raises
    ------
    SpiceError
        When the current is still outside the band at the end of the record.
    """
    t = np.asarray(t_s, dtype=float)
    err = np.abs(np.asarray(i_A, dtype=float) - i_final_A) - tol * abs(i_final_A)
    outside = np.nonzero(err > 0)[0]
    if len(outside) == 0:
        return 0.0
    k = int(outside[-1])
    if k == len(t) - 1:
        raise SpiceError(
            f"current has not settled to within {tol:.1%} by the end of the transient "
            f"(t = {t[-1] * 1e9:.3g} ns, error {err[-1] + tol * abs(i_final_A):.3g} A); "
            "simulate longer"
        )
    frac = err[k] / (err[k] - err[k + 1])
    t_cross = t[k] + frac * (t[k + 1] - t[k])
    return float(max(t_cross - t_start_s, 0.0))


@dataclass(frozen=True)
class TransientStep:
    """The current's response to a step on all three inputs (Fig. 12a).

    Attributes
    ----------
    t_s, i_A, vout_V : numpy.ndarray, shape (n,)
        Time (s), supply current (A), output-node voltage (V).
    i_final_A : float
        DC current at the final input voltages (A), the settling target.
    settle_s : float
        Settling time to within ``tol`` of ``i_final_A``, from the step's start (s).
    t_step_s, v_from_V, v_to_V, rise_s, tol : float
        Step settings.
    """

    t_s: np.ndarray
    i_A: np.ndarray
    vout_V: np.ndarray
    i_final_A: float
    settle_s: float
    t_step_s: float
    v_from_V: float
    v_to_V: float
    rise_s: float
    tol: float
    meta: dict = field(default_factory=dict)

    @property
    def settle_ns(self) -> float:
        """Settling time in ns."""
        return self.settle_s * 1e9


def transient_step(
    spec: InverterSpec | None = None,
    v_from_V: float = 0.0,
    v_to_V: float | None = None,
    t_step_s: float = 1e-9,
    rise_s: float = 100e-12,
    t_stop_s: float = 60e-9,
    t_print_s: float = 20e-12,
    tol: float = 0.01,
    timeout_s: float = 120.0,
) -> TransientStep:
    """Step V_X = V_Y = V_Z from ``v_from_V`` to ``v_to_V`` and measure the current's settling (Fig. 12a).

    The load is the spec's ``c_load_F`` on the output node.  The settling target is the DC
    operating point at the final inputs, computed in the same ngspice run.

    Parameters
    ----------
    spec : InverterSpec, optional
        Design point (with its load capacitance).
    v_from_V, v_to_V : float
        Input voltages before and after the step (V); ``v_to_V`` defaults to VDD/2 (the
        paper's step goes to 0.525 V, VDD/2 of a 1.05 V supply).
    t_step_s, rise_s : float
        Start and rise time (linear ramp) of the step (s).
    t_stop_s, t_print_s : float
        Simulated time and print step (s).
    tol : float
        Relative settling band (0.01 = 1 %).
    """
    spec = _spec(spec)
    v_to = spec.vdd_V / 2 if v_to_V is None else float(v_to_V)
    pulse = (
        f"dc {spice_number(v_to)} pulse({spice_number(v_from_V)} {spice_number(v_to)} "
        f"{spice_number(t_step_s)} {spice_number(rise_s)} {spice_number(rise_s)} "
        f"{spice_number(10 * t_stop_s)} {spice_number(20 * t_stop_s)})"
    )
    deck = SpiceDeck(spec, sources={a: pulse for a in INPUTS})
    op = deck.op()
    tr = deck.tran(t_print_s, t_stop_s, tmax_s=max(t_print_s, rise_s / 2))
    tables = deck.run(timeout_s)
    i_final = float(tables[op][0, 1])
    t, i, vout = tables[tr][:, 0], tables[tr][:, 1], tables[tr][:, 2]
    settle = settling_time(t, i, i_final, t_step_s, tol)
    return TransientStep(
        t, i, vout, i_final, settle, t_step_s, float(v_from_V), v_to, rise_s, tol, _meta(spec, t_stop_s=t_stop_s)
    )


def peaks_of_inputs(
    spec: InverterSpec | None = None,
    delvtos=None,
    window_V: float = 0.3,
    step_V: float = 0.005,
    timeout_s: float = 300.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Peak position and current of each input's sweep for many threshold-shift vectors.

    One inverter copy per row of ``delvtos`` (k, 6) goes into one netlist; input a is swept
    over ``VDD/2 +- window_V`` with the other two at VDD/2 (three DC sweeps in all).  Rows
    whose peak falls outside the window are swept again over (almost) [0, VDD].

    Returns
    -------
    mu_V, i_peak_A : numpy.ndarray, shape (k, 3)
        Peak positions (V) and peak currents (A), per row and input.
    """
    spec = _spec(spec)
    d = np.atleast_2d(np.asarray(spec.delvto if delvtos is None else delvtos, dtype=float))
    if d.ndim != 2 or d.shape[1] != 6:
        raise DeviceInputError(f"expected (k, 6) threshold shifts, got shape {d.shape}", field="delvtos")
    half = spec.vdd_V / 2
    mu = np.empty((len(d), 3))
    ip = np.empty((len(d), 3))
    todo = np.arange(len(d))
    for window in (window_V, half - step_V):  # retry misses over (almost) the full range
        lo, hi = max(0.0, half - window), min(spec.vdd_V, half + window)
        deck = SpiceDeck(spec, delvtos=d[todo])
        names = []
        for a in INPUTS:
            deck.set_inputs([half, half, half])
            names.append(deck.dc(a, lo, hi, step_V))
        tables = deck.run(timeout_s)
        missed = set()
        for a, name in enumerate(names):
            t = tables[name]
            for j, k in enumerate(todo):
                try:
                    mu[k, a], ip[k, a] = peak_of(t[:, 0], t[:, 1 + j])
                except SpiceError:
                    missed.add(int(k))
        todo = np.array(sorted(missed), dtype=int)
        if len(todo) == 0:
            return mu, ip
    raise SpiceError(f"no current peak inside [0, VDD] for threshold shifts {d[todo].tolist()}")


@dataclass(frozen=True)
class VthSensitivity:
    """Linear sensitivities of the peaks to each transistor's threshold shift.

    Attributes
    ----------
    dmu_dvth : numpy.ndarray, shape (3, 6)
        d(peak position of input a) / d(delvto of transistor t) (V/V); transistors in
        :data:`~cimloc.device.spice.TRANSISTORS` order.
    dlnI0_dvth : numpy.ndarray, shape (6,)
        d ln(peak current) / d(delvto of t) (1/V), the peak current being the mean over the
        three inputs' sweeps.
    mu0_V, i_peak0_A : numpy.ndarray, shape (3,)
        Peaks of the unperturbed inverter per input.
    h_V : float
        Central-difference step (V).
    """

    dmu_dvth: np.ndarray
    dlnI0_dvth: np.ndarray
    mu0_V: np.ndarray
    i_peak0_A: np.ndarray
    h_V: float
    meta: dict = field(default_factory=dict)


def vth_sensitivities(
    spec: InverterSpec | None = None, h_V: float = 0.01, step_V: float = 0.005, timeout_s: float = 300.0
) -> VthSensitivity:
    """Central differences of the peaks with respect to each ``delvto`` (+-``h_V``), one ngspice run."""
    spec = _spec(spec)
    base = np.asarray(spec.delvto)
    rows = [base]
    for t in range(6):
        for s in (+1, -1):
            d = base.copy()
            d[t] += s * h_V
            rows.append(d)
    mu, ip = peaks_of_inputs(spec, np.array(rows), window_V=0.1 + 2 * h_V, step_V=step_V, timeout_s=timeout_s)
    lnI = np.log(ip).mean(axis=1)
    dmu = np.empty((3, 6))
    dln = np.empty(6)
    for t in range(6):
        p, m = 1 + 2 * t, 2 + 2 * t
        dmu[:, t] = (mu[p] - mu[m]) / (2 * h_V)
        dln[t] = (lnI[p] - lnI[m]) / (2 * h_V)
    return VthSensitivity(dmu, dln, mu[0], ip[0], h_V, _meta(spec, transistors=list(TRANSISTORS)))


@dataclass(frozen=True)
class MonteCarloVth:
    """Spread of the peaks under random per-transistor threshold offsets.

    Attributes
    ----------
    sigma_vth_V : float
        Standard deviation of each transistor's offset (V).
    delvto_V : numpy.ndarray, shape (n, 6)
        The drawn offsets (V), :data:`~cimloc.device.spice.TRANSISTORS` order.
    mu_V, i_peak_A : numpy.ndarray, shape (n, 3)
        Peak position (V) and peak current (A) of each input's sweep, per trial.
    mu0_V, i_peak0_A : numpy.ndarray, shape (3,)
        The same without offsets.
    seed : int or None
        Seed the offsets were drawn with.
    """

    sigma_vth_V: float
    delvto_V: np.ndarray
    mu_V: np.ndarray
    i_peak_A: np.ndarray
    mu0_V: np.ndarray
    i_peak0_A: np.ndarray
    seed: int | None
    meta: dict = field(default_factory=dict)

    @property
    def std_mu_V(self) -> np.ndarray:
        """Standard deviation of the peak position per input (V), shape (3,)."""
        return self.mu_V.std(axis=0, ddof=1)

    @property
    def std_ln_ipeak(self) -> np.ndarray:
        """Standard deviation of ln(peak current) per input, shape (3,)."""
        return np.log(self.i_peak_A).std(axis=0, ddof=1)


def monte_carlo_vth(
    sigma_vth_V: float,
    n_trials: int,
    seed: int | None = None,
    spec: InverterSpec | None = None,
    rng: np.random.Generator | None = None,
    step_V: float = 0.005,
    timeout_s: float = 600.0,
) -> MonteCarloVth:
    """Monte Carlo of random per-transistor threshold offsets ~ N(0, sigma_vth_V^2).

    Parameters
    ----------
    sigma_vth_V : float
        sigma(V_TH) of every transistor (V), e.g. 0.01-0.05.
    n_trials : int
        Number of random inverters.
    seed : int, optional
        Seed of the offsets (ignored when ``rng`` is given); same seed, same offsets.
    spec : InverterSpec, optional
        Design point; the offsets add to its ``delvto``.
    rng : numpy.random.Generator, optional
        Generator to draw from.
    """
    spec = _spec(spec)
    sigma = float(sigma_vth_V)
    if not np.isfinite(sigma) or sigma < 0:
        raise DeviceInputError(f"must be >= 0 V, got {sigma_vth_V!r}", field="sigma_vth_V")
    if int(n_trials) < 2:
        raise DeviceInputError(f"need at least 2 trials, got {n_trials!r}", field="n_trials")
    gen = rng if rng is not None else np.random.default_rng(seed)
    offsets = gen.normal(0.0, sigma, size=(int(n_trials), 6))
    rows = np.vstack([np.asarray(spec.delvto)[None], np.asarray(spec.delvto) + offsets])
    window = min(spec.vdd_V / 2 - step_V, 0.1 + 5 * sigma)
    mu, ip = peaks_of_inputs(spec, rows, window_V=window, step_V=step_V, timeout_s=timeout_s)
    return MonteCarloVth(
        sigma, offsets, mu[1:], ip[1:], mu[0], ip[0], seed if rng is None else None, _meta(spec, n_trials=int(n_trials))
    )
