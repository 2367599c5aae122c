"""The finished array: log-likelihoods are the affine map of the ADC codes worked out by hand from
eq. 14 and the TIA, banks are selected by the tile arithmetic, policies and paths are checked, and the
array cannot be changed."""

import dataclasses
import math

import numpy as np
import pytest

from cimloc.cim import CimError
from cimloc.cim.programmed import ProgrammedArray

BOUNDS = np.array([[0.0, 0.0, 0.0], [2.0, 1.5, 1.0]])


@pytest.fixture(scope="module")
def arr(small_banked_array):
    return small_banked_array(BOUNDS, 8, columns=40, map_seed=6, seed=0)


@pytest.fixture(scope="module")
def pts():
    return np.random.default_rng(1).uniform(BOUNDS[0] - 0.2, BOUNDS[1] + 0.2, (5, 300, 3))


def test_log_likelihood_is_the_affine_map_of_the_codes_by_hand(arr, pts):
    adc = arr.config.adc
    a = math.log(adc.code_efficiency) / 2**adc.bits  # the log-ADC's step (eq. 14)
    # code 0 stands for the middle of its bin: ln V = ln V_range + (1/2 / 2^N - 1) ln C; V = R I
    b = math.log(adc.v_range_V) + (0.5 / 2**adc.bits - 1) * math.log(adc.code_efficiency)
    b += -math.log(arr.tia_gain_ohm) + arr.ln_density_offset
    assert arr.nats_per_code == pytest.approx(a, rel=1e-15)
    assert arr.nats_offset == pytest.approx(b, rel=1e-13)
    ev = arr.evaluate(pts, path="direct")
    np.testing.assert_allclose(arr.log_likelihood(pts, "direct"), ev.code_sum * a + 300 * b, rtol=1e-13)
    np.testing.assert_allclose(arr.pixel_log_likelihood(pts), ev.codes * a + b, rtol=1e-13)
    np.testing.assert_allclose(arr.log_likelihood(pts, "lut"), arr.log_likelihood(pts, "direct"), rtol=0)
    # the analog value lies in the code's bin: within half a step of the code's level, where not clipped
    analog = arr.analog_log_likelihood(pts)
    inner = (ev.codes > 0) & (ev.codes < arr.readout.top_code)
    assert inner.mean() > 0.5
    assert np.all(np.abs(analog - (ev.codes * a + b))[inner] <= a / 2 + 1e-9)


def test_banks_of_is_the_tile_arithmetic(arr, pts):
    m = arr.mapping
    t = np.clip(np.floor((pts - m.lo_m) / m.tile_m), 0, m.tiles - 1).astype(int)
    want = (t[..., 0] * m.tiles[1] + t[..., 1]) * m.tiles[2] + t[..., 2]
    np.testing.assert_array_equal(arr.banks_of(pts), want)
    assert set(np.unique(want)) == {0, 1} and arr.n_banks == 2
    assert arr.bank_columns.sum() == arr.n_columns == arr.bank_start[-1]


def test_the_floor_policy_reads_zero_outside_the_box_on_both_paths(arr, pts):
    outside = np.any((pts < arr.mapping.lo_m) | (pts > arr.mapping.hi_m), axis=-1)
    assert 0 < outside.sum() < outside.size
    clip = arr.evaluate(pts, path="direct").codes
    for path in ("direct", "lut"):
        ev = arr.evaluate(pts, path=path, return_codes=True, out_of_range="floor")
        np.testing.assert_array_equal(ev.codes, np.where(outside, 0, clip))
        assert ev.code_sum.tolist() == np.where(outside, 0, clip).sum(axis=1).tolist()


def test_bad_paths_and_policies_name_their_field_and_the_array_is_frozen(arr, pts):
    with pytest.raises(CimError) as e:
        arr.evaluate(pts, path="fast")
    assert e.value.field == "path"
    with pytest.raises(CimError) as e:
        arr.evaluate(pts, out_of_range="wrap")
    assert e.value.field == "out_of_range"
    assert isinstance(arr, ProgrammedArray) and not arr.read_noise
    with pytest.raises(dataclasses.FrozenInstanceError):
        arr.config = None
    s = arr.summary()
    assert s["banks"] == 2 and s["physical_columns"] == arr.n_columns
    assert s["dac_scale_V_per_m"] == pytest.approx(
        ((arr.mapping.v_hi_V - arr.mapping.v_lo_V) / arr.mapping.tile_m).tolist(), rel=1e-15
    )
