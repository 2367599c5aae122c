"""The two CIM modes: the banked tiling, the array configuration of a mode, the map fitted for it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cimloc.cim import load_preset
from cimloc.cim.modes import (
    BANK_DAC_BITS,
    CIM_MODES,
    GMM_REG_COVAR_M2,
    MAP_LIKELIHOOD_RTOL,
    ModeError,
    banked_tiles,
    cim_mode_of,
    fit_map,
    mode_config,
)
from cimloc.device.card import load_card


def test_tiles_are_the_ceiling_of_extent_over_tile():
    b = np.array([[0.1, -1.0, 2.0], [0.4, -0.5, 2.26]])
    # by hand: 0.3 m / 0.1 m is 3 up to rounding (0.4 - 0.1 = 0.30000000000000004 in float, so
    # 3.0000000000000004 tiles), 0.5 / 0.1 = 5, 0.26 / 0.1 = 2.6 -> 3
    assert (0.4 - 0.1) / 0.1 > 3
    assert banked_tiles(b, 0.1) == (3, 5, 3)
    assert banked_tiles(b, 0.2) == (2, 3, 2)
    assert banked_tiles(b, 10.0) == (1, 1, 1)
    assert banked_tiles(b, None) == (1, 1, 1)
    for bad in (0.0, -0.5, float("nan")):
        with pytest.raises(ModeError, match="tile_m"):
            banked_tiles(b, bad)


def test_paper_mode_config():
    pre = load_preset("fgcim45")
    cfg = mode_config("paper", preset="fgcim45", n_components=400, vth_sigma_mV=20.0)
    assert cfg.width_mode == "metres" and not cfg.banking.enabled
    assert cfg.dac.bits == pre.dac.bits and cfg.adc.bits == pre.adc.bits
    assert cfg.columns == max(pre.columns, 2 * 400) == 800 and cfg.min_columns_per_component == 1
    assert cfg.variability.sigma_vth_V == pytest.approx(0.020)
    # an explicit budget below the component count: no column guaranteed per component
    small = mode_config("paper", columns=100, n_components=512)
    assert small.columns == 100 and small.min_columns_per_component == 0
    # without a sigma the preset's is kept; the swept precisions are set
    swept = mode_config("paper", dac_bits=5, adc_bits=3, mean_bits=7)
    assert swept.variability.sigma_vth_V == pre.variability.sigma_vth_V
    assert (swept.dac.bits, swept.adc.bits, swept.programming.mean_bits) == (5, 3, 7)
    assert swept.columns == pre.columns and swept.min_columns_per_component == pre.min_columns_per_component


def test_banked_mode_config():
    b = np.array([[0.0, 0.0, 0.0], [5.9, 4.3, 2.9]])
    cfg = mode_config("banked", b, tile_m=0.5, columns=256, n_components=128)
    assert cfg.width_mode == "device" and cfg.banking.enabled
    assert cfg.banking.tiles == (math.ceil(5.9 / 0.5), math.ceil(4.3 / 0.5), math.ceil(2.9 / 0.5)) == (12, 9, 6)
    assert cfg.banking.overlap_m == pytest.approx((0.05, 0.05, 0.05))
    assert cfg.dac.bits == BANK_DAC_BITS and cfg.columns == 256 and cfg.min_columns_per_component == 1
    whole = mode_config("banked", b, tile_m=None, dac_bits=8)
    assert whole.banking.tiles == (1, 1, 1) and whole.banking.overlap_m == (0.0, 0.0, 0.0) and whole.dac.bits == 8
    with pytest.raises(ModeError, match="bounds"):
        mode_config("banked")
    with pytest.raises(ModeError, match="cim_mode"):
        mode_config("digital")
    with pytest.raises(ModeError, match="vth_sigma_mV"):
        mode_config("paper", vth_sigma_mV=-1.0)
    assert CIM_MODES == ("paper", "banked")


@pytest.fixture(scope="module")
def box_cloud():
    rng = np.random.default_rng(3)
    return rng.uniform([0.0, 0.0, 0.0], [1.2, 0.8, 0.6], size=(600, 3))


def test_banked_map_has_the_cards_widths_over_one_tiles_dac_scale(box_cloud):
    model = fit_map(box_cloud, "hmgm", n_components=6, cim_mode="banked", tile_m=0.5, max_iter=2)
    card = load_card("default:nom")
    pre = load_preset("fgcim45")
    ext = box_cloud.max(axis=0) - box_cloud.min(axis=0)
    tiles = np.ceil(ext / 0.5)  # 3, 2, 2
    s = (pre.dac.v_hi_V - pre.dac.v_lo_V) / (ext / tiles)  # V per m over one tile
    np.testing.assert_allclose(model.sigma_, card.sigma_V / s, rtol=1e-12)
    np.testing.assert_allclose(model.alpha_, card.alpha_V / s, rtol=1e-12)
    assert cim_mode_of(model) == "banked"
    # with a configuration given, its own DAC scale: one tile over the whole box
    cfg = load_preset("fgcim45").with_overrides({"dac.v_hi_V": 0.8})
    whole = fit_map(box_cloud, "hmgm", n_components=6, cim_mode="banked", config=cfg, max_iter=2)
    np.testing.assert_allclose(whole.sigma_, card.sigma_V * ext / 0.8, rtol=1e-12)


@pytest.mark.parametrize("mode", CIM_MODES)
def test_maps_for_localization_carry_the_likelihood_tolerance(tmp_path, box_cloud, mode):
    """A map fitted for localization scores each point at most 1e-6 relative below its exact
    mixture sum, never above; the fit and the file keep it; 0 asks for the exact sum."""
    from cimloc.maps import HMGM
    from cimloc.maps.culling import REL_BOUND
    from cimloc.maps.hmg import log_hmg

    model = fit_map(box_cloud, "hmgm", n_components=12, cim_mode=mode, max_iter=3)
    assert model.likelihood_rtol == MAP_LIKELIHOOD_RTOL == 1e-6
    exact = fit_map(box_cloud, "hmgm", n_components=12, cim_mode=mode, max_iter=3, likelihood_rtol=0.0)
    np.testing.assert_array_equal(model.means_, exact.means_)  # the fit does not use it
    # points on the map and around it, out to its tails
    X = np.random.default_rng(1).uniform(box_cloud.min(axis=0) - 0.5, box_cloud.max(axis=0) + 0.5, (4000, 3))
    # the exact sum by NumPy: eq. 11 per component, log-sum-exp over the mixture
    per = np.stack(
        [
            np.log(w) - z + log_hmg(X, m, s, a)
            for w, z, m, s, a in zip(model.weights_, model.log_norm_, model.means_, *_widths(model))
        ],
        axis=1,
    )
    top = per.max(axis=1)
    ref = top + np.log(np.exp(per - top[:, None]).sum(axis=1))
    # the exact path: within the culling grid's one-sided bound, log(1 + REL_BOUND)
    gap = ref - exact.score_samples(X)
    assert np.all(gap >= -1e-12) and np.all(gap <= np.log1p(REL_BOUND) + 1e-12)
    # the map's: at most -log(1 - 1e-6) below that, and never above the exact sum
    gap = ref - model.score_samples(X)
    assert np.all(gap >= -1e-12) and np.all(gap <= np.log1p(REL_BOUND) - np.log1p(-1e-6) + 1e-12)
    assert gap.max() > np.log1p(REL_BOUND)  # some terms were left out
    model.save(tmp_path / "map.npz")
    assert HMGM.load(tmp_path / "map.npz").likelihood_rtol == 1e-6


def _widths(model):
    m = model.n_components
    return np.broadcast_to(model.sigma_, (m, 3)), np.broadcast_to(model.alpha_, (m, 3))


def test_paper_map_and_gmm_baseline(box_cloud):
    paper = fit_map(box_cloud, "hmgm", n_components=6, max_iter=2)
    np.testing.assert_allclose(paper.sigma_, 0.01)
    np.testing.assert_allclose(paper.alpha_, 0.05)
    assert cim_mode_of(paper) == "paper"
    gmm = fit_map(box_cloud, "gmm", n_components=6, max_iter=2)
    assert gmm.reg_covar == GMM_REG_COVAR_M2 == 1e-4 and gmm.covariance_type == "full"
    # at most one component per 4 points
    assert fit_map(box_cloud[:20], "hmgm", n_components=50, max_iter=1).n_components == 5
    with pytest.raises(ModeError, match="model"):
        fit_map(box_cloud, "kmeans")
