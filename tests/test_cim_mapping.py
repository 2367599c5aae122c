"""cimloc.cim.mapping: the DAC mapping worked out by hand, bank indices, and widths in metres from the card's."""

from __future__ import annotations

import numpy as np
import pytest

from cimloc.cim.config import CimConfig
from cimloc.cim.errors import CimError
from cimloc.cim.mapping import dac_mapping, device_scale_V_per_m, device_widths_m
from cimloc.maps.hmg import gaussian_like_exponent

BOUNDS = np.array([[-1.0, 0.0, 0.5], [3.0, 2.0, 1.5]])  # a 4 x 2 x 1 m box


def test_the_box_fills_the_dac_range():
    cfg = CimConfig().with_overrides({"dac.v_lo_V": 0.2, "dac.v_hi_V": 1.0, "dac.bits": 6})
    m = dac_mapping(BOUNDS, cfg)
    assert m.n_banks == 1 and m.tiles.tolist() == [1, 1, 1]
    assert m.scale_V_per_m == pytest.approx([0.8 / 4, 0.8 / 2, 0.8 / 1])
    assert m.lsb_V == pytest.approx(0.8 / 63)
    assert m.to_voltage(BOUNDS[0]) == pytest.approx([0.2] * 3)
    assert m.to_voltage(BOUNDS[1]) == pytest.approx([1.0] * 3)
    assert m.to_voltage([1.0, 1.0, 1.0]) == pytest.approx([0.2 + 0.2 * 2, 0.2 + 0.4, 0.2 + 0.8 * 0.5])


def test_banked_tiles_each_fill_the_range_and_index_in_c_order():
    cfg = CimConfig().with_overrides({"banking.enabled": True, "banking.tiles": (4, 2, 1)})
    m = dac_mapping(BOUNDS, cfg)
    assert m.n_banks == 8 and m.tile_m == pytest.approx([1.0, 1.0, 1.0])
    assert np.allclose(m.hi_m, BOUNDS[1])
    span = cfg.dac.v_hi_V - cfg.dac.v_lo_V
    assert m.scale_V_per_m == pytest.approx([span] * 3)
    for b in range(m.n_banks):
        t = m.tile_of_bank(b)
        assert m.bank_index(t) == b == (t[0] * 2 + t[1]) * 1 + t[2]
        lo = m.tile_lo_m(b)
        assert m.to_voltage(lo, b) == pytest.approx([cfg.dac.v_lo_V] * 3)
        assert m.to_voltage(lo + m.tile_m, b) == pytest.approx([cfg.dac.v_hi_V] * 3)
    # the banked scale is the one a banked map must be fitted for
    assert device_scale_V_per_m(BOUNDS, cfg) == pytest.approx(m.scale_V_per_m)


def test_device_widths_give_the_same_eq10_in_metres_as_the_card_in_volts():
    from cimloc.device.card import load_default_card

    card = load_default_card()
    cfg = CimConfig()
    s = device_scale_V_per_m(BOUNDS, cfg)
    sigma_m, alpha_m = device_widths_m(card, BOUNDS, cfg)
    assert sigma_m == pytest.approx(card.sigma_V / s) and alpha_m == pytest.approx(card.alpha_V / s)
    d_m = np.array([0.01, 0.1, 0.3])
    assert gaussian_like_exponent(d_m, sigma_m, alpha_m) == pytest.approx(
        gaussian_like_exponent(s * d_m, card.sigma_V, card.alpha_V), rel=1e-12
    )


@pytest.mark.parametrize("bounds", [np.zeros((2, 3)), np.ones((3, 3)), np.array([[0, 0, 0], [1, np.nan, 1.0]])])
def test_bad_bounds_name_the_field(bounds):
    with pytest.raises(CimError) as e:
        dac_mapping(bounds, CimConfig())
    assert e.value.field == "bounds_"
