"""The filter's grouped configuration: constructors, validation of every field, round trips."""

import dataclasses

import numpy as np
import pytest

from cimloc.errors import CimlocError, InputError
from cimloc.localize.config import (
    FilterConfig,
    FilterError,
    HandoverConfig,
    KLDConfig,
    PixelConfig,
    RecoveryConfig,
    ResamplingConfig,
    WeightingConfig,
)


def test_local_and_global_constructors_set_the_documented_values():
    loc = FilterConfig.local(128, weighting="eq15", resampler="residual", kld=True, recovery=True)
    assert loc.pixels == PixelConfig(per_frame=128, budget=None, minimum=32)
    assert loc.weighting == WeightingConfig(rule="eq15", independent_pixels=32.0, min_ess_fraction=None)
    assert loc.resampling == ResamplingConfig(method="residual", ess_fraction=0.5, roughening=0.0)
    assert loc.kld == KLDConfig(enabled=True) and loc.recovery == RecoveryConfig(enabled=True)
    assert FilterConfig.local() == FilterConfig()
    g = FilterConfig.for_global(5000, 128)
    # budget: max(16, 128 // 8) = 16 pixels per particle at the start, 16 * 5000 in all
    assert g.pixels == PixelConfig(per_frame=128, budget=80_000, minimum=16)
    assert g.weighting.min_ess_fraction == 0.1 and g.resampling.roughening == 0.2
    assert (g.kld.enabled, g.kld.n_min, g.kld.n_max) == (True, 100, 5000)
    assert FilterConfig.for_global(50).kld.n_min == 50  # never above the initial count
    assert FilterConfig.for_global(1000, 256).pixels.budget == 32 * 1000
    assert g.handover == HandoverConfig(enabled=True) and not loc.handover.enabled
    # after the hand-over: local mode's weighting and no roughening, every other group as before
    t = g.tracking()
    assert t.weighting == WeightingConfig(min_ess_fraction=None) and t.resampling.roughening == 0.0
    assert dataclasses.replace(t, weighting=g.weighting, resampling=g.resampling) == g


def test_pixels_for_particles_and_temperature_follow_their_formulas():
    px = PixelConfig(per_frame=256, budget=100_000, minimum=32)
    assert [px.for_particles(k) for k in (100, 1000, 10_000, 0)] == [256, 100, 32, 256]
    assert PixelConfig(per_frame=20, budget=10, minimum=32).for_particles(100) == 20  # minimum capped at per_frame
    assert PixelConfig(per_frame=64).for_particles(10**6) == 64
    w = WeightingConfig(independent_pixels=16)
    assert w.temperature(8) == 1.0 and w.temperature(64) == 4.0
    np.testing.assert_array_equal(KLDConfig(bin_m=0.2, bin_rad=0.5).bins, [0.2, 0.2, 0.2, 0.5, 0.5, 0.5])
    assert KLDConfig().bin_rad == np.deg2rad(10.0)


BAD = [
    ("pixels.per_frame", 0),
    ("pixels.per_frame", 12.5),
    ("pixels.per_frame", True),
    ("pixels.budget", 0),
    ("pixels.minimum", -1),
    ("weighting.rule", "nope"),
    ("weighting.independent_pixels", 0.0),
    ("weighting.independent_pixels", np.inf),
    ("weighting.min_ess_fraction", 0.0),
    ("weighting.min_ess_fraction", 1.5),
    ("resampling.method", "nope"),
    ("resampling.ess_fraction", 0.0),
    ("resampling.ess_fraction", 1.01),
    ("resampling.roughening", -0.1),
    ("resampling.roughening", np.nan),
    ("kld.enabled", "yes"),
    ("kld.epsilon", 0.0),
    ("kld.delta", 1.0),
    ("kld.delta", 0.0),
    ("kld.bin_m", 0.0),
    ("kld.bin_rad", -1.0),
    ("kld.n_min", 0),
    ("kld.n_max", 2.0),
    ("kld.n_min", 60_000),  # above n_max
    ("recovery.enabled", 1),
    ("recovery.alpha_slow", 0.0),
    ("recovery.alpha_fast", 1.5),
    ("recovery.alpha_slow", 0.5),  # not below alpha_fast
    ("handover.enabled", "on"),
    ("handover.spread_fraction", 0.0),
    ("handover.spread_fraction", 1.5),
    ("handover.frames", 0),
    ("handover.frames", 2.5),
]


@pytest.mark.parametrize(("key", "value"), BAD)
def test_every_bad_field_raises_a_filter_error_naming_it(key, value):
    with pytest.raises(FilterError) as info:
        FilterConfig().with_overrides({key: value})
    assert info.value.field == key
    assert f"field '{key}'" in str(info.value)
    assert isinstance(info.value, InputError) and isinstance(info.value, CimlocError)
    group, _, name = key.partition(".")
    cls = type(getattr(FilterConfig(), group))
    with pytest.raises(FilterError) as direct:  # the group checks the field itself, not FilterConfig
        cls(**{name: value})
    assert direct.value.field == key


def test_good_edge_values_are_accepted():
    cfg = FilterConfig().with_overrides(
        {
            "pixels.budget": 1,
            "weighting.min_ess_fraction": 1.0,
            "resampling.ess_fraction": 1.0,
            "kld.n_min": 7,
            "kld.n_max": 7,
            "recovery.alpha_fast": 1.0,
            "pixels.per_frame": np.int64(9),
        }
    )
    assert cfg.pixels.budget == 1 and cfg.kld.n_min == cfg.kld.n_max == 7 and cfg.pixels.per_frame == 9


def test_round_trip_and_overrides():
    g = FilterConfig.for_global(3000, 192, weighting="eq15", resampler="stratified", recovery=True)
    d = g.to_dict()
    assert sorted(d) == ["handover", "kld", "pixels", "recovery", "resampling", "weighting"]
    assert d["handover"] == {"enabled": True, "spread_fraction": 0.05, "frames": 3}
    kld = {"enabled": True, "epsilon": 0.05, "delta": 0.01, "bin_m": 0.1, "bin_rad": np.deg2rad(10.0)}
    assert d["kld"] == {**kld, "n_min": 100, "n_max": 3000}
    assert FilterConfig.from_dict(d) == g
    assert FilterConfig.from_dict({}) == FilterConfig()
    assert FilterConfig.from_dict({"kld": {"n_min": 5}}).kld == KLDConfig(n_min=5)
    h = g.with_overrides({"kld.n_min": 50, "resampling.roughening": 0.0})
    assert h.kld.n_min == 50 and h.resampling.roughening == 0.0
    assert dataclasses.replace(h, kld=g.kld, resampling=g.resampling) == g  # nothing else changed
    for key in ("kld", "nope.x", "kld.nope", "pixels."):
        with pytest.raises(FilterError) as info:
            g.with_overrides({key: 1})
        assert info.value.field == key
    with pytest.raises(FilterError, match="unknown groups"):
        FilterConfig.from_dict({"pixel": {}})
    with pytest.raises(FilterError) as info:
        FilterConfig(kld={"enabled": True})
    assert info.value.field == "kld"
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.kld.n_min = 3
