"""Fits of the simulated inverter current: eq. 10 (1-D), eq. 11 (2-D/3-D), the compact model.

All fits are least squares on ``log10 I`` over the *fitted region*, the samples whose
current is at least ``rel_floor`` (default 1e-3) of the largest one; the reported error
is the RMS of the ``log10`` residual over that region (decades).  Below it the current
is leakage (gate tunnelling, junctions) that no term of eq. 10 describes.

Eq. 10 and eq. 11 are evaluated with :mod:`cimloc.maps.hmg` (one function per equation).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import least_squares

from cimloc.device.errors import DeviceInputError
from cimloc.device.model import CompactParams, compact_current, thermal_voltage
from cimloc.maps.hmg import log_gaussian_like, log_hmg

LN10 = float(np.log(10.0))

__all__ = [
    "GaussianLikeFit",
    "HmgFit",
    "TailSlopes",
    "fitted_region",
    "rms_log10_error",
    "fit_gaussian_like",
    "fit_hmg",
    "tail_slopes",
    "fit_compact",
    "compact_rms_log10",
]


def fitted_region(i_A, rel_floor: float = 1e-3) -> np.ndarray:
    """Boolean mask of the samples with ``I >= rel_floor * max(I)``."""
    i = np.asarray(i_A, dtype=float)
    if i.size == 0 or not np.all(np.isfinite(i)) or np.any(i <= 0):
        raise DeviceInputError("currents must be finite and positive", field="i_A")
    return i >= rel_floor * i.max()


def rms_log10_error(ln_model, i_A, rel_floor: float = 1e-3) -> float:
    """RMS of ``log10(I_model) - log10(I)`` (decades) over the fitted region of ``i_A``.

    Parameters
    ----------
    ln_model : array_like
        Natural log of the model current (ln A), same shape as ``i_A``.
    i_A : array_like
        Simulated current (A).
    """
    m = fitted_region(i_A, rel_floor)
    r = (np.asarray(ln_model, dtype=float)[m] - np.log(np.asarray(i_A, dtype=float)[m])) / LN10
    return float(np.sqrt(np.mean(r * r)))


@dataclass(frozen=True)
class GaussianLikeFit:
    """Eq. 10 fitted to a 1-D curve.

    Attributes
    ----------
    i0_A, mu_V, sigma_V, alpha_V : float
        Peak current (A), peak position (V) and widths (V) of eq. 10.
    rms_log10 : float
        RMS log10 error over the fitted region (decades).
    n_points : int
        Samples in the fitted region.
    v_range_V : tuple
        Voltage span of the fitted region.
    """

    i0_A: float
    mu_V: float
    sigma_V: float
    alpha_V: float
    rms_log10: float
    n_points: int
    v_range_V: tuple

    def log_current(self, v_V):
        """ln I (ln A) of the fitted eq. 10 at ``v_V``."""
        return np.log(self.i0_A) + log_gaussian_like(np.asarray(v_V) - self.mu_V, self.sigma_V, self.alpha_V)

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        d = asdict(self)
        d["v_range_V"] = [float(x) for x in self.v_range_V]
        return d


def fit_gaussian_like(v_V, i_A, rel_floor: float = 1e-3) -> GaussianLikeFit:
    """Fit eq. 10, ``I0 exp(-(V - mu)^2 / (sigma (alpha + |V - mu|)))``, to one swept curve.

    Least squares in ``log10 I`` over the samples above ``rel_floor`` of the peak;
    ``sigma`` and ``alpha`` are fitted as logarithms so they stay positive.

    Parameters
    ----------
    v_V, i_A : array_like, shape (n,)
        Swept voltage (V) and current (A).
    rel_floor : float
        Lower end of the fitted region relative to the peak.
    """
    v = np.asarray(v_V, dtype=float)
    i = np.asarray(i_A, dtype=float)
    if v.shape != i.shape or v.ndim != 1:
        raise DeviceInputError(f"v_V and i_A must be 1-D of equal length, got {v.shape}, {i.shape}", field="v_V")
    m = fitted_region(i, rel_floor)
    if m.sum() < 5:
        raise DeviceInputError(f"only {int(m.sum())} samples above {rel_floor:g} of the peak; need 5", field="i_A")
    vm, lnI = v[m], np.log(i[m])
    k = int(np.argmax(lnI))
    half_width = 0.5 * (vm[-1] - vm[0])

    def resid(p):
        return (p[0] + log_gaussian_like(vm - p[3], np.exp(p[1]), np.exp(p[2])) - lnI) / LN10

    p0 = [lnI[k], np.log(half_width / 20), np.log(half_width), vm[k]]
    sol = least_squares(resid, p0, method="lm", x_scale=[1.0, 1.0, 1.0, 0.01])
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    return GaussianLikeFit(
        float(np.exp(sol.x[0])),
        float(sol.x[3]),
        float(np.exp(sol.x[1])),
        float(np.exp(sol.x[2])),
        rms,
        int(m.sum()),
        (float(vm[0]), float(vm[-1])),
    )


@dataclass(frozen=True)
class HmgFit:
    """Eq. 11 fitted to multi-input data.

    Attributes
    ----------
    i0_A : float
        ``I0`` of eq. 11 (A); the current with every input at its peak is ``I0 / 3``.
    mu_V : numpy.ndarray, shape (3,)
        Peak position of each input (V).
    sigma_V, alpha_V : float
        Widths shared by the three inputs (V).
    rms_log10 : float
        RMS log10 error over the fitted region (decades).
    n_points : int
        Samples in the fitted region.
    """

    i0_A: float
    mu_V: np.ndarray
    sigma_V: float
    alpha_V: float
    rms_log10: float
    n_points: int

    def log_current(self, v_V):
        """ln I (ln A) of the fitted eq. 11 at ``v_V`` (..., 3)."""
        return np.log(self.i0_A) + log_hmg(v_V, self.mu_V, self.sigma_V, self.alpha_V)

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        return {
            "i0_A": self.i0_A,
            "mu_V": [float(x) for x in self.mu_V],
            "sigma_V": self.sigma_V,
            "alpha_V": self.alpha_V,
            "rms_log10": self.rms_log10,
            "n_points": self.n_points,
        }


def fit_hmg(v_V, i_A, rel_floor: float = 1e-3, p0: GaussianLikeFit | HmgFit | None = None) -> HmgFit:
    """Fit eq. 11, ``I0 / sum_a exp(g(V_a - mu_a))`` with shared ``sigma, alpha``, to (V_X, V_Y, V_Z) data.

    Parameters
    ----------
    v_V : array_like, shape (n, 3)
        Gate voltages (V).
    i_A : array_like, shape (n,)
        Current (A).
    rel_floor : float
        Lower end of the fitted region relative to the largest current.
    p0 : GaussianLikeFit or HmgFit, optional
        A fit to start from: a 1-D fit (its widths and peak on every input, ``I0`` times 3)
        or another eq. 11 fit; otherwise a generic start.
    """
    v = np.asarray(v_V, dtype=float)
    i = np.asarray(i_A, dtype=float).ravel()
    if v.ndim != 2 or v.shape[1] != 3 or len(v) != len(i):
        raise DeviceInputError(f"expected v_V (n, 3) and i_A (n,), got {v.shape} and {i.shape}", field="v_V")
    m = fitted_region(i, rel_floor)
    if m.sum() < 10:
        raise DeviceInputError(f"only {int(m.sum())} samples above {rel_floor:g} of the peak; need 10", field="i_A")
    vm, lnI = v[m], np.log(i[m])

    def resid(p):
        return (p[0] + log_hmg(vm, p[3:6], np.exp(p[1]), np.exp(p[2])) - lnI) / LN10

    k = int(np.argmax(lnI))
    span = float(np.ptp(vm))
    if isinstance(p0, HmgFit):
        start = [np.log(p0.i0_A), np.log(p0.sigma_V), np.log(max(p0.alpha_V, 1e-3)), *p0.mu_V]
    elif p0 is not None:
        start = [np.log(3 * p0.i0_A), np.log(p0.sigma_V), np.log(max(p0.alpha_V, 1e-3))] + [p0.mu_V] * 3
    else:
        start = [lnI[k] + np.log(3.0), np.log(span / 40), np.log(span / 2), *vm[k]]
    sol = least_squares(resid, start, method="lm", x_scale=[1.0, 1.0, 1.0, 0.01, 0.01, 0.01])
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    return HmgFit(
        float(np.exp(sol.x[0])),
        np.asarray(sol.x[3:6], dtype=float),
        float(np.exp(sol.x[1])),
        float(np.exp(sol.x[2])),
        rms,
        int(m.sum()),
    )


@dataclass(frozen=True)
class TailSlopes:
    """Exponential tails of a 1-D curve (eq. 9).

    Attributes
    ----------
    slope_left, slope_right : float
        d ln I / dV of the rising (NMOS-limited) and falling (PMOS-limited) tail (1/V).
    n_left, n_right : float
        Ideality factors ``1 / (|slope| V_T)``.
    mV_per_decade_left, mV_per_decade_right : float
        The tails' steepness in mV per decade.
    nonlinearity_left, nonlinearity_right : float
        Change of the slope across the tail: ``|s_lower - s_upper| / |s|`` with ``s_lower``,
        ``s_upper`` the slopes of lines fitted to the two halves of the tail and ``s`` that
        of the whole tail (0 for a pure exponential).
    """

    slope_left: float
    slope_right: float
    n_left: float
    n_right: float
    mV_per_decade_left: float
    mV_per_decade_right: float
    nonlinearity_left: float
    nonlinearity_right: float

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        return {k: float(v) for k, v in asdict(self).items()}


def tail_slopes(v_V, i_A, lo_rel: float = 1e-3, hi_rel: float = 1e-2, temp_C: float = 27.0) -> TailSlopes:
    """Straight-line fits of ``ln I`` in both tails, where ``lo_rel <= I / I_peak <= hi_rel``.

    Each tail is the samples in that band on its side of the peak.  Eq. 9 predicts a
    straight line of slope ``1 / (n V_T)`` with n between 1 and 2; the nonlinearity
    compares the slopes of the tail's two halves.
    """
    v = np.asarray(v_V, dtype=float)
    i = np.asarray(i_A, dtype=float)
    k = int(np.argmax(i))
    r = i / i[k]
    band = (r >= lo_rel) & (r <= hi_rel)
    vt = thermal_voltage(temp_C)
    out = []
    for side in (np.arange(0, k), np.arange(k + 1, len(v))):
        idx = side[band[side]]
        if len(idx) < 4:
            raise DeviceInputError(
                f"fewer than 4 samples between {lo_rel:g} and {hi_rel:g} of the peak on one side; sweep wider or finer",
                field="i_A",
            )
        x, y = v[idx], np.log(i[idx])
        slope = float(np.polyfit(x, y, 1)[0])
        h = len(x) // 2
        s_a = float(np.polyfit(x[: h + 1], y[: h + 1], 1)[0])
        s_b = float(np.polyfit(x[h:], y[h:], 1)[0])
        out.append((slope, 1.0 / (abs(slope) * vt), 1e3 * LN10 / abs(slope), abs(s_a - s_b) / abs(slope)))
    (sl, nl, dl, ql), (sr, nr, dr, qr) = out
    return TailSlopes(sl, sr, nl, nr, dl, dr, ql, qr)


def compact_rms_log10(v_V, i_A, p: CompactParams, rel_floor: float = 1e-3) -> float:
    """RMS log10 error of the compact model (eq. 6-9) against a simulated curve."""
    return rms_log10_error(np.log(compact_current(v_V, p)), i_A, rel_floor)


def fit_compact(v_V, i_A, vdd_V: float, temp_C: float = 27.0, rel_floor: float = 1e-3) -> CompactParams:
    """Calibrate the compact model (eq. 6-9) to one swept curve, least squares in log10 I.

    Fitted: effective ``V_TH,n``, ``V_TH,p``, ``beta`` and ``n``.
    """
    v = np.asarray(v_V, dtype=float)
    i = np.asarray(i_A, dtype=float)
    m = fitted_region(i, rel_floor)
    vm, lnI = v[m], np.log(i[m])

    def params(p):
        return CompactParams(vdd_V, p[0], p[1], float(np.exp(p[2])), float(np.exp(p[3])), temp_C)

    def resid(p):
        return (np.log(compact_current(vm, params(p))) - lnI) / LN10

    k = int(np.argmax(lnI))
    vpk = vm[k]
    start = [vpk - 0.25, vdd_V - vpk - 0.25, np.log(4 * np.exp(lnI[k]) / 0.25), np.log(1.5)]
    sol = least_squares(resid, start, method="lm")
    return params(sol.x)
