"""The compiled direct paths against a NumPy/Python re-derivation (DAC -> the columns, eq. 10-11 or the
card's 3-D column table, one by one -> float32 sum -> TIA -> log-ADC of eq. 14) and against the
lookup-table path, and the out-of-range floor against a NumPy mask."""

from dataclasses import replace

import numpy as np
import pytest

from cimloc.cim.converters import dac_locate, dac_voltage, log_adc_code
from cimloc.cim.direct_kernels import direct_grid_kernel, direct_kernel, floor_outside_kernel
from cimloc.cim.evaluation import quantizer_args
from cimloc.cim.lookup import LookupTables
from cimloc.maps.hmg import gaussian_like_exponent

BOUNDS = np.array([[0.0, 0.0, 0.0], [2.0, 1.5, 1.0]])


@pytest.fixture(scope="module")
def arr(small_banked_array):
    """A small banked array (2 x 1 x 1 tiles, 6-bit DACs, device variability) of a 12-component map."""
    return small_banked_array(BOUNDS, 12, columns=60, map_seed=3, seed=1, overrides={"variability.sigma_vth_V": 0.01})


@pytest.fixture(scope="module")
def sided(arr):
    """The same columns as the separable sided eq. 10-11 model (the card's column fit) with its leakage floor."""
    return replace(arr.columns, grid=None, leak_A=np.full(arr.n_columns, arr.card.leak_A))


def _run_direct(arr, pts, col=None):
    K, N = pts.shape[:2]
    m, ro = arr.mapping, arr.readout
    col = arr.columns if col is None else col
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


def _run_grid(arr, pts):
    K, N = pts.shape[:2]
    m, col, ro = arr.mapping, arr.columns, arr.readout
    out = (np.empty((K, N), np.uint16), np.empty((K, N)), np.zeros(K, np.int64), np.empty(K, np.int64))
    direct_grid_kernel(
        pts,
        *quantizer_args(m),
        m.v_lo_V,
        m.lsb_V,
        col.grid,
        col.grid_base_V,
        col.grid_inv_step,
        col.leak_rel,
        col.i_ref_A,
        col.bank_start,
        *ro.kernel_args(),
        *out,
    )
    return out


def _dac(arr, p):
    m = arr.mapping
    t, c, clip = zip(*(dac_locate(p[a], m.lo_m[a], m.tile_m[a], int(m.tiles[a]), m.bits) for a in range(3)))
    return dac_voltage(np.array(c), m.v_lo_V, m.lsb_V), int(m.bank_index(np.array(t))), bool(np.any(clip))


def _code(arr, cur):
    ro = arr.readout
    return int(log_adc_code(cur * ro.tia_gain_ohm, ro.v_range_V, ro.code_efficiency, arr.config.adc.bits))


def _by_hand_grid(arr, p):
    """One point through the grid columns in Python: trilinear interpolation of each column's ln current in
    float64 (x, then y, then z), exp, float32 sum in the kernel's order."""
    col = arr.columns
    v, bank, clip = _dac(arr, p)
    m = col.grid.shape[1]
    acc = np.float32(0.0)
    for j in range(col.bank_start[bank], col.bank_start[bank + 1]):
        pos = (v - col.grid_base_V[j]) * col.grid_inv_step
        i = np.clip(np.floor(pos), 0, m - 2).astype(int)
        w = pos - i
        cube = col.grid[j, i[0] : i[0] + 2, i[1] : i[1] + 2, i[2] : i[2] + 2].astype(np.float64)
        cx = cube[0] + w[0] * (cube[1] - cube[0])
        cy = cx[0] + w[1] * (cx[1] - cx[0])
        ln = cy[0] + w[2] * (cy[1] - cy[0])
        acc = np.float32(acc + (np.float32(np.exp(ln)) + col.leak_rel[j]))
    cur = float(acc) * col.i_ref_A
    return _code(arr, cur), cur, clip


def _by_hand(arr, p, col):
    """One point through the array in Python: the same steps and the same float32 order as the kernel."""
    m, ro, adc = arr.mapping, arr.readout, arr.config.adc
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


def test_direct_kernel_is_the_column_model_step_by_step(arr, sided):
    rng = np.random.default_rng(7)
    pts = rng.uniform(BOUNDS[0] - 0.2, BOUNDS[1] + 0.2, (3, 40, 3))
    codes, cur, clipped, nonfinite = _run_direct(arr, pts, sided)
    assert nonfinite.tolist() == [0, 0, 0]
    for k in range(3):
        n_clip = 0
        for n in range(40):
            code, c, clip = _by_hand(arr, pts[k, n], sided)
            assert cur[k, n] == pytest.approx(c, rel=1e-6)
            assert codes[k, n] == code
            n_clip += clip
        assert clipped[k] == n_clip
    assert clipped.sum() > 0 and np.unique(codes).size > 10  # clipped inputs and a spread of codes are in the set


def test_direct_grid_kernel_is_trilinear_interpolation_step_by_step(arr):
    rng = np.random.default_rng(7)
    pts = rng.uniform(BOUNDS[0] - 0.2, BOUNDS[1] + 0.2, (3, 40, 3))
    codes, cur, clipped, nonfinite = _run_grid(arr, pts)
    assert nonfinite.tolist() == [0, 0, 0]
    card, col = arr.card, arr.columns
    for k in range(3):
        n_clip = 0
        for n in range(40):
            code, c, clip = _by_hand_grid(arr, pts[k, n])
            assert cur[k, n] == pytest.approx(c, rel=1e-6)
            assert codes[k, n] == code
            n_clip += clip
            # and the card's own float64 interpolation of its table, for the bank's columns
            v, bank, _ = _dac(arr, pts[k, n])
            sl = slice(col.bank_start[bank], col.bank_start[bank + 1])
            ln = card.column_log_current(
                np.broadcast_to(v, (sl.stop - sl.start, 1, 3)),
                col.grid_shift_V[sl],
                col.grid_offset_V[sl],
                col.grid_ln_shift[sl],
            )
            assert cur[k, n] == pytest.approx(np.exp(ln).sum(), rel=1e-5)
        assert clipped[k] == n_clip
    assert clipped.sum() > 0 and np.unique(codes).size > 10


@pytest.mark.parametrize("model", ["grid", "sided"])
def test_direct_kernel_equals_the_lookup_tables_bit_for_bit_and_counts_non_finite_points(arr, sided, model):
    rng = np.random.default_rng(8)
    pts = rng.uniform(BOUNDS[0] - 0.3, BOUNDS[1] + 0.3, (8, 300, 3)).astype(np.float32)
    if model == "grid":
        run, lookup = _run_grid, arr.lookup
    else:
        lookup = LookupTables(arr.mapping, sided, arr.readout, arr.config.adc.bits, arr.config.lut.max_MiB)

        def run(arr, p):
            return _run_direct(arr, p, sided)

    codes, _, clipped, nonfinite = run(arr, pts)
    lut = lookup.evaluate(pts, return_codes=True)
    np.testing.assert_array_equal(codes, lut.codes)
    np.testing.assert_array_equal(clipped, lut.dac_clipped)
    assert lookup.n_built == 2
    pts[2, 5, 1] = np.nan
    pts[2, 9, 0] = np.inf
    pts[6, 0, 2] = -np.inf
    nonfinite = run(arr, pts)[3]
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
