"""DACs, TIA and the logarithmic ADC of eq. 14."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cimloc.cim import dac_locate, dac_voltage, log_adc_code, log_adc_level, tia_voltage
from cimloc.cim.converters import dac_locate_nb, log_adc_code_nb


def test_log_adc_eq14_codes_and_rails():
    C, vr, bits = 2.0**20, 1.0, 8
    # full scale -> top code; V_range / C -> code 0; geometric steps of C^(1/2^N) per code
    assert log_adc_code(vr, vr, C, bits) == 255
    assert log_adc_code(vr / C, vr, C, bits) == 0
    assert log_adc_code(vr / C / 10, vr, C, bits) == 0
    assert log_adc_code(10 * vr, vr, C, bits) == 255
    assert log_adc_code(0.0, vr, C, bits) == 0
    v = vr / C * C ** ((np.arange(256) + 0.5) / 256)
    np.testing.assert_array_equal(log_adc_code(v, vr, C, bits), np.arange(256))
    # the level is the bin middle: within half a step of ln V
    codes = log_adc_code(v, vr, C, bits)
    np.testing.assert_allclose(log_adc_level(codes, vr, C, bits), np.log(v), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(1e-9, 10.0), st.integers(4, 16))
def test_log_adc_numpy_equals_kernel_and_is_within_half_a_step(v, bits):
    C, vr = 1e6, 1.0
    q = int(log_adc_code(v, vr, C, bits))
    assert q == log_adc_code_nb(v, vr, 1.0 / math.log(C), 1 << bits)
    if vr / C < v < vr:
        step = math.log(C) / (1 << bits)
        assert abs(float(log_adc_level(q, vr, C, bits)) - math.log(v)) <= step / 2 + 1e-12


def test_dac_codes_clipping_and_tiles():
    t, c, k = dac_locate(np.array([-0.5, 0.0, 1.5, 3.0, 3.1]), 0.0, 3.0, 1, 8)
    np.testing.assert_array_equal(t, 0)
    np.testing.assert_array_equal(c, [0, 0, 128, 255, 255])
    np.testing.assert_array_equal(k, [True, False, False, False, True])
    # banked: 3 tiles of 1 m, the fine part spans each tile
    t, c, k = dac_locate(np.array([0.25, 1.0, 2.5, 2.999999]), 0.0, 1.0, 3, 8)
    np.testing.assert_array_equal(t, [0, 1, 2, 2])
    np.testing.assert_array_equal(c, [64, 0, 128, 255])
    np.testing.assert_allclose(dac_voltage([0, 255], 0.0, 1 / 255), [0.0, 1.0])
    assert tia_voltage(2e-6, 1e5) == pytest.approx(0.2)


@settings(max_examples=300, deadline=None)
@given(st.floats(-2.0, 8.0), st.integers(1, 5), st.integers(1, 16))
def test_dac_numpy_equals_kernel(x, tiles, bits):
    lo, tile = -0.5, 1.3
    t, c, k = dac_locate(x, lo, tile, tiles, bits)
    t2, c2, k2 = dac_locate_nb(x, lo, 1.0 / tile, tiles, (1 << bits) - 1)
    assert (int(t), int(c), bool(k)) == (t2, c2, bool(k2))
    assert 0 <= t2 < tiles and 0 <= c2 <= (1 << bits) - 1
    # the voltage is within half an LSB of the coordinate's position in its tile, unless clipped
    if not k2:
        u = (x - lo) / tile - t2
        assert abs(c2 / ((1 << bits) - 1) - u) <= 0.5 / ((1 << bits) - 1) + 1e-12
