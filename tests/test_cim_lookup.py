"""The lookup tables: each entry is the direct path's code at that DAC code triple, tables are built
only for the banks the points touch, sized by hand, and refused with the field to change."""

import numpy as np
import pytest

from cimloc.cim import CimError
from cimloc.cim.lookup import MAX_TABLE_BITS, LookupTables

BOUNDS = np.array([[0.0, 0.0, 0.0], [2.0, 1.5, 1.0]])


@pytest.fixture(scope="module")
def make_array(small_banked_array):
    """The module's arrays: an 8-component map on the small banked array, 5-bit DACs unless told."""
    return lambda bits=5, **over: small_banked_array(
        BOUNDS, 8, columns=40, map_seed=5, seed=0, bits=bits, overrides=over
    )


@pytest.fixture(scope="module")
def arr(make_array):
    return make_array()


def test_each_table_entry_is_the_direct_code_at_its_dac_code_triple(arr):
    lut = arr.lookup
    assert isinstance(lut, LookupTables) and lut.n_banks == 2
    L = 1 << arr.mapping.bits
    m = arr.mapping
    assert lut.build([1]) == 1 and lut.n_built == 1 and lut.build([1]) == 0  # built once
    for bank in (0, 1):
        lut.build([bank])
        table = lut.codes(bank)
        assert table.shape == (L, L, L) and table.dtype == np.uint8  # 8-bit ADC codes take a byte
        c = np.stack(np.meshgrid(*(np.arange(L),) * 3, indexing="ij"), axis=-1).reshape(-1, 3)
        # the point each DAC code stands for; on bank 0's upper x face the next bank takes over
        x = m.tile_lo_m(bank) + c / (L - 1) * m.tile_m
        x = np.clip(x, m.lo_m, np.nextafter(m.hi_m, -np.inf))
        sel = arr.banks_of(x[None])[0] == bank
        direct = arr.evaluate(x[None][:, sel], path="direct").codes[0]
        np.testing.assert_array_equal(direct, table[tuple(c[sel].T)])
        assert sel.sum() > 0.9 * len(c) and np.unique(table).size > 5


def test_sizes_and_clear(arr):
    L = 1 << arr.mapping.bits
    assert arr.lookup.bytes_per_bank == L**3 * 1 == arr.table_bytes_per_bank
    arr.lookup.build()
    assert arr.lookup.n_built == 2
    arr.lookup.clear()
    assert arr.lookup.n_built == 0
    with pytest.raises(CimError) as e:
        arr.lookup.codes(0)
    assert e.value.field == "bank" and "build_tables([0])" in str(e.value)
    with pytest.raises(CimError, match="bank 5 is not built"):
        arr.lookup.codes(5)


def test_only_touched_banks_are_built_and_the_lookup_equals_the_direct_path(arr):
    arr.lookup.clear()
    rng = np.random.default_rng(2)
    pts = rng.uniform([0.0, 0.0, 0.0], [0.6, 1.5, 1.0], (4, 200, 3)).astype(np.float32)  # bank 0 only
    ev = arr.lookup.evaluate(pts, return_codes=True)
    assert arr.lookup.n_built == 1 and ev.path == "lut"
    direct = arr.evaluate(pts, path="direct")
    np.testing.assert_array_equal(ev.codes, direct.codes)
    np.testing.assert_array_equal(ev.code_sum, direct.codes.sum(axis=1))
    assert ev.adc_low.tolist() == (direct.codes == 0).sum(axis=1).tolist()
    # the floor policy in the lookup's own pass: outside the box reads 0
    pts[0, :10] = BOUNDS[1] + 0.5
    floored = arr.lookup.evaluate(pts, return_codes=True, floor=True)
    assert floored.codes[0, :10].tolist() == [0] * 10
    np.testing.assert_array_equal(floored.codes[:, 10:], arr.lookup.evaluate(pts, True).codes[:, 10:])
    assert arr.lookup.evaluate(pts, return_codes=False).codes is None


def test_caps_and_resolution_are_refused_with_the_field_to_change(make_array):
    small = make_array(bits=6, **{"lut.max_MiB": 0.2})  # a 6-bit table of 8-bit codes is 0.25 MiB
    with pytest.raises(CimError) as e:
        small.lookup.build([0])
    assert e.value.field == "lut.max_MiB" and "over the cap of 0.2 MiB" in str(e.value)
    assert small.lookup.kernel_params(floor=False) is None
    one = make_array(bits=6, **{"lut.max_MiB": 0.3})  # room for one of the two tables
    one.lookup.build([0])
    with pytest.raises(CimError, match="more banks than 1 tables"):
        one.lookup.build([1])
    assert one.lookup.kernel_params(floor=False) is None
    fine = make_array(bits=MAX_TABLE_BITS + 1)
    with pytest.raises(CimError) as e:
        fine.lookup.build()
    assert e.value.field == "dac.bits" and f"up to {MAX_TABLE_BITS} bits" in str(e.value)
