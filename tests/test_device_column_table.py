"""cimloc.device.column_table: the format-4 column model (ln I on a grid of input offsets, quartic in the shifts)."""

import base64
import json
import lzma
import zlib

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from cimloc.device.column_table import (
    TABLE_QUANTUM,
    TABLE_TERMS,
    ColumnTable,
    quantize_ln_i,
    table_coefficients,
    table_features,
    table_shifts,
    trilinear,
)
from cimloc.device.errors import DeviceInputError
from cimloc.errors import FormatError


@pytest.fixture(scope="module")
def cards():
    from cimloc.device.card import load_default_card

    return {c: load_default_card(c) for c in ("nom", "ff", "ss")}


def _table(n=6, seed=0):
    rng = np.random.default_rng(seed)
    D = table_shifts()
    coef = rng.normal(size=(len(TABLE_TERMS), n, n, n))
    ln_i = np.tensordot(table_features(D), coef, axes=(1, 0)) - 20.0
    return ColumnTable(-0.5, 0.4, D, quantize_ln_i(ln_i), 1e-12), coef


def test_trilinear_is_scipys_linear_grid_interpolation():
    rng = np.random.default_rng(1)
    lin = -0.5 + 0.05 * np.arange(9)
    T = rng.normal(size=(9, 9, 9))
    u = rng.uniform(lin[0], lin[-1], (200, 3))
    ref = RegularGridInterpolator((lin, lin, lin), T, method="linear")(u)
    np.testing.assert_allclose(trilinear(T, lin[0], 0.05, u), ref, rtol=0, atol=1e-12)
    # beyond the grid the outermost cells extrapolate linearly (scipy's fill_value=None)
    out = np.array([[-0.6, 0.0, 0.1], [0.0, -0.52, 0.0]])
    ref_out = RegularGridInterpolator((lin, lin, lin), T, bounds_error=False, fill_value=None)(out)
    np.testing.assert_allclose(trilinear(T, lin[0], 0.05, out), ref_out, rtol=0, atol=1e-12)


def test_the_tables_reproduce_every_sampled_shift_and_a_quartic_between():
    t, coef = _table()
    for k, D in enumerate(t.shifts_V):
        np.testing.assert_allclose(t.combined(D), t.ln_i[k], rtol=0, atol=1e-9)
    # the shifts fix the 13 terms: a quartic in one shift at a time comes back from its samples
    np.testing.assert_allclose(table_coefficients(t.shifts_V, t.ln_i), t.coefficients, atol=0)
    D = np.array([0.13, -0.31, 0.07])
    by_hand = sum(D[0] ** a * D[1] ** b * D[2] ** c * coef[i] for i, (a, b, c) in enumerate(TABLE_TERMS)) - 20.0
    np.testing.assert_allclose(t.combined(D), by_hand, atol=0.02)  # the samples' 1/256 nat rounding, amplified


def test_log_current_reads_the_grid_at_the_offset():
    t, _ = _table()
    rng = np.random.default_rng(2)
    D = np.array([[0.1, -0.2, 0.05], [0.0, 0.3, -0.1]])
    off = D + np.array([[0.002, -0.001, 0.0], [0.0, 0.0, 0.003]])
    v = rng.uniform(0.0, 1.0, (2, 5, 3))
    got = t.log_current(v, D, off)
    for c in range(2):
        np.testing.assert_allclose(got[c], trilinear(t.combined(D[c]), t.lo_V, t.step_V, v[c] - off[c]))
    np.testing.assert_allclose(t.log_current(v, D), np.stack([t.log_current(v[c], D[c]) for c in range(2)]))


def test_json_round_trip_is_exact_and_compact():
    t, _ = _table(n=9)
    d = json.loads(json.dumps(t.to_dict()))
    back = ColumnTable.from_dict(d)
    np.testing.assert_array_equal(back.ln_i, t.ln_i)
    np.testing.assert_array_equal(back.shifts_V, t.shifts_V)
    assert (back.lo_V, back.step_V, back.floor_A, back.n) == (t.lo_V, t.step_V, t.floor_A, 9)
    assert d["terms"] == [list(x) for x in TABLE_TERMS]
    assert (d["dtype"], d["quantum"], d["encoding"]) == ("<i2", 1 / 256, "delta3+lzma+base64")
    # by hand: int16 quanta, differenced along u_Z, xz, base64
    q = np.cumsum(np.frombuffer(lzma.decompress(base64.b64decode(d["ln_i"])), "<i2").reshape(t.ln_i.shape), axis=-1)
    np.testing.assert_array_equal(q / 256, t.ln_i)
    assert back.to_dict() == d


def test_the_stored_quantum_is_what_the_samples_are_rounded_to():
    ln_i = np.array([-20.0, -20.0 + 1 / 512 - 1e-9, -20.0 - 3 / 512 - 1e-9, -12.2, -27.63])
    q = quantize_ln_i(ln_i)
    want = [-20.0, -20.0, -20.0 - 2 / 256, round(-12.2 * 256) / 256, round(-27.63 * 256) / 256]
    np.testing.assert_array_equal(q, want)
    assert np.abs(q - ln_i).max() <= TABLE_QUANTUM / 2
    t, _ = _table(n=3)
    off = ColumnTable(t.lo_V, t.step_V, t.shifts_V, t.ln_i + np.float32(1 / 1024), t.floor_A)
    with pytest.raises(DeviceInputError, match="quantize_ln_i"):
        off.to_dict()  # it could not store them exactly


