"""cimloc.cim.noise: shot and thermal noise at the TIA and the log-ADC's error, against hand calculations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cimloc.cim import load_preset
from cimloc.cim.noise import current_noise_A, noise_bandwidth_Hz, noise_log10, settling_bandwidth_Hz


def test_noise_formulas_by_hand():
    q, k = 1.602176634e-19, 1.380649e-23
    # 1 uA into a 100 kohm TIA over 25 MHz at 300.15 K
    B, R, i = 25e6, 1e5, 1e-6
    shot = 2 * q * i * B  # 8.01e-18 A^2
    thermal = 4 * k * 300.15 * B / R  # 4.14e-18 A^2
    assert current_noise_A(i, R, B, 27.0) == pytest.approx(math.sqrt(shot + thermal), rel=1e-12)
    assert current_noise_A(i, R, B, 27.0) == pytest.approx(3.486e-9, rel=1e-3)
    assert noise_log10(i, R, B) == pytest.approx(3.486e-9 / (1e-6 * math.log(10)), rel=1e-3)
    # a single pole settling to 1 % in t: tau = t / ln 100, B = 1 / (4 tau)
    assert settling_bandwidth_Hz(46e-9) == pytest.approx(math.log(100) / (4 * 46e-9))
    from cimloc.cim.frame_cost import pixel_latency_ns
    from cimloc.device.card import load_default_card

    cfg = load_preset("fgcim45")
    t_adc = pixel_latency_ns(cfg, load_default_card("nom"))["log_adc"] * 1e-9
    assert noise_bandwidth_Hz(cfg) == pytest.approx(settling_bandwidth_Hz(t_adc))
    assert noise_bandwidth_Hz(cfg.with_overrides({"noise.bandwidth_Hz": 1e6})) == 1e6


def test_noisy_codes_spread_as_the_noise_says():
    from types import SimpleNamespace

    from cimloc.cim.converters import log_adc_code_nb
    from cimloc.cim.evaluation import Readout
    from cimloc.cim.noise import noisy_codes

    cfg = load_preset("fgcim45").with_overrides({"noise.adc_sigma_lsb": 0.0, "adc.bits": 16})
    readout = Readout.of(cfg.adc, 1e5)
    arr = SimpleNamespace(config=cfg, readout=readout, tia_gain_ohm=1e5)
    i = np.full(20000, 2e-7)
    codes = noisy_codes(i, arr, np.random.default_rng(0)).astype(float)
    ideal = log_adc_code_nb(2e-7 * 1e5, *readout.kernel_args()[1:])
    # eq. 14: d code / d ln I = 2^N / ln C, so the code spread is that times sigma_I / I
    sig_rel = current_noise_A(2e-7, 1e5, noise_bandwidth_Hz(cfg)) / 2e-7
    expect = readout.levels / math.log(cfg.adc.code_efficiency) * sig_rel
    assert codes.std() == pytest.approx(expect, rel=0.05)
    assert abs(codes.mean() - ideal) < 1.0  # unbiased to within a code
    # the ADC's own error adds in quadrature
    cfg2 = cfg.with_overrides({"noise.adc_sigma_lsb": 20.0})
    arr2 = SimpleNamespace(config=cfg2, readout=readout, tia_gain_ohm=1e5)
    c2 = noisy_codes(i, arr2, np.random.default_rng(0)).astype(float)
    assert c2.std() == pytest.approx(math.hypot(expect, 20.0), rel=0.05)
