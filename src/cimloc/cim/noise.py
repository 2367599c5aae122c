"""Read noise of a conversion: shot and thermal noise of the column current at the TIA, log-ADC errors.

The summed column current ``I`` reaches the TIA with

- shot noise, ``i_n^2 = 2 q I B`` (Schottky; the subthreshold stack current is a
  diffusion current, so its full shot noise is counted),
- the thermal noise of the feedback resistor ``R_f``, ``i_n^2 = 4 k T B / R_f``
  (Johnson-Nyquist), referred to the TIA's input,

in the TIA's noise bandwidth ``B``, and the log-ADC adds its own conversion error in LSB
(comparators and residue stages).  Parameters: :class:`cimloc.cim.config.ReadNoiseConfig`.
Both noise terms are white over ``B``; their sum is Gaussian to a very good approximation
at the currents of a column (many electrons per sample).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from cimloc.device.model import BOLTZMANN_J_PER_K, ELEMENTARY_CHARGE_C

__all__ = [
    "settling_bandwidth_Hz",
    "noise_bandwidth_Hz",
    "current_noise_A",
    "noise_log10",
    "noisy_codes",
    "with_read_noise",
]


def settling_bandwidth_Hz(t_settle_s: float, tol: float = 0.01) -> float:
    """Equivalent noise bandwidth (Hz) of a single pole that settles to ``tol`` within ``t_settle_s``.

    A pole of time constant ``tau`` settles to ``tol`` in ``tau ln(1 / tol)``, and its noise
    bandwidth is ``1 / (4 tau)``: ``B = ln(1 / tol) / (4 t)``.
    """
    return math.log(1.0 / tol) / (4.0 * float(t_settle_s))


def noise_bandwidth_Hz(config) -> float:
    """The TIA's noise bandwidth (Hz) of a :class:`~cimloc.cim.config.CimConfig`.

    ``config.noise.bandwidth_Hz``, or :func:`settling_bandwidth_Hz` of the log-ADC's
    conversion time (``adc.latency_ns``, or the one its stages give,
    :mod:`cimloc.cim.frame_cost`) when that is ``None``.
    """
    if config.noise.bandwidth_Hz is not None:
        return float(config.noise.bandwidth_Hz)
    from cimloc.cim.frame_cost import adc_conversion_ns

    return settling_bandwidth_Hz(adc_conversion_ns(config) * 1e-9)


def current_noise_A(i_A, tia_gain_ohm: float, bandwidth_Hz: float, temp_C: float = 27.0):
    """RMS input-referred noise current (A): ``sqrt(2 q I B + 4 k T B / R_f)``."""
    i = np.asarray(i_A, dtype=np.float64)
    kT = BOLTZMANN_J_PER_K * (float(temp_C) + 273.15)
    return np.sqrt(2.0 * ELEMENTARY_CHARGE_C * i * bandwidth_Hz + 4.0 * kT * bandwidth_Hz / float(tia_gain_ohm))


def noise_log10(i_A, tia_gain_ohm: float, bandwidth_Hz: float, temp_C: float = 27.0):
    """The current noise in decades at current ``I``, to first order: ``sigma_I / (I ln 10)``."""
    i = np.asarray(i_A, dtype=np.float64)
    return current_noise_A(i, tia_gain_ohm, bandwidth_Hz, temp_C) / (i * math.log(10.0))


def noisy_codes(currents_A, array, rng: np.random.Generator) -> np.ndarray:
    """ADC codes of summed currents ``currents_A`` (from the direct path) with read noise drawn from ``rng``.

    Adds the Gaussian current noise of :func:`current_noise_A` before the TIA and the
    log-ADC (eq. 14), then the ADC's own error of ``noise.adc_sigma_lsb`` LSB before its
    floor, clipped to the rails.  ``array`` is a
    :class:`~cimloc.cim.programmed.ProgrammedArray`.
    """
    cfg = array.config
    i = np.asarray(currents_A, dtype=np.float64)
    B = noise_bandwidth_Hz(cfg)
    sig = current_noise_A(i, array.tia_gain_ohm, B, cfg.noise.temp_C)
    noisy = i + sig * rng.standard_normal(i.shape)
    gain, v_range, inv_ln_c, levels = array.readout.kernel_args()
    with np.errstate(divide="ignore", invalid="ignore"):
        level = levels * (1.0 + np.log(noisy * gain / v_range) * inv_ln_c)  # eq. 14 before its floor
    level = np.where(noisy > 0.0, level, -np.inf) + cfg.noise.adc_sigma_lsb * rng.standard_normal(i.shape)
    return np.clip(np.floor(level), 0, levels - 1).astype(np.uint16)


def with_read_noise(ev, array, rng: np.random.Generator):
    """The direct path's evaluation ``ev`` with its codes drawn again with read noise (:func:`noisy_codes`).

    The code sums and the rail counts follow the noisy codes; the currents stay the noiseless ones.
    """
    codes = noisy_codes(ev.currents_A, array, rng)
    top = array.readout.top_code
    return replace(
        ev,
        codes=codes,
        code_sum=codes.sum(axis=1, dtype=np.int64),
        adc_low=(codes == 0).sum(axis=1),
        adc_high=(codes == top).sum(axis=1),
    )
