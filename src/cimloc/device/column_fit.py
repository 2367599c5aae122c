"""Fits behind the emulator's columns: the column model on a 3-D grid and the programmed 3-D peak.

- :func:`fit_column` -- eq. 11 over eq. 10 exponents with per-input, per-side widths,
  centred at the circuit's 3-D peak, plus a leakage floor (:class:`ColumnFit`), least
  squares in ``log10 I`` as the fits of :mod:`cimloc.device.fit`;
- :func:`fit_peak_poly` -- the 3-D peak of a programmed column and its ln current as
  quadratic polynomials of the three pair shifts (:data:`PEAK_POLY_TERMS`), with
  :func:`peak_poly_features` and :func:`peak_poly_jacobian` for evaluating and solving them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import least_squares

from cimloc.device.errors import DeviceInputError
from cimloc.device.fit import LN10, fitted_region
from cimloc.device.sided import log_sided_hmg

__all__ = [
    "ColumnFit",
    "fit_column",
    "fit_column_model",
    "PEAK_POLY_TERMS",
    "peak_poly_features",
    "peak_poly_jacobian",
    "fit_peak_poly",
]


@dataclass(frozen=True)
class ColumnFit:
    """The column model fitted to programmed columns: eq. 11 over sided eq. 10 exponents, plus a leakage floor.

    ``I(V) = I0 / sum_a exp(g_a(V_a - mu_a)) + I_leak``, ``g_a`` the exponent of eq. 10 with
    one width pair below and one above the peak (:mod:`cimloc.device.sided`, our extension
    of the paper's symmetric eq. 10).  The centre ``mu`` is the circuit's simulated 3-D
    peak, not a fitted parameter: the model's maximum is where the circuit's is.

    Attributes
    ----------
    i0_A : float
        ``I0`` (A); the current at the centre is ``I0 / 3 + I_leak``.
    mu_V : numpy.ndarray, shape (3,)
        Centre of the reference (unprogrammed) column: its simulated 3-D peak (V).
    sigma_V, alpha_V : numpy.ndarray, shape (3, 2)
        Widths per input (rows X, Y, Z), below and above the peak (columns) (V).
    leak_A : float
        Leakage floor (A) that the fit leaves: what the stack still conducts far from the
        peak beyond what the tails of eq. 10 carry.
    rms_log10, max_log10 : float
        RMS and largest ``|log10|`` error over the fitted samples (decades).
    rms_log10_all : float
        RMS error over every sample given.
    n_points : int
        Fitted samples.
    """

    i0_A: float
    mu_V: np.ndarray
    sigma_V: np.ndarray
    alpha_V: np.ndarray
    leak_A: float
    rms_log10: float
    max_log10: float
    rms_log10_all: float
    n_points: int

    def log_current(self, v_V, mu_V=None):
        """ln I (ln A) of the column model at ``v_V`` (..., 3), centred at ``mu_V`` (default its own)."""
        mu = self.mu_V if mu_V is None else mu_V
        return np.logaddexp(np.log(self.i0_A) + log_sided_hmg(v_V, mu, self.sigma_V, self.alpha_V), np.log(self.leak_A))

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        d = asdict(self)
        for k in ("mu_V", "sigma_V", "alpha_V"):
            d[k] = np.asarray(getattr(self, k), dtype=float).tolist()
        return d


def fit_column(v_V, i_A, peak_V, rel_floor: float = 0.0, ln_i0_shift=0.0, i_ref_A=None) -> ColumnFit:
    """Fit the column model (:class:`ColumnFit`) to (V_X, V_Y, V_Z) samples, least squares in log10 I.

    The samples may come from several programmed columns: sample k belongs to a column whose
    simulated 3-D peak is ``peak_V[k]`` and whose peak current is ``exp(ln_i0_shift[k])``
    times the reference column's.  The model of that column is centred at ``peak_V[k]``
    with ``I0 exp(ln_i0_shift[k])``; fitted are ``ln I0``, ``ln sigma`` and ``ln alpha`` per
    input and side, and ``ln I_leak``, over the samples at or above ``rel_floor`` times their
    column's reference current ``i_ref_A[k]`` (default: the largest current of all samples;
    ``rel_floor = 0``: every sample).  The returned ``mu_V`` is ``peak_V[0]``.

    Parameters
    ----------
    v_V : array_like, shape (n, 3)
    i_A : array_like, shape (n,)
    peak_V : array_like, shape (3,) or (n, 3)
        The simulated 3-D peak of each sample's column (V).
    rel_floor : float
        Lower end of the fitted region relative to ``i_ref_A``.
    ln_i0_shift : float or array_like, shape (n,)
    i_ref_A : float or array_like, shape (n,), optional
    """
    v = np.asarray(v_V, dtype=float)
    i = np.asarray(i_A, dtype=float).ravel()
    if v.ndim != 2 or v.shape[1] != 3 or len(v) != len(i):
        raise DeviceInputError(f"expected v_V (n, 3) and i_A (n,), got {v.shape}, {i.shape}", field="v_V")
    pk = np.broadcast_to(np.asarray(peak_V, dtype=float), v.shape)
    shift = np.broadcast_to(np.asarray(ln_i0_shift, dtype=float), i.shape)
    fitted_region(i, rel_floor)  # validates the currents
    ref = np.broadcast_to(np.asarray(i.max() if i_ref_A is None else i_ref_A, dtype=float), i.shape)
    m = i >= rel_floor * ref
    if m.sum() < 20:
        raise DeviceInputError(f"only {int(m.sum())} samples above {rel_floor:g} of the peak; need 20", field="i_A")
    lnI = np.log(i)

    def model(p, idx):
        sig = np.exp(p[1:7]).reshape(3, 2)
        alp = np.exp(p[7:13]).reshape(3, 2)
        return np.logaddexp(p[0] + shift[idx] + log_sided_hmg(v[idx], pk[idx], sig, alp), p[13])

    def resid(p):
        return (model(p, m) - lnI[m]) / LN10

    start = [np.log(3 * i.max()), *np.log([0.03] * 6), *np.log([0.3] * 6), np.log(i.min())]
    sol = least_squares(resid, start, method="trf")
    r = resid(sol.x)
    r_all = (model(sol.x, slice(None)) - lnI) / LN10
    return ColumnFit(
        float(np.exp(sol.x[0])),
        np.asarray(pk[0], dtype=float).copy(),
        np.exp(sol.x[1:7]).reshape(3, 2),
        np.exp(sol.x[7:13]).reshape(3, 2),
        float(np.exp(sol.x[13])),
        float(np.sqrt(np.mean(r * r))),
        float(np.abs(r).max()),
        float(np.sqrt(np.mean(r_all * r_all))),
        int(m.sum()),
    )


#: Monomials of the peak polynomial in the pair shifts (D_X, D_Y, D_Z): exponents per term.
PEAK_POLY_TERMS = (
    (0, 0, 0),
    (1, 0, 0),
    (0, 1, 0),
    (0, 0, 1),
    (2, 0, 0),
    (0, 2, 0),
    (0, 0, 2),
    (1, 1, 0),
    (1, 0, 1),
    (0, 1, 1),
)


def peak_poly_features(D) -> np.ndarray:
    """The monomials :data:`PEAK_POLY_TERMS` of pair shifts ``D`` (..., 3): (..., 10)."""
    D = np.asarray(D, dtype=float)
    return np.stack([D[..., 0] ** a * D[..., 1] ** b * D[..., 2] ** c for a, b, c in PEAK_POLY_TERMS], axis=-1)


def peak_poly_jacobian(D) -> np.ndarray:
    """d(monomials)/dD at ``D`` (..., 3): (..., 10, 3)."""
    D = np.asarray(D, dtype=float)
    cols = []
    for a, b, c in PEAK_POLY_TERMS:
        e = np.array([a, b, c])
        row = []
        for k in range(3):
            if e[k] == 0:
                row.append(np.zeros(D.shape[:-1]))
                continue
            ek = e.copy()
            ek[k] -= 1
            row.append(e[k] * D[..., 0] ** ek[0] * D[..., 1] ** ek[1] * D[..., 2] ** ek[2])
        cols.append(np.stack(row, axis=-1))
    return np.stack(cols, axis=-2)


def fit_peak_poly(D, peak_V, ln_ipeak) -> dict:
    """Quadratic polynomial fits of the 3-D peak (3 outputs) and ``ln I_peak`` over pair shifts ``D`` (n, 3).

    Returns a JSON-ready dict: ``terms``, ``peak_coef`` (3, 10), ``ln_ipeak_coef`` (10,), and the
    RMS / largest residuals (``rms_mV``, ``max_mV``, ``ln_ipeak_rms``) over the samples.
    """
    F = peak_poly_features(D)
    P = np.asarray(peak_V, dtype=float)
    L = np.asarray(ln_ipeak, dtype=float)
    cp = np.linalg.lstsq(F, P, rcond=None)[0].T
    cl = np.linalg.lstsq(F, L, rcond=None)[0]
    rp = F @ cp.T - P
    rl = F @ cl - L
    return {
        "terms": [list(t) for t in PEAK_POLY_TERMS],
        "peak_coef": cp.tolist(),
        "ln_ipeak_coef": cl.tolist(),
        "rms_mV": float(1e3 * np.sqrt(np.mean(rp**2))),
        "max_mV": float(1e3 * np.abs(rp).max()),
        "ln_ipeak_rms": float(np.sqrt(np.mean(rl**2))),
        "n_points": int(len(F)),
    }


def fit_column_model(g3, peak0_V, samples: dict):
    """The column model (:func:`~cimloc.device.column_fit.fit_column`) fitted to every sample of the
    unprogrammed column's 3-D grid and of the programmed ``samples`` (:func:`column_samples`) with a
    positive current."""
    v = np.asarray(samples["v_V"], dtype=float)
    n, P = v.shape[:2]
    pts = np.vstack([g3.points(), v.reshape(-1, 3)])
    i = np.concatenate([g3.i_A.ravel(), np.asarray(samples["i_A"], dtype=float).ravel()])
    pk = np.vstack(
        [np.tile(peak0_V, (g3.i_A.size, 1)), np.repeat(np.asarray(samples["peak_V"], dtype=float), P, axis=0)]
    )
    shift = np.concatenate([np.zeros(g3.i_A.size), np.repeat(np.asarray(samples["ln_ipeak_shift"]), P)])
    # far from the peak the supply current is near ngspice's absolute tolerance (1 pA) and can come out
    # at or below zero: such samples hold no current to fit
    ok = i > 0
    return fit_column(pts[ok], i[ok], pk[ok], rel_floor=0.0, ln_i0_shift=shift[ok])
