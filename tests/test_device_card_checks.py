"""The device card's field checks: every accepted value comes back as it is, and every refusal is a
FormatError (a CimlocError) whose message names the file and the field and says what was found."""

import numpy as np
import pytest

from cimloc.device.card_checks import Validator, check_format_version
from cimloc.device.column_fit import PEAK_POLY_TERMS
from cimloc.errors import CimlocError, FormatError

PATH = "cards/test.json"


def _refused(call, field, needle):
    with pytest.raises(FormatError) as e:
        call()
    assert isinstance(e.value, CimlocError)
    assert e.value.path == PATH and e.value.field == field
    msg = str(e.value)
    assert msg.startswith(f"{PATH}, field '{field}': ") and needle in msg
    return msg


def test_strings_and_numbers_are_returned_and_bad_ones_named():
    v = Validator({"name": "nom", "x": 3, "y": 0.0, "flag": True, "s": "", "big": float("inf")}, PATH)
    assert v.string("name") == "nom"
    assert v.number("x", lo=0) == 3.0 and isinstance(v.number("x"), float)
    assert v.number("y", lo=0.0, strict=False) == 0.0
    _refused(lambda: v.number("y", lo=0.0), "y", "expected a number > 0, got 0.0")
    assert v.number("x", lo=3, strict=False) == 3.0
    _refused(lambda: v.number("x", lo=3.5, strict=False), "x", ">= 3.5, got 3")
    _refused(lambda: v.number("flag"), "flag", "expected a finite number, got True")
    _refused(lambda: v.number("big"), "big", "got inf")
    _refused(lambda: v.number("name"), "name", "got 'nom'")
    _refused(lambda: v.string("s"), "s", "non-empty string, got ''")
    _refused(lambda: v.string("x"), "x", "non-empty string, got 3")
    _refused(lambda: v.string("absent"), "absent", "missing")


def test_arrays_are_checked_for_shape_finiteness_and_sign():
    v = Validator({"a": [[1, 2, 3]], "b": [1, 2], "c": [1.0, float("nan"), 2.0], "d": [1, 0, 2], "e": ["x", []]}, PATH)
    np.testing.assert_array_equal(v.array("a", (1, 3), positive=True), [[1.0, 2.0, 3.0]])
    _refused(lambda: v.array("b", (3,)), "b", "shape (3,), got shape (2,)")
    _refused(lambda: v.array("c", (3,)), "c", "finite numbers of shape (3,)")
    assert v.array("d", (3,)).tolist() == [1.0, 0.0, 2.0]
    _refused(lambda: v.array("d", (3,), positive=True), "d", "positive numbers, got [1.0, 0.0, 2.0]")
    _refused(lambda: v.array("e", (2,)), "e", "expected numbers of shape (2,)")


def test_the_peak_polynomial_needs_its_terms_and_coefficient_shapes():
    n = len(PEAK_POLY_TERMS)
    good = {
        "terms": [list(t) for t in PEAK_POLY_TERMS],
        "peak_coef": np.zeros((3, n)).tolist(),
        "ln_ipeak_coef": [0.0] * n,
    }
    assert Validator({"p": good}, PATH).peak_poly("p") is good
    _refused(lambda: Validator({"p": [1]}, PATH).peak_poly("p"), "p", "expected a JSON object, got list")
    _refused(lambda: Validator({"p": {**good, "terms": [[0, 0, 0]]}}, PATH).peak_poly("p"), "p", "terms [[0, 0, 0]]")
    bad = {**good, "peak_coef": np.zeros((3, n - 1)).tolist()}
    _refused(lambda: Validator({"p": bad}, PATH).peak_poly("p"), "peak_coef", f"shape (3, {n})")
    _refused(lambda: Validator({"p": {**good, "ln_ipeak_coef": None}}, PATH).peak_poly("p"), "ln_ipeak_coef", "")


def test_mappings_default_to_empty_and_curve_problems_name_their_entry():
    v = Validator({"m": {"k": 1}, "l": [1]}, PATH)
    assert v.mapping("m") == {"k": 1} and v.mapping("absent") == {}
    _refused(lambda: v.mapping("l"), "l", "expected a JSON object, got list")
    curves = {
        "ok": {"v": [0.0, 1.0], "i": [[1.0], [2.0]], "note": "text"},
        "flat": [1, 2],
        "nan": {"v": [0.0, float("nan")]},
        "words": {"v": ["a", "b"]},
    }
    assert list(Validator.curves_problems(curves)) == [
        ("flat", "expected an object of named lists, got list"),
        ("nan.v", "holds non-finite values"),
        ("words.v", "expected (nested) lists of numbers"),
    ]


def test_format_versions_name_what_an_old_card_lacks():
    v2 = ("column_model", "peak_3d")
    check_format_version({"format_version": 4}, PATH, 4, v2)  # the current version passes
    check_format_version({"format_version": 3}, PATH, 4, v2)  # read without a column table (its separable fit)
    for fv in (None, 0, 5, "3", 2.0):
        _refused(lambda fv=fv: check_format_version({"format_version": fv}, PATH, 4, v2), "format_version", f"{fv!r}")
    msg = _refused(lambda: check_format_version({"format_version": 1, "column_model": {}}, PATH, 4, v2), "peak_3d", "")
    assert "format version 1 card has no column model" in msg and "cimloc characterize" in msg
    _refused(lambda: check_format_version({"format_version": 1}, PATH, 4, v2), "column_model", "missing")
    msg = _refused(lambda: check_format_version({"format_version": 2}, PATH, 4, v2), "column_sigma_V", "symmetric")
    assert "format version 3 and later have one width per input and side" in msg