def test_the_first_format_4_encoding_float16_in_zlib_is_still_read():
    t, _ = _table(n=5)
    d = t.to_dict()
    old = {k: v for k, v in d.items() if k != "quantum"}
    f16 = np.ascontiguousarray(t.ln_i, dtype="<f2")
    old.update(dtype="<f2", encoding="zlib+base64", ln_i=base64.b64encode(zlib.compress(f16.tobytes(), 9)).decode())
    back = ColumnTable.from_dict(json.loads(json.dumps(old)))
    np.testing.assert_array_equal(back.ln_i, f16.astype(np.float32))
    # float16 of ln I below -4 is a multiple of 1/128 nat: written again in the new encoding, exactly
    np.testing.assert_array_equal(ColumnTable.from_dict(back.to_dict()).ln_i, back.ln_i)


def _xz_of_garbage(d):
    d["ln_i"] = base64.b64encode(b"not xz data at all").decode()


def _bytes_short(d):
    raw = lzma.decompress(base64.b64decode(d["ln_i"]))
    d["ln_i"] = base64.b64encode(lzma.compress(raw[:-2])).decode()


@pytest.mark.parametrize(
    "change, field",
    [
        (lambda d: d.pop("ln_i"), "column_table.ln_i"),
        (lambda d: d.update(ln_i="not base64!"), "column_table.ln_i"),
        (lambda d: d.update(n=10), "column_table.ln_i"),
        (lambda d: d.update(terms=[[0, 0, 0]]), "column_table.terms"),
        (lambda d: d.update(step_V=0.0), "column_table.step_V"),
        (lambda d: d.update(shifts_V=[[0.0, 0.0, 0.0]] * 13), "column_table.shifts_V"),
        (lambda d: d.update(shifts_V=[[0.0, 0.0]]), "column_table.shifts_V"),
        (lambda d: d.update(dtype="<f8"), "column_table.dtype"),
        (lambda d: d.update(dtype="<f2"), "column_table.dtype"),
        (lambda d: d.update(encoding="delta3+bz2+base64"), "column_table.encoding"),
        (lambda d: d.pop("quantum"), "column_table.quantum"),
        (lambda d: d.update(quantum=0.0), "column_table.quantum"),
        (_xz_of_garbage, "column_table.ln_i"),
        (_bytes_short, "column_table.ln_i"),
        (lambda d: d.update(encoding="zlib+base64", dtype="<f2"), "column_table.ln_i"),
    ],
)
def test_a_malformed_table_is_refused_by_field(change, field):
    t, _ = _table(n=4)
    d = t.to_dict()
    change(d)
    with pytest.raises(FormatError) as exc:
        ColumnTable.from_dict(d, path="card.json")
    msg = str(exc.value)
    assert f"field '{field}'" in msg and "card.json" in msg and "\n" not in msg


def test_shipped_tables_against_the_cards_own_programmed_columns(cards):
    # curves.column_samples: 24 programmed columns x 100 points that the tables are not made from
    for card in cards.values():  # every shipped card is format 4
        cs = card.curves["column_samples"]
        v, i, D = (np.asarray(cs[k], dtype=float) for k in ("v_V", "i_A", "d_V"))
        ok = i > 0
        err = (card.column_table.log_current(v, D) - np.log(np.where(ok, i, 1.0)))[ok] / np.log(10.0)
        rms = float(np.sqrt(np.mean(err**2)))
        assert rms == pytest.approx(card.fits["column_table"]["rms_log10"], abs=1e-9)
        assert rms < 0.1


def test_measured_samples_are_ngspices_current_at_the_shifted_points():
    from cimloc.device.column_table import measure_column_table
    from cimloc.device.columns import column_currents
    from cimloc.device.spice import InverterSpec

    spec = InverterSpec(corner="nom")
    t = measure_column_table(spec, lo_V=0.2, step_V=0.3, n=3)  # a 3 x 3 x 3 grid, the 13 shifts
    lin = 0.2 + 0.3 * np.arange(3)
    rng = np.random.default_rng(4)
    for k, (i, j, l) in zip(rng.choice(13, 4, replace=False), rng.integers(0, 3, (4, 3))):
        D = t.shifts_V[k]
        # an operating point of its own: the column programmed by D (delvto = +D on both transistors
        # of each input) at V = u + D
        ref = column_currents(spec, np.concatenate([D, D])[None], (np.array([lin[i], lin[j], lin[l]]) + D)[None, None])
        want = np.log(max(ref[0, 0], t.floor_A))
        assert t.ln_i[k, i, j, l] == pytest.approx(want, abs=TABLE_QUANTUM / 2 + 1e-6)  # stored quantum
        assert t.log_current(np.array([[lin[i], lin[j], lin[l]]]) + D, D)[0] == pytest.approx(t.ln_i[k, i, j, l])


def test_adding_the_table_to_a_card_is_the_table_step_of_characterize(cards):
    from dataclasses import replace

    from cimloc.device.characterize import add_column_table
    from cimloc.device.column_table import TABLE_ANALYSIS, sample_errors

    nom = cards["nom"]
    old = replace(nom, column_table=None, fits={k: v for k, v in nom.fits.items() if k != "column_table"})
    assert old.to_dict()["format_version"] == 3
    new = add_column_table(old, nom.column_table)
    assert new.to_dict()["format_version"] == 4 and new.column_table is nom.column_table
    assert new.fits["column_table"] == sample_errors(nom.column_table, nom.curves["column_samples"])
    for k, v in nom.fits["column_table"].items():  # what characterize stored
        assert new.fits["column_table"][k] == (v if isinstance(v, str) else pytest.approx(v, rel=1e-12))
    assert new.meta["column_table"] == TABLE_ANALYSIS == nom.meta["column_table"]
    assert {k: v for k, v in new.fits.items() if k != "column_table"} == old.fits  # the rest stays
