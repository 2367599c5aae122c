"""cimloc.fields: one check per kind of field, raising the caller's error class with the field's name."""

from __future__ import annotations

import numpy as np
import pytest

from cimloc.cim.config import CimConfig, DACConfig
from cimloc.cim.errors import CimError
from cimloc.fields import check_choice, check_flag, check_int, check_number, field_name
from cimloc.localize.config import FilterError, KLDConfig, ResamplingConfig


def test_field_name():
    assert field_name("kld", "n_min") == "kld.n_min"
    assert field_name("", "columns") == "columns"


@pytest.mark.parametrize("error", [CimError, FilterError])
def test_each_check_raises_the_given_class_naming_the_field(error):
    cases = [
        (lambda: check_int(error, "s", "n", 2.0, 1, 4), "expected an integer in [1, 4], got 2.0"),
        (lambda: check_int(error, "s", "n", True, 0), "expected an integer in [0, inf], got True"),
        (lambda: check_int(error, "s", "n", 5, 1, 4), "expected an integer in [1, 4], got 5"),
        (lambda: check_number(error, "s", "n", "1"), "expected a number, got '1'"),
        (lambda: check_number(error, "s", "n", np.inf), "expected a finite number, got inf"),
        (lambda: check_number(error, "s", "n", 0.0, 0.0, lo_open=True), "expected a value > 0.0, got 0.0"),
        (lambda: check_number(error, "s", "n", -1, 0.0), "expected a value >= 0.0, got -1.0"),
        (lambda: check_number(error, "s", "n", 2, None, 1.0), "expected a value <= 1.0, got 2.0"),
        (lambda: check_flag(error, "s", "n", 1), "expected true or false, got 1"),
        (lambda: check_choice(error, "s", "n", "z", ("b", "a")), "expected one of ['a', 'b'], got 'z'"),
    ]
    for call, message in cases:
        with pytest.raises(error) as e:
            call()
        assert type(e.value) is error
        assert e.value.field == "s.n"
        assert message in str(e.value)


def test_good_values_pass():
    check_int(CimError, "", "n", np.int64(3), 1, 4)
    check_int(CimError, "", "n", 10**9, 1)
    check_number(CimError, "", "x", np.float32(0.5), 0.0, 1.0, lo_open=True)
    check_number(CimError, "", "x", 0, 0.0)
    check_flag(CimError, "", "b", np.bool_(True))
    check_choice(CimError, "", "c", "a", {"a": 1})


def test_both_configurations_give_the_same_message_for_the_same_mistake():
    with pytest.raises(CimError) as cim:
        DACConfig(bits=2.5)
    with pytest.raises(FilterError) as flt:
        KLDConfig(n_min=2.5)
    assert (cim.value.field, flt.value.field) == ("dac.bits", "kld.n_min")
    assert str(cim.value).endswith("got 2.5") and str(flt.value).endswith("got 2.5")
    assert "expected an integer in [1, 16]" in str(cim.value) and "expected an integer in [1, inf]" in str(flt.value)
    with pytest.raises(CimError, match=r"expected one of \['device', 'metres'\]") as e:
        CimConfig(width_mode="inches")
    assert e.value.field == "width_mode"
    with pytest.raises(FilterError, match="expected one of") as e:
        ResamplingConfig(method="nope")
    assert e.value.field == "resampling.method"
