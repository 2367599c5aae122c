"""The device card: everything the rest of cimloc needs to know about the inverter, as JSON.

A card is made once with ngspice (``cimloc characterize``, :func:`cimloc.device.characterize.characterize`)
and shipped with the package (``cimloc/data/cards/freepdk45_<corner>.json``), so the CIM
emulator, the maps and the studies never need ngspice.

The current model of a card is eq. 11 with the card's ``i0_A``, ``sigma_V`` and
``alpha_V``, fitted jointly to the simulated current on a V_X x V_Y x V_Z grid:
``ln I = ln I0 - log sum_a exp(g(V_a - mu_a))`` (see :meth:`DeviceCard.log_current`).
With every input at its peak the column current is ``I0 / 3``.

Since format version 2 a card also holds what the CIM emulator's columns use:

- the *column table* (format version 4): the circuit's ln current over input offsets
  ``V - D``, quartic in the pair shifts, from ngspice (:mod:`cimloc.device.column_table`):
  the columns the emulator evaluates in device width mode;
- the separable *column fit* (format version 3, ``column_*`` fields): eq. 11 over sided
  eq. 10 exponents (:mod:`cimloc.device.sided`) centred at the 3-D peak, plus a leakage
  floor (:meth:`DeviceCard.column_fit_log_current`), the column's closed-form summary;
- the *3-D peak* of the column (where its current is largest over all three inputs) as a
  function of the three pair shifts ``D``, measured in ngspice on a grid of programmed
  columns and fitted by a quadratic polynomial (``peak_poly``), its Jacobian ``dpeak_dD``
  at ``D = 0`` and its sensitivities to each transistor's threshold (``dpeak_dvth``,
  ``dlnIpeak_dvth``); :meth:`DeviceCard.programming_for` solves it for the shifts.
"""

from __future__ import annotations

import importlib.resources
import math
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from cimloc.device.card_checks import Validator as _Validator
from cimloc.device.card_checks import check_format_version
from cimloc.device.column_table import ColumnTable
from cimloc.device.errors import DeviceInputError
from cimloc.device.model import hmg_log_current
from cimloc.device.spice import TRANSISTORS
from cimloc.errors import FormatError
from cimloc.fileio import read_json, write_json

KIND = "cimloc.device.DeviceCard"
FORMAT_VERSION = 4

#: Fields added in format version 2 (a version-1 card lacks them and must be re-characterized).
V2_FIELDS = (
    "column_i0_A",
    "column_mu0_V",
    "column_sigma_V",
    "column_alpha_V",
    "leak_A",
    "column_fit_rms_log10",
    "peak0_V",
    "i_peak0_A",
    "dpeak_dD",
    "dpeak_dvth",
    "dlnIpeak_dvth",
    "peak_poly",
)

__all__ = ["DeviceCard", "load_card", "load_default_card", "default_card_path", "KIND", "FORMAT_VERSION"]


