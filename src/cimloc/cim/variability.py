"""Device-to-device threshold-voltage variability and its effect on each column (Fig. 11).

Every transistor of every physical column gets its own V_TH offset, drawn from
``N(0, sigma(V_TH)^2)``.  Through the device card's small-signal sensitivities, the six
offsets of a column (together with its programming error) move its three peak positions
and scale its peak current:

``mu_c = mu_c,nominal + dmu_dvth @ eps_c``,  ``ln I0_c = ln I0 + dlnI0_dvth . eps_c``

with ``dmu_dvth`` (3, 6) and ``dlnI0_dvth`` (6,) the card's sensitivities of the column's
3-D peak and its current to each transistor's threshold (``dpeak_dvth``,
``dlnIpeak_dvth``, measured in ngspice).  With ``sigma(V_TH) = 0`` the offsets are exactly
zero and the columns are exactly the nominal ones.
"""

from __future__ import annotations

import numpy as np

from cimloc.cim.errors import CimError

__all__ = ["sample_vth_offsets", "perturb_columns"]


def sample_vth_offsets(n_columns: int, sigma_vth_V: float, rng: np.random.Generator) -> np.ndarray:
    """V_TH offsets (V) of every transistor, shape (n_columns, 6), ``N(0, sigma_vth_V^2)``.

    The generator is always advanced by the same amount, so a seed gives the same offsets
    per unit of sigma whatever ``sigma_vth_V`` is (sweeps are paired).
    """
    if not (np.isfinite(sigma_vth_V) and sigma_vth_V >= 0):
        raise CimError(f"sigma(V_TH) must be finite and >= 0, got {sigma_vth_V}", field="variability.sigma_vth_V")
    return rng.standard_normal((int(n_columns), 6)) * float(sigma_vth_V)


def perturb_columns(mu_V, ln_i0, dvth_V, dmu_dvth, dlnI0_dvth):
    """Apply per-transistor V_TH offsets to columns through the card's sensitivities.

    Parameters
    ----------
    mu_V : array_like, shape (C, 3)
        Nominal peak positions (V).
    ln_i0 : float or array_like, shape (C,)
        Nominal ``ln I0`` (I0 in A).
    dvth_V : array_like, shape (C, 6)
        V_TH offsets per transistor (V), order ``MN_X .. MP_Z``.
    dmu_dvth : array_like, shape (3, 6)
        d(peak position of input a) / d(delvto of transistor t) (V/V).
    dlnI0_dvth : array_like, shape (6,)
        d ln(peak current) / d(delvto of transistor t) (1/V).

    Returns
    -------
    mu : numpy.ndarray, shape (C, 3)
    ln_i0 : numpy.ndarray, shape (C,)
    """
    dvth = np.asarray(dvth_V, dtype=np.float64)
    J = np.asarray(dmu_dvth, dtype=np.float64)
    k = np.asarray(dlnI0_dvth, dtype=np.float64)
    if J.shape != (3, 6) or k.shape != (6,):
        raise CimError(
            f"card sensitivities must be dmu_dvth (3, 6) and dlnI0_dvth (6,), got {J.shape} and {k.shape}",
            field="dmu_dvth",
        )
    mu = np.asarray(mu_V, dtype=np.float64) + dvth @ J.T
    ln = np.broadcast_to(np.asarray(ln_i0, dtype=np.float64), (dvth.shape[0],)) + dvth @ k
    return mu, ln
