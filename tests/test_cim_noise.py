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


def _noisy_array(seed, enabled=True):
    from types import SimpleNamespace

    from cimloc.cim import device_widths_m, program_array
    from cimloc.device.card import load_default_card

    card = load_default_card("nom")
    # a 16-bit log-ADC: the current noise spans codes, above the floor's quantization
    cfg = load_preset("fgcim45").with_overrides({"noise.enabled": enabled, "columns": 64, "adc.bits": 16})
    b = np.array([[0.0, 0.0, 0.0], [2.0, 2.0, 1.0]])
    s, a = device_widths_m(card, b, cfg)
    means = np.array([[0.5, 0.5, 0.5], [1.2, 1.0, 0.2], [1.6, 1.5, 0.7]])
    hm = SimpleNamespace(
        means_=means,
        weights_=np.full(3, 1 / 3),
        sigma_=np.asarray(s),
        alpha_=np.asarray(a),
        log_norm_=np.zeros(3),
        bounds_=b,
        width_mode_="device",
    )
    return program_array(hm, card, cfg, seed=seed)


def test_read_noise_in_the_evaluation_is_seeded_and_as_large_as_the_formula():
    from cimloc.cim import CimError

    pts = np.random.default_rng(4).uniform([0, 0, 0], [2, 2, 1], (6, 300, 3))
    quiet = _noisy_array(0, enabled=False)
    assert not quiet.read_noise
    a, b, c = _noisy_array(0), _noisy_array(0), _noisy_array(1)
    seq_a = [a.log_likelihood(pts, out_of_range="floor") for _ in range(3)]
    seq_b = [b.log_likelihood(pts, out_of_range="floor") for _ in range(3)]
    for x, y in zip(seq_a, seq_b):
        np.testing.assert_array_equal(x, y)  # same seed, same frames: the same numbers
    assert not np.array_equal(seq_a[0], seq_a[1])  # a fresh draw every conversion
    clean = quiet.evaluate(pts, path="direct")
    noisy = c.evaluate(pts, path="auto")
    assert noisy.path == "direct" and not np.array_equal(noisy.codes, clean.codes)
    with pytest.raises(CimError, match="noiseless"):
        c.evaluate(pts, path="lut")
    # one point converted 4000 times: the code spread by hand from the current at the TIA,
    # sqrt(2 q I B + 4 k T B / R) / I in nats times 2^N / ln C codes per nat, and the ADC's own
    # error in quadrature
    q, k = 1.602176634e-19, 1.380649e-23
    p1 = np.tile(np.array([[0.55, 0.5, 0.45]]), (4000, 1))[None]
    i = float(c.evaluate(p1[:, :1], path="direct").currents_A[0, 0])  # the noiseless current
    cfg = c.config
    B, R = noise_bandwidth_Hz(cfg), c.tia_gain_ohm
    sig_nats = math.sqrt(2 * q * i * B + 4 * k * 300.15 * B / R) / i
    expect = math.hypot(cfg.adc.levels / math.log(cfg.adc.code_efficiency) * sig_nats, cfg.noise.adc_sigma_lsb)
    codes = c.evaluate(p1, path="direct").codes.astype(float)
    # the floor of eq. 14 adds 1/12 LSB^2 of quantization
    assert expect > 1.0 and codes.std() == pytest.approx(math.sqrt(expect**2 + 1 / 12), rel=0.1)


def test_the_cim_backend_falls_back_from_the_tables_with_read_noise():
    from cimloc.localize.backends import CimLikelihood

    arr = _noisy_array(0)
    be = CimLikelihood(arr, out_of_range="floor")
    pts = np.random.default_rng(5).uniform([0, 0, 0], [2, 2, 1], (4, 50, 3)).astype(np.float32)
    ll = be.log_likelihood(pts)
    assert ll.shape == (4,) and np.all(np.isfinite(ll))
    assert be.compiled_log_likelihood() is None  # the compiled table kernel has no noise
