"""The compiled direct path against a NumPy/Python re-derivation (DAC -> eq. 10-11 column by column
-> float32 sum -> TIA -> log-ADC of eq. 14) and against the lookup-table path, and the out-of-range
floor against a NumPy mask."""

import numpy as np
import pytest

from cimloc.cim.converters import dac_locate, dac_voltage, log_adc_code
from cimloc.cim.direct_kernels import direct_kernel, floor_outside_kernel
from cimloc.cim.evaluation import quantizer_args
from cimloc.maps.hmg import gaussian_like_exponent

BOUNDS = np.array([[0.0, 0.0, 0.0], [2.0, 1.5, 1.0]])


@pytest.fixture(scope="module")
def arr(small_banked_array):
    """A small banked array (2 x 1 x 1 tiles, 6-bit DACs, device variability) of a 12-component map."""
    return small_banked_array(BOUNDS, 12, columns=60, map_seed=3, seed=1, overrides={"variability.sigma_vth_V": 0.01})


def _run_direct(arr, pts):
    K, N = pts.shape[:2]
    m, col, ro = arr.mapping, arr.columns, arr.readout
    out = (np.empty((K, N), np.uint16), np.empty((K, N)), np.zeros(K, np.int64), np.empty(K, np.int64))
    direct_kernel(
        pts,
        *quantizer_args(m),
        m.v_lo_V,
        m.lsb_V,
        col.mu_V,
        col.sigma_V,
        col.sigma_hi,
        col.alpha_V,
        col.alpha_hi,
        col.i0_rel,
        col.leak_rel,
        col.i_ref_A,
        col.bank_start,
        *ro.kernel_args(),
        *out,
    )
    return out


def _by_hand(arr, p):
    """One point through the array in Python: the same steps and the same float32 order as the kernel."""
    m, col, ro, adc = arr.mapping, arr.columns, arr.readout, arr.config.adc
    t, c, clip = zip(*(dac_locate(p[a], m.lo_m[a], m.tile_m[a], int(m.tiles[a]), m.bits) for a in range(3)))
    v = dac_voltage(np.array(c), m.v_lo_V, m.lsb_V)
    bank = int(m.bank_index(np.array(t)))
    acc = np.float32(0.0)
    for j in range(col.bank_start[bank], col.bank_start[bank + 1]):
        d = v - col.mu_V[j]
        hi = d >= 0
        g = gaussian_like_exponent(
            d, np.where(hi, col.sigma_hi[j], col.sigma_V[j]), np.where(hi, col.alpha_hi[j], col.alpha_V[j])
        )
        f = np.exp(g).astype(np.float32)
        acc = np.float32(acc + (col.i0_rel[j] / ((f[0] + f[1]) + f[2]) + col.leak_rel[j]))
    cur = float(acc) * col.i_ref_A
    code = int(log_adc_code(cur * ro.tia_gain_ohm, ro.v_range_V, ro.code_efficiency, adc.bits))
    return code, cur, bool(np.any(clip))


def test_direct_kernel_is_the_column_model_step_by_step(arr):
    rng = np.random.default_rng(7)
    pts = rng.uniform(BOUNDS[0] - 0.2, BOUNDS[1] + 0.2, (3, 40, 3))
    codes, cur, clipped, nonfinite = _run_direct(arr, pts)
    assert nonfinite.tolist() == [0, 0, 0]
    for k in range(3):
        n_clip = 0
        for n in range(40):
            code, c, clip = _by_hand(arr, pts[k, n])
            assert cur[k, n] == pytest.approx(c, rel=1e-6)
            assert codes[k, n] == code
            n_clip += clip
        assert clipped[k] == n_clip
    assert clipped.sum() > 0 and np.unique(codes).size > 10  # clipped inputs and a spread of codes are in the set


def test_direct_kernel_equals_the_lookup_tables_bit_for_bit_and_counts_non_finite_points(arr):
    rng = np.random.default_rng(8)
    pts = rng.uniform(BOUNDS[0] - 0.3, BOUNDS[1] + 0.3, (8, 300, 3)).astype(np.float32)
    codes, _, clipped, nonfinite = _run_direct(arr, pts)
    lut = arr.evaluate(pts, path="lut", return_codes=True)
    np.testing.assert_array_equal(codes, lut.codes)
    np.testing.assert_array_equal(clipped, lut.dac_clipped)
    assert arr.lookup.n_built == 2
    pts[2, 5, 1] = np.nan
    pts[2, 9, 0] = np.inf
    pts[6, 0, 2] = -np.inf
    nonfinite = _run_direct(arr, pts)[3]
    assert nonfinite.tolist() == [0, 0, 2, 0, 0, 0, 1, 0]


def test_floor_outside_kernel_zeroes_points_outside_the_box_and_counts_the_rails():
    rng = np.random.default_rng(9)
    lo, hi = np.array([0.0, -1.0, 0.5]), np.array([1.0, 1.0, 2.0])
    pts = rng.uniform(lo - 0.5, hi + 0.5, (5, 400, 3))
    pts[0, 0] = hi  # on the faces: inside
    pts[0, 1] = lo
    top = 255
    codes = rng.integers(0, top + 1, (5, 400)).astype(np.uint16)
    codes[1, :20] = top
    outside = np.any((pts < lo) | (pts > hi), axis=-1)
    want = np.where(outside, 0, codes).astype(np.int64)
    code_sum, low, high = (np.empty(5, np.int64) for _ in range(3))
    floor_outside_kernel(pts, lo, hi, top, codes, code_sum, low, high)
    np.testing.assert_array_equal(codes, want)
    assert code_sum.tolist() == want.sum(axis=1).tolist()
    assert low.tolist() == (want == 0).sum(axis=1).tolist()
    assert high.tolist() == (want == top).sum(axis=1).tolist()
    assert 0 < outside.sum() < outside.size and codes[0, 0] == want[0, 0]