@dataclass(frozen=True)
class DeviceCard:
    """Characterization of one three-input floating-gate inverter design point.

    Attributes
    ----------
    pdk, corner : str
        Process design kit and corner (``"freepdk45"``, ``"nom"``/``"ff"``/``"ss"``).
    vdd_V, w_m, l_m, c_load_F, temp_C : float
        Supply (V), transistor width and length (m), output load (F), temperature (C).
    i0_A : float
        ``I0`` of eq. 11 (A), fitted to the 3-D grid.
    mu0_V : float
        Mean of ``mu0_xyz_V`` (V): one peak position for callers that need a single one.
    mu0_xyz_V : numpy.ndarray, shape (3,)
        Peak positions of inputs X, Y, Z at D = 0 in the eq. 11 fit (V).
    sigma_V, alpha_V : float
        Widths of eq. 10/11 shared by the inputs (V).
    dmu_dD : float
        Slope of the peak position versus the programmed shift D (V/V), Fig. 3c.
    dmu_dvth : numpy.ndarray, shape (3, 6)
        d(peak of input a) / d(delvto of transistor t) (V/V), transistors ordered
        ``["MN_X", "MN_Y", "MN_Z", "MP_X", "MP_Y", "MP_Z"]``.
    dlnI0_dvth : numpy.ndarray, shape (6,)
        d ln(peak current) / d(delvto of t) (1/V).
    settle_ns : float
        Settling time of the current to within 1 % after a step of all inputs from 0 V to
        VDD/2, with ``c_load_F`` on the output (ns), Fig. 12a.
    fit_rms_log10 : float
        RMS log10 error (decades) of the card's eq. 11 model on the 3-D grid, over the
        samples above 1e-3 of the peak.
    fits : dict
        Every fit: ``eq10_1d_X/Y/Z`` (eq. 10 on each input's sweep), ``eq11_2d``,
        ``eq11_3d``, ``compact`` (eq. 6-9), ``tails`` (eq. 9 slopes), each with its error.
    curves : dict of lists
        The sampled curves behind Fig. 3(b)-(e) and Fig. 12(a) and the Monte Carlo summary.
    meta : dict
        ngspice version, date, command, model file, settings.
    column_i0_A, column_mu0_V, leak_A : float, (3,), float
        The column model (:class:`~cimloc.device.column_fit.ColumnFit`): ``I0`` (A), its centre
        for the unprogrammed column (its 3-D peak, ``peak0_V``) and its leakage floor (A).
    column_sigma_V, column_alpha_V : numpy.ndarray, shape (3, 2)
        Its widths per input (rows) below and above the peak (columns) (V).
    column_fit_rms_log10 : float
        Its RMS log10 error over the fitted samples (decades).
    peak0_V, i_peak0_A : (3,), float
        The unprogrammed column's 3-D peak (V) and the current there (A), ngspice.
    dpeak_dD : numpy.ndarray, shape (3, 3)
        d(3-D peak along input a) / d(pair shift D_b) at D = 0 (V/V).
    dpeak_dvth, dlnIpeak_dvth : numpy.ndarray, shapes (3, 6), (6,)
        Sensitivities of the 3-D peak (V/V) and of its ln current (1/V) to each transistor's
        ``delvto`` (for programming errors and variability).
    peak_poly : dict
        ``peak_coef`` (3, 10) and ``ln_ipeak_coef`` (10,): quadratic polynomials in D over
        :data:`~cimloc.device.column_fit.PEAK_POLY_TERMS` of the 3-D peak (V) and its ln current, with
        the D range they were measured over (``d_max_V``) and their fit residuals.
    column_table : ColumnTable or None
        The column model of format 4 (:mod:`cimloc.device.column_table`); ``None`` for a
        format 3 card, whose columns are the separable fit.
    """

    pdk: str
    corner: str
    vdd_V: float
    w_m: float
    l_m: float
    c_load_F: float
    temp_C: float
    i0_A: float
    mu0_V: float
    mu0_xyz_V: np.ndarray
    sigma_V: float
    alpha_V: float
    dmu_dD: float
    dmu_dvth: np.ndarray
    dlnI0_dvth: np.ndarray
    settle_ns: float
    fit_rms_log10: float
    fits: dict = field(default_factory=dict)
    curves: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    column_i0_A: float = 0.0
    column_mu0_V: np.ndarray = field(default_factory=lambda: np.zeros(3))
    column_sigma_V: np.ndarray = field(default_factory=lambda: np.zeros((3, 2)))
    column_alpha_V: np.ndarray = field(default_factory=lambda: np.zeros((3, 2)))
    leak_A: float = 0.0
    column_fit_rms_log10: float = 0.0
    peak0_V: np.ndarray = field(default_factory=lambda: np.zeros(3))
    i_peak0_A: float = 0.0
    dpeak_dD: np.ndarray = field(default_factory=lambda: np.eye(3))
    dpeak_dvth: np.ndarray = field(default_factory=lambda: np.zeros((3, 6)))
    dlnIpeak_dvth: np.ndarray = field(default_factory=lambda: np.zeros(6))
    peak_poly: dict = field(default_factory=dict)
    column_table: ColumnTable | None = None
    transistors: tuple = TRANSISTORS

    def log_current(self, v_V, mu_V=None):
        """ln of the column current (ln A) of eq. 11 with this card's ``I0, sigma, alpha``.

        Parameters
        ----------
        v_V : array_like, shape (..., 3)
            Gate voltages V_X, V_Y, V_Z (V).
        mu_V : array_like, shape (..., 3), optional
            Programmed peak positions (V); default the unprogrammed ``mu0_xyz_V``.
        """
        mu = self.mu0_xyz_V if mu_V is None else mu_V
        return hmg_log_current(v_V, mu, self.i0_A, self.sigma_V, self.alpha_V)

    def current(self, v_V, mu_V=None):
        """Column current (A) of eq. 11, ``exp(log_current)``."""
        return np.exp(self.log_current(v_V, mu_V))

    def column_log_current(self, v_V, d_V, offset_V=None, ln_i0_shift=0.0):
        """ln I (ln A) of the ``column_table`` at inputs ``v_V`` (..., P, 3) of columns programmed by ``d_V`` (..., 3).

        Read at ``V - offset_V`` (default ``d_V``), plus ``ln_i0_shift`` (...): a peak move and
        current change of programming errors and variability (:func:`cimloc.cim.grid_columns.table_offsets`).
        """
        if self.column_table is None:
            raise DeviceInputError("this card has no column table (format 4); re-characterize", field="column_table")
        ln = self.column_table.log_current(v_V, d_V, offset_V)
        return ln + np.asarray(ln_i0_shift, dtype=float)[..., None]

    def column_fit_log_current(self, v_V, mu_V, ln_i0_shift=0.0):
        """ln I (ln A) of the separable column fit (sided eq. 10/11 and floor) centred at ``mu_V`` (..., 3)."""
        from cimloc.device.sided import log_sided_hmg

        sided = log_sided_hmg(v_V, mu_V, self.column_sigma_V, self.column_alpha_V)
        return np.logaddexp(math.log(self.column_i0_A) + np.asarray(ln_i0_shift) + sided, math.log(self.leak_A))

    def peak_at(self, d_V):
        """The 3-D peak (V) of a column programmed by pair shifts ``d_V`` (..., 3), by ``peak_poly``."""
        from cimloc.device.column_fit import peak_poly_features

        return peak_poly_features(d_V) @ np.asarray(self.peak_poly["peak_coef"], dtype=float).T

    def ln_ipeak_shift(self, d_V):
        """ln(current at the 3-D peak after pair shifts ``d_V``) minus that at D = 0, by ``peak_poly``."""
        from cimloc.device.column_fit import peak_poly_features

        c = np.asarray(self.peak_poly["ln_ipeak_coef"], dtype=float)
        return (peak_poly_features(d_V) - peak_poly_features(np.zeros(3))) @ c

    def programmed_mu(self, d_V):
        """Column-model centres (V) after pair shifts ``d_V`` (..., 3).

        The model moves with the column's 3-D peak: ``column_mu0 + peak(D) - peak(0)``
        (with the coupled, quadratic ``peak_poly``); the centre is the peak itself.
        """
        return self.column_mu0_V + self.peak_at(d_V) - self.peak_at(np.zeros(3))

    def programming_for(self, mu_V, iterations: int = 8, tol_V: float = 1e-9):
        """Pair shifts D (V) that put the column-model centres at ``mu_V`` (..., 3); inverse of :meth:`programmed_mu`.

        A linear solve with the full 3 x 3 sensitivity ``dpeak_dD`` first, then Newton steps
        on the quadratic ``peak_poly`` (program-and-verify against the model) until the
        largest residual is below ``tol_V`` or after ``iterations`` steps.  Returns ``D`` and
        the residual peak error ``programmed_mu(D) - mu_V`` (V).
        """
        from cimloc.device.column_fit import peak_poly_jacobian

        mu = np.asarray(mu_V, dtype=float)
        want = mu - self.column_mu0_V + self.peak_at(np.zeros(3))  # the 3-D peaks the centres need
        D = np.linalg.solve(self.dpeak_dD, (want - self.peak0_V).reshape(-1, 3).T).T.reshape(mu.shape)
        coef = np.asarray(self.peak_poly["peak_coef"], dtype=float)
        for _ in range(iterations):
            r = self.peak_at(D) - want
            if not np.all(np.isfinite(r)) or np.abs(r).max(initial=0.0) <= tol_V:
                break
            J = np.einsum("at,...tb->...ab", coef, peak_poly_jacobian(D))
            D = D - np.linalg.solve(J, r[..., None])[..., 0]
        return D, self.programmed_mu(D) - mu

    def settle_ns_at(self, c_load_F: float) -> float:
        """Settling time (ns) of the column current at output load ``c_load_F`` (F).

        Log-log interpolation of the card's ngspice sweep ``curves["settle_vs_load"]``
        (piecewise power law between the simulated loads; exact at them, so
        ``settle_ns_at(c_load_F)`` is ``settle_ns``).  A card without the sweep knows only
        its own ``c_load_F``.

        Raises
        ------
        DeviceInputError
            When ``c_load_F`` is not a positive number or lies outside the simulated loads.
        """
        try:
            c = float(c_load_F)
        except (TypeError, ValueError):
            raise DeviceInputError(f"expected a load in F, got {c_load_F!r}", field="c_load_F") from None
        if not (math.isfinite(c) and c > 0.0):
            raise DeviceInputError(f"expected a positive load in F, got {c_load_F!r}", field="c_load_F")
        sv = self.curves.get("settle_vs_load") or {"c_load_F": [self.c_load_F], "settle_ns": [self.settle_ns]}
        loads = np.asarray(sv["c_load_F"], dtype=float)
        t_ns = np.asarray(sv["settle_ns"], dtype=float)
        order = np.argsort(loads)
        loads, t_ns = loads[order], t_ns[order]
        hit = np.flatnonzero(np.isclose(loads, c, rtol=1e-9, atol=0.0))
        if hit.size:
            return float(t_ns[hit[0]])
        if not loads[0] < c < loads[-1]:
            known = ", ".join(f"{x * 1e15:g}" for x in loads)
            raise DeviceInputError(
                f"load {c * 1e15:g} fF is outside the range this {self.corner} card was "
                f"simulated at ({known} fF, curves.settle_vs_load); re-characterize "
                f"with that load in the sweep",
                field="c_load_F",
            )
        return float(np.exp(np.interp(math.log(c), np.log(loads), np.log(t_ns))))

    # ------------------------------------------------------------------ IO
    def to_dict(self) -> dict:
        """JSON-ready dictionary (arrays as lists), with ``kind`` and ``format_version``."""
        out: dict[str, Any] = {"kind": KIND, "format_version": FORMAT_VERSION if self.column_table is not None else 3}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "column_table" and v is None:
                continue  # a format 3 card, written back as read
            if isinstance(v, ColumnTable):
                v = v.to_dict()
            elif isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, d: dict, path: str | os.PathLike | None = None) -> DeviceCard:
        """Build a card from :meth:`to_dict` output, validating every field.

        Raises
        ------
        FormatError
            Naming ``path`` (when given) and the failing field, with what was expected.
        """
        if not isinstance(d, dict):
            raise FormatError(f"expected a JSON object, got {type(d).__name__}", path=path)
        if d.get("kind") != KIND:
            raise FormatError(f"holds a {d.get('kind')!r}, expected a {KIND!r}", path=path, field="kind")
        check_format_version(d, path, FORMAT_VERSION, V2_FIELDS)
        v = _Validator(d, path)
        kw = dict(
            pdk=v.string("pdk"),
            corner=v.string("corner"),
            vdd_V=v.number("vdd_V", lo=0.0),
            w_m=v.number("w_m", lo=0.0),
            l_m=v.number("l_m", lo=0.0),
            c_load_F=v.number("c_load_F", lo=0.0, strict=False),
            temp_C=v.number("temp_C", lo=-273.15),
            i0_A=v.number("i0_A", lo=0.0),
            mu0_V=v.number("mu0_V"),
            mu0_xyz_V=v.array("mu0_xyz_V", (3,)),
            sigma_V=v.number("sigma_V", lo=0.0),
            alpha_V=v.number("alpha_V", lo=0.0, strict=False),
            dmu_dD=v.number("dmu_dD", lo=0.0),
            dmu_dvth=v.array("dmu_dvth", (3, 6)),
            dlnI0_dvth=v.array("dlnI0_dvth", (6,)),
            settle_ns=v.number("settle_ns", lo=0.0, strict=False),
            fit_rms_log10=v.number("fit_rms_log10", lo=0.0, strict=False),
            fits=v.mapping("fits"),
            curves=v.mapping("curves"),
            meta=v.mapping("meta"),
            column_i0_A=v.number("column_i0_A", lo=0.0),
            column_mu0_V=v.array("column_mu0_V", (3,)),
            column_sigma_V=v.array("column_sigma_V", (3, 2), positive=True),
            column_alpha_V=v.array("column_alpha_V", (3, 2), positive=True),
            leak_A=v.number("leak_A", lo=0.0),
            column_fit_rms_log10=v.number("column_fit_rms_log10", lo=0.0, strict=False),
            peak0_V=v.array("peak0_V", (3,)),
            i_peak0_A=v.number("i_peak0_A", lo=0.0),
            dpeak_dD=v.array("dpeak_dD", (3, 3)),
            dpeak_dvth=v.array("dpeak_dvth", (3, 6)),
            dlnIpeak_dvth=v.array("dlnIpeak_dvth", (6,)),
            peak_poly=v.peak_poly("peak_poly"),
            column_table=ColumnTable.from_card(d, path),
        )
        tr = d.get("transistors", list(TRANSISTORS))
        if list(tr) != list(TRANSISTORS):
            raise FormatError(f"transistor order {tr!r}, expected {list(TRANSISTORS)}", path=path, field="transistors")
        for name, val in v.curves_problems(kw["curves"]):
            raise FormatError(val, path=path, field=f"curves.{name}")
        return cls(**kw)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the card as JSON, atomically (temp file + rename)."""
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike) -> DeviceCard:
        """Read and validate a card written by :meth:`save`."""
        return cls.from_dict(read_json(path), path=path)


def default_card_path(corner: str = "nom", pdk: str = "freepdk45") -> Path:
    """Path of the card shipped with the package for ``pdk`` and ``corner``."""
    name = f"{str(pdk).lower()}_{str(corner).lower()}.json"
    return Path(str(importlib.resources.files("cimloc") / "data" / "cards" / name))


def load_default_card(corner: str = "nom", pdk: str = "freepdk45") -> DeviceCard:
    """The shipped card of ``pdk`` at ``corner`` (made by ``cimloc characterize``, no ngspice needed).

    Raises
    ------
    DeviceInputError
        When no card is shipped for that PDK and corner, naming the ones that are.
    """
    path = default_card_path(corner, pdk)
    if not path.is_file():
        shipped = sorted(p.stem for p in path.parent.glob("*.json")) if path.parent.is_dir() else []
        raise DeviceInputError(
            f"no shipped device card {path.name!r}; shipped: {', '.join(shipped) or 'none'}", field="corner"
        )
    return DeviceCard.load(path)


def load_card(spec: str | os.PathLike) -> DeviceCard:
    """The device card a spec names: ``"default:<corner>"`` or a bare shipped corner (``"nom"``) or a card JSON path.

    This is the one parser of card specs: a :class:`cimloc.cim.CimConfig`'s ``device_card``
    and ``cimloc fit --device-card`` both go through it.  A spec with a path separator, a
    ``.json`` suffix or naming an existing file is read as a card file; any other bare word
    is a shipped corner of the FreePDK45 cards.
    """
    s = os.fspath(spec)
    if s.lower().startswith("default:"):
        return load_default_card(s.split(":", 1)[1])
    if "/" in s or os.sep in s or s.lower().endswith(".json") or Path(s).exists():
        return DeviceCard.load(s)
    return load_default_card(s)
