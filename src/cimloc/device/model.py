"""Analytic models of the inverter's short-circuit current.

Two kinds:

- the paper's compact transistor-level model (eq. 6-9), a fast approximation calibrated
  to SPICE by :func:`cimloc.device.fit.fit_compact`;
- the column current of eq. 11 with a device card's ``I0, sigma, alpha``
  (:func:`hmg_log_current`), what the CIM emulator uses.  Eq. 10 and eq. 11 themselves
  live in :mod:`cimloc.maps.hmg` and are imported from there.

Voltages in V, currents in A, temperatures in degrees Celsius.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numba import njit, prange

from cimloc.device.errors import DeviceInputError
from cimloc.maps.hmg import log_hmg, log_hmg3_nb

BOLTZMANN_J_PER_K = 1.380649e-23
ELEMENTARY_CHARGE_C = 1.602176634e-19

__all__ = [
    "thermal_voltage",
    "drive_voltages",
    "saturation_currents",
    "vout_saturation",
    "near_peak_current",
    "subthreshold_current",
    "peak_voltage",
    "CompactParams",
    "compact_current",
    "hmg_log_current",
    "hmg_log_current_nb",
]


def thermal_voltage(temp_C: float = 27.0) -> float:
    """Thermal voltage ``V_T = k T / q`` (V) at ``temp_C`` (degrees Celsius); 25.85 mV at 27 C."""
    return BOLTZMANN_J_PER_K * (float(temp_C) + 273.15) / ELEMENTARY_CHARGE_C


def drive_voltages(v_in_V, vdd_V, vth_n_V, vth_p_V):
    """Drive voltages of eq. 6: ``V_dr,n = V_IN - V_TH,n`` and ``V_dr,p = VDD - V_IN - V_TH,p`` (V).

    ``V_TH,p`` is the PMOS threshold as a magnitude (positive).
    """
    v = np.asarray(v_in_V, dtype=float)
    return v - vth_n_V, vdd_V - v - vth_p_V


def saturation_currents(
    v_dr_n_V, v_dr_p_V, v_out_V, vdd_V, beta_n_A_per_V, beta_p_A_per_V, lambda_n_per_V=0.0, lambda_p_per_V=0.0
):
    """NMOS and PMOS saturation currents near the peak (eq. 6a, 6b), in A.

    ``I_N,SAT = beta_n V_dr,n (1 + lambda_n V_OUT)`` and
    ``I_P,SAT = beta_p V_dr,p (1 + lambda_p (VDD - V_OUT))``: velocity-saturated transistors,
    linear in their drive, with channel-length modulation ``lambda`` (1/V); ``beta`` in A/V.
    """
    i_n = beta_n_A_per_V * np.asarray(v_dr_n_V) * (1.0 + lambda_n_per_V * np.asarray(v_out_V))
    i_p = beta_p_A_per_V * np.asarray(v_dr_p_V) * (1.0 + lambda_p_per_V * (vdd_V - np.asarray(v_out_V)))
    return i_n, i_p


def vout_saturation(v_dr_n_V, v_dr_p_V, vdd_V, beta_n_A_per_V, beta_p_A_per_V, lambda_n_per_V, lambda_p_per_V):
    """Output voltage where the two saturation currents of eq. 6 are equal (eq. 7), in V.

    ``V_OUT = (beta_p V_dr,p (1 + lambda_p VDD) - beta_n V_dr,n) /
    (lambda_n beta_n V_dr,n + lambda_p beta_p V_dr,p)``; needs ``lambda > 0``.
    """
    vn, vp = np.asarray(v_dr_n_V, dtype=float), np.asarray(v_dr_p_V, dtype=float)
    num = beta_p_A_per_V * vp * (1.0 + lambda_p_per_V * vdd_V) - beta_n_A_per_V * vn
    den = lambda_n_per_V * beta_n_A_per_V * vn + lambda_p_per_V * beta_p_A_per_V * vp
    return num / den


def near_peak_current(v_dr_n_V, v_dr_p_V, beta_n_A_per_V):
    """Short-circuit current near the peak (eq. 8): ``beta_n V_dr,n V_dr,p / (V_dr,n + V_dr,p)`` (A).

    Eq. 6 and eq. 7 with ``beta_p = beta_n`` and negligible channel-length modulation.
    """
    vn, vp = np.asarray(v_dr_n_V, dtype=float), np.asarray(v_dr_p_V, dtype=float)
    return beta_n_A_per_V * vn * vp / (vn + vp)


def subthreshold_current(v_dr_V, i_leak_A, n_ideality, v_t_V):
    """Tail current (eq. 9): ``I_0 exp(V_dr / (n V_T))`` (A), ``I_0`` the current at ``V_dr = 0``."""
    return i_leak_A * np.exp(np.asarray(v_dr_V, dtype=float) / (n_ideality * v_t_V))


def peak_voltage(vdd_V, vth_n_V, vth_p_V):
    """Input voltage of the peak, where ``V_dr,n = V_dr,p``: ``(VDD + V_TH,n - V_TH,p) / 2`` (V).

    Programming ``V_TH,n + D``, ``V_TH,p - D`` moves it by exactly D (text after eq. 8).
    """
    return 0.5 * (vdd_V + vth_n_V - vth_p_V)


@dataclass(frozen=True)
class CompactParams:
    """Parameters of the compact model (eq. 6-9) for one swept input.

    Attributes
    ----------
    vdd_V : float
        Supply (V).
    vth_n_V, vth_p_V : float
        Effective NMOS threshold and PMOS threshold magnitude (V), including the series
        transistors of the other two inputs.
    beta_A_per_V : float
        Transconductance coefficient of eq. 6, ``beta_p = beta_n`` (A/V).
    n_ideality : float
        Subthreshold ideality factor of eq. 9.
    temp_C : float
        Temperature (degrees Celsius) of ``V_T``.
    """

    vdd_V: float
    vth_n_V: float
    vth_p_V: float
    beta_A_per_V: float
    n_ideality: float
    temp_C: float = 27.0

    def to_dict(self) -> dict:
        """Plain-float dictionary (for JSON)."""
        return {k: float(v) for k, v in asdict(self).items()}

    def programmed(self, d_V: float) -> CompactParams:
        """The model after programming by D: ``V_TH,n + D``, ``V_TH,p - D``."""
        return CompactParams(
            self.vdd_V, self.vth_n_V + d_V, self.vth_p_V - d_V, self.beta_A_per_V, self.n_ideality, self.temp_C
        )


def compact_current(v_in_V, p: CompactParams):
    """Compact short-circuit current (A) of eq. 8 with drives that turn into eq. 9 below threshold.

    Each drive voltage of eq. 6 is replaced by ``n V_T ln(1 + exp(V_dr / (n V_T)))``, equal
    to ``V_dr`` in strong inversion and to ``n V_T exp(V_dr / (n V_T))`` below threshold.
    Then eq. 8 is quadratic about the peak (``V_dr,n = V_dr,p``) and, in each tail, reduces
    to eq. 9 with ``I_0 = beta n V_T``: the Gaussian-like shape that eq. 10 fits.

    Parameters
    ----------
    v_in_V : array_like
        Input voltage of the swept input (V).
    p : CompactParams
        Model parameters.
    """
    vt = thermal_voltage(p.temp_C) * p.n_ideality
    vn, vp = drive_voltages(v_in_V, p.vdd_V, p.vth_n_V, p.vth_p_V)
    return near_peak_current(vt * np.logaddexp(0.0, vn / vt), vt * np.logaddexp(0.0, vp / vt), p.beta_A_per_V)


def hmg_log_current(v_V, mu_V, i0_A: float, sigma_V: float, alpha_V: float):
    """ln of the column current of eq. 11, ``ln I0 + log_hmg(v, mu, sigma, alpha)`` (ln A).

    Parameters
    ----------
    v_V : array_like, shape (..., 3)
        Gate voltages V_X, V_Y, V_Z (V).
    mu_V : array_like, shape (..., 3)
        Programmed peak positions (V); broadcast against ``v_V``.
    i0_A, sigma_V, alpha_V : float
        The card's ``I0`` (A) and widths (V).
    """
    if not (i0_A > 0 and sigma_V > 0 and alpha_V >= 0):
        raise DeviceInputError(f"need I0 > 0, sigma > 0, alpha >= 0; got {i0_A}, {sigma_V}, {alpha_V}", field="i0_A")
    return np.log(i0_A) + log_hmg(v_V, mu_V, sigma_V, alpha_V)


@njit(cache=True, parallel=True)
def hmg_log_current_nb(v_V, mu_V, ln_i0, sigma_V, alpha_V):
    """Compiled :func:`hmg_log_current` for ``v_V`` (n, 3) and ``mu_V`` (n, 3), returning (n,) ln A."""
    n = v_V.shape[0]
    out = np.empty(n)
    for k in prange(n):
        out[k] = ln_i0 + log_hmg3_nb(
            v_V[k, 0] - mu_V[k, 0],
            v_V[k, 1] - mu_V[k, 1],
            v_V[k, 2] - mu_V[k, 2],
            sigma_V,
            sigma_V,
            sigma_V,
            alpha_V,
            alpha_V,
            alpha_V,
        )
    return out
