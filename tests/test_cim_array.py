"""An HMGM programmed onto the array: width modes, banking, evaluation paths, variability."""

from types import SimpleNamespace

import numpy as np
import pytest

from cimloc.cim import CimError, device_scale_V_per_m, device_widths_m, load_preset, program_array
from cimloc.device.card import load_default_card
from cimloc.device.model import hmg_log_current
from cimloc.maps.hmgm import HMGM
from cimloc.threads import forced_threads

BOUNDS = np.array([[0.0, 0.0, 0.0], [2.0, 2.0, 1.0]])


_CARD = None


def _card():
    """The shipped FreePDK45 device card."""
    global _CARD
    if _CARD is None:
        _CARD = load_default_card("nom")
    return _CARD


def _map(cfg, card, means, weights, bounds=BOUNDS, sigma=None, alpha=None):
    if sigma is None:
        sigma, alpha = device_widths_m(card, bounds, cfg)
    return SimpleNamespace(
        means_=np.asarray(means, float),
        weights_=np.asarray(weights, float),
        sigma_=np.asarray(sigma),
        alpha_=np.asarray(alpha),
        log_norm_=np.zeros(len(weights)),
        bounds_=bounds,
        width_mode_="device",
    )


def _precise(cfg, bits=16):
    return cfg.with_overrides(
        {
            "dac.bits": bits,
            "adc.bits": 16,
            "programming.mean_bits": 16,
            "programming.fine_step_V": 5e-5,
            "programming.verify_tol_V": 5e-5,
            "programming.max_pulses": 2000,
        }
    )


def test_16bit_emulation_matches_float_hmgm_within_1_percent():
    card = _card()
    # the paper's idealization: each column is exactly the map's component
    cfg = _precise(load_preset("fgcim45")).with_overrides({"columns": 2000, "column_model": "map"})
    rng = np.random.default_rng(0)
    centers = np.array([[0.5, 0.5, 0.3], [1.5, 0.7, 0.5], [1.0, 1.5, 0.8], [0.3, 1.7, 0.2]])
    cloud = np.clip(centers[rng.integers(0, 4, 3000)] + rng.normal(0, 0.15, (3000, 3)), BOUNDS[0], BOUNDS[1])
    cloud[:2] = BOUNDS  # the fitted box is the DAC box
    s = device_scale_V_per_m(BOUNDS, cfg)
    hm = HMGM.from_device_card(card, s, n_components=4, max_iter=5, random_state=0).fit(cloud)
    arr = program_array(hm, card, cfg, seed=0)
    assert arr.width_mode == "device" and arr.allocation.max_abs_error < 1 / 2000
    pts = rng.uniform(BOUNDS[0], BOUNDS[1], (4, 500, 3))
    ev = arr.evaluate(pts, path="direct")
    ll = ev.codes * arr.nats_per_code + arr.nats_offset  # = arr.pixel_log_likelihood(pts)
    ok = (ev.codes > 0) & (ev.codes < 65535)  # where the ADC is not clipped
    assert ok.mean() > 0.9
    ref = hm.score_samples(pts.reshape(-1, 3)).reshape(4, 500)
    err = np.abs(ll - ref)[ok]
    assert err.max() < 0.01  # within 1% in likelihood
    # per particle: affine in the code sums, equal to the float HMGM's sum (eq. 12)
    np.testing.assert_allclose(arr.log_likelihood(pts, path="direct"), hm.log_likelihood_sum(pts), rtol=2e-3)
    np.testing.assert_allclose(arr.pixel_log_likelihood(pts[:1], path="direct"), ll[:1])


def test_column_current_is_the_cards_column_model():
    card = _card()
    cfg = load_preset("fgcim45").with_overrides({"variability.sigma_vth_V": 0.02})
    hm = _map(cfg, card, [[0.5, 0.5, 0.5], [1.2, 1.0, 0.2]], [0.5, 0.5])
    x = np.array([[[0.7, 0.9, 0.4]]])
    codes = np.round((x[0, 0] - BOUNDS[0]) / (BOUNDS[1] - BOUNDS[0]) * 255)
    v = codes / 255.0
    # device columns: the card's 3-D column table, read where each column's programming puts it
    arr = program_array(hm, card, cfg, seed=3)
    assert arr.info["column_model"] == "device" and arr.columns.grid is not None
    col = arr.columns
    D_q = col.grid_shift_V
    offset, ln_shift = col.grid_offset_V, col.grid_ln_shift
    # the offset is the nominal shift plus the peak's move from ISPP errors and variability, which the
    # centres carry: mu - programmed_mu(D) (a few mV at sigma(V_TH) = 20 mV)
    np.testing.assert_allclose(offset - D_q, arr.mu_V - card.programmed_mu(D_q), atol=1e-15)
    assert 1e-4 < np.abs(offset - D_q).max() < 0.1

    def model_sum(v):
        pts = np.broadcast_to(np.asarray(v, dtype=float), (arr.n_columns, 1, 3))
        return float(np.exp(card.column_log_current(pts, D_q, offset, ln_shift)).sum())

    ev = arr.evaluate(x, path="direct")
    # float32 grids and column sums against the card's float64 interpolation
    assert ev.currents_A[0, 0] == pytest.approx(model_sum(v), rel=1e-5, abs=0)
    # far from every peak (a corner of the DAC range, below every peak in X, above in Y and Z)
    far = np.array([[[0.0, 2.0, 1.0]]])
    assert arr.evaluate(far, path="direct").currents_A[0, 0] == pytest.approx(model_sum([0.0, 1.0, 1.0]), rel=1e-5)
    # the map's columns: the separable eq. 11 of the kernels is the card's tied eq. 11 model
    arr = program_array(hm, card, cfg.with_overrides({"column_model": "map"}), seed=3)
    ev = arr.evaluate(x, path="direct")
    expect = sum(
        np.exp(hmg_log_current(v, arr.mu_V[c], arr.i0_A[c], card.sigma_V, card.alpha_V)) for c in range(arr.n_columns)
    )
    assert ev.currents_A[0, 0] == pytest.approx(expect, rel=1e-6, abs=0)
    nominal = program_array(
        hm, card, _precise(load_preset("fgcim45"), bits=8).with_overrides({"column_model": "map"}), variability=False
    )
    c0 = nominal.evaluate(x, path="direct").currents_A[0, 0]
    card_I = sum(card.current(v, nominal.mu_V[c]) for c in range(nominal.n_columns))
    assert c0 == pytest.approx(card_I, rel=1e-3, abs=0)


def test_means_are_programmed_through_the_coupled_peak_model():
    card = _card()
    cfg = load_preset("fgcim45")
    rng = np.random.default_rng(6)
    means = rng.uniform(BOUNDS[0] + 0.1, BOUNDS[1] - 0.1, (12, 3))
    hm = _map(cfg, card, means, np.full(12, 1 / 12))
    arr = program_array(hm, card, cfg, seed=0, variability=False)
    target = arr.mapping.to_voltage(means[arr.component_of_column])
    # the residual is what the columns hold minus the target, in the card's coupled model
    res = arr.peak_residual_V
    assert res.shape == (arr.n_columns, 3)
    ispp = arr.program.error_V @ card.dpeak_dvth.T
    np.testing.assert_allclose(arr.mu_V - ispp - target, res, atol=1e-12)
    # 8 mean bits over +-0.6 V: the shift grid's half step through the 3 x 3 sensitivity
    half_step = 0.5 * cfg.programming.mean_step_V
    assert np.abs(res).max() <= half_step * np.abs(card.dpeak_dD).sum(axis=1).max() + 1e-9
    s = arr.summary()["peak_residual"]
    assert s["max_mV"] == pytest.approx(1e3 * np.abs(res).max()) and 0 < s["rms_mV"] <= s["max_mV"]
    # at 16 mean bits the solve itself leaves nothing measurable
    fine = program_array(hm, card, _precise(cfg), seed=0, variability=False)
    assert fine.summary()["peak_residual"]["max_mV"] < 0.02


def test_lut_equals_direct_bit_for_bit_on_100k_inputs():
    card = _card()
    cfg = load_preset("fgcim45").with_overrides({"variability.sigma_vth_V": 0.02})
    rng = np.random.default_rng(5)
    M = 40
    hm = _map(cfg, card, rng.uniform(BOUNDS[0], BOUNDS[1], (M, 3)), rng.dirichlet(np.ones(M)))
    arr = program_array(hm, card, cfg, seed=11)
    span = BOUNDS[1] - BOUNDS[0]
    pts = rng.uniform(BOUNDS[0] - 0.2 * span, BOUNDS[1] + 0.2 * span, (100, 1000, 3)).astype(np.float32)
    lut = arr.evaluate(pts, path="lut", return_codes=True)
    direct = arr.evaluate(pts, path="direct")
    np.testing.assert_array_equal(lut.codes, direct.codes)
    np.testing.assert_array_equal(lut.code_sum, direct.code_sum)
    np.testing.assert_array_equal(lut.dac_clipped, direct.dac_clipped)
    np.testing.assert_array_equal(lut.adc_low, direct.adc_low)
    np.testing.assert_array_equal(lut.adc_high, direct.adc_high)
    assert lut.dac_clipped.sum() > 10000  # clipped inputs are in the set and counted
    np.testing.assert_array_equal(arr.log_likelihood(pts, "lut"), arr.log_likelihood(pts, "direct"))
    assert arr.evaluate(pts, path="lut").code_sum.tolist() == lut.code_sum.tolist()
    with pytest.raises(CimError, match="path"):
        arr.evaluate(pts, path="fast")


def test_lookup_table_layout_threads_and_input_layout():
    import numba

    from cimloc.cim.evaluation import as_points
    from cimloc.cim.table_kernels import morton_index

    # Morton order: a bijection of the code triples onto [0, L^3), 4x4x4 bricks per 64 entries
    for bits in (3, 8):
        c = np.arange(1 << bits)
        j = morton_index(c[:, None, None], c[None, :, None], c[None, None, :]).ravel()
        assert np.array_equal(np.sort(j), np.arange(1 << 3 * bits))
    brick = morton_index(*np.meshgrid(np.arange(4), np.arange(4), np.arange(4), indexing="ij"))
    assert np.array_equal(np.sort(brick.ravel()), np.arange(64))
    assert morton_index(1, 0, 0) == 4 and morton_index(0, 1, 0) == 2 and morton_index(0, 0, 1) == 1
    card = _card()
    cfg = load_preset("fgcim45").with_overrides({"variability.sigma_vth_V": 0.02})
    rng = np.random.default_rng(9)
    hm = _map(cfg, card, rng.uniform(BOUNDS[0], BOUNDS[1], (12, 3)), rng.dirichlet(np.ones(12)))
    arr = program_array(hm, card, cfg, seed=1)
    with pytest.raises(CimError, match="not built"):
        arr.table_codes(0)
    arr.build_tables()
    # the table in code order is the direct path's code of every triple (one x plane checked)
    jk = np.stack(np.meshgrid(np.arange(256), np.arange(256), indexing="ij"), -1).reshape(-1, 2)
    plane = arr.mapping.lo_m + np.column_stack([np.full(len(jk), 77), jk]) / 255.0 * arr.mapping.tile_m
    assert np.array_equal(arr.table_codes(0)[77].ravel(), arr.evaluate(plane[None], "direct").codes[0])
    # the particle filter's (K, N, 3) float32 C-contiguous points are taken without a copy
    pts = rng.uniform(BOUNDS[0] - 0.1, BOUNDS[1] + 0.1, (16, 700, 3)).astype(np.float32)
    assert as_points(pts) is pts
    with forced_threads(1):
        serial = arr.evaluate(pts, "lut", return_codes=True)
    # the threaded path gives the same numbers as the one-thread path
    with forced_threads(numba.config.NUMBA_NUM_THREADS):
        threaded = arr.evaluate(pts, "lut", return_codes=True)
    for name in ("codes", "code_sum", "dac_clipped", "adc_low", "adc_high"):
        np.testing.assert_array_equal(getattr(threaded, name), getattr(serial, name))
    np.testing.assert_array_equal(threaded.codes, arr.evaluate(pts, "direct").codes)


def test_one_bank_equals_unbanked_exactly():
    card = _card()
    cfg = load_preset("fgcim45").with_overrides({"variability.sigma_vth_V": 0.01})
    rng = np.random.default_rng(2)
    hm = _map(cfg, card, rng.uniform(BOUNDS[0], BOUNDS[1], (20, 3)), rng.dirichlet(np.ones(20)))
    banked_cfg = cfg.with_overrides(
        {"banking.enabled": True, "banking.tiles": [1, 1, 1], "banking.overlap_m": [0.3, 0.3, 0.3]}
    )
    a = program_array(hm, card, cfg, seed=4)
    b = program_array(hm, card, banked_cfg, seed=4)
    assert b.n_banks == 1 and b.config.banking.enabled
    for name in ("mu_V", "i0_A", "sigma_V", "alpha_V", "component_of_column", "bank_start"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.tia_gain_ohm == b.tia_gain_ohm
    pts = rng.uniform(BOUNDS[0] - 0.1, BOUNDS[1] + 0.1, (10, 300, 3))
    np.testing.assert_array_equal(a.evaluate(pts, "direct").codes, b.evaluate(pts, "direct").codes)
    np.testing.assert_array_equal(a.evaluate(pts, "direct").currents_A, b.evaluate(pts, "direct").currents_A)
    np.testing.assert_array_equal(a.log_likelihood(pts, "direct"), b.log_likelihood(pts, "direct"))


def test_many_banks_continuous_across_tile_borders_within_the_bound():
    card = _card()
    bounds = np.array([[0.0, 0.0, 0.0], [3.0, 1.0, 1.0]])
    base = _precise(load_preset("fgcim45"), bits=12).with_overrides(
        {
            "columns": 400,
            "banking.enabled": True,
            "banking.tiles": [3, 1, 1],
            "programming.dvth_max_V": 1.2,
            "column_model": "map",  # the banks' truncation alone (a floor would add per-bank offsets)
        }
    )
    rng = np.random.default_rng(8)
    M = 60
    means = rng.uniform(bounds[0], bounds[1], (M, 3))
    w = rng.dirichlet(np.ones(M))
    jumps = {}
    for ov in (0.0, 0.6):
        cfg = base.with_overrides({"banking.overlap_m": [ov, ov, ov]})
        hm = _map(cfg, card, means, w, bounds=bounds)
        arr = program_array(hm, card, cfg, seed=0)
        assert arr.n_banks == 3 and arr.n_columns >= 400
        bound = float(arr.info["truncation_bound_max"])
        yz = rng.uniform(0.05, 0.95, (200, 2))
        for border in (1.0, 2.0):
            eps = 1e-9
            left = np.column_stack([np.full(200, border - eps), yz])[None]
            right = np.column_stack([np.full(200, border + eps), yz])[None]
            s_l = arr.evaluate(left, "direct").currents_A / (card.i0_A * arr.allocation.budget)
            s_r = arr.evaluate(right, "direct").currents_A / (card.i0_A * arr.allocation.budget)
            assert np.all(arr.banks_of(left) != arr.banks_of(right))
            jump = np.abs(s_l - s_r)
            jumps[ov] = max(jumps.get(ov, 0.0), float(jump.max()))
            # the overlap's bound plus what the separate programming of the two banks' columns allows
            assert np.all(jump <= bound + 2e-3 * np.maximum(s_l, s_r))
    assert jumps[0.6] < 1e-3 * jumps[0.0]  # without overlap the border is visibly broken


def test_banked_lookup_tables_equal_the_direct_path():
    card = _card()
    bounds = np.array([[0.0, 0.0, 0.0], [3.0, 2.0, 1.0]])
    cfg = load_preset("fgcim45").with_overrides(
        {
            "dac.bits": 6,
            "columns": 150,
            "variability.sigma_vth_V": 0.01,
            "banking.enabled": True,
            "banking.tiles": [3, 2, 1],
            "banking.overlap_m": [0.4, 0.4, 0.0],
            "programming.dvth_max_V": 0.9,
        }
    )
    rng = np.random.default_rng(4)
    hm = _map(cfg, card, rng.uniform(bounds[0], bounds[1], (30, 3)), rng.dirichlet(np.ones(30)), bounds=bounds)
    arr = program_array(hm, card, cfg, seed=2)
    assert arr.n_banks == 6 and arr.n_columns > 150  # overlaps duplicate columns
    pts = rng.uniform(bounds[0] - 0.3, bounds[1] + 0.3, (20, 500, 3))
    lut = arr.evaluate(pts, "lut", return_codes=True)
    direct = arr.evaluate(pts, "direct")
    np.testing.assert_array_equal(lut.codes, direct.codes)
    np.testing.assert_array_equal(lut.dac_clipped, direct.dac_clipped)
    assert arr.lookup.n_built == 6  # one table per touched bank
    for bad in (np.nan, np.inf):  # the banked lookup refuses them too
        pts_bad = pts.copy()
        pts_bad[7, 11, 1] = bad
        with pytest.raises(CimError, match="non-finite"):
            arr.evaluate(pts_bad, "lut")
    # a cap smaller than the touched banks need is refused, naming the field
    small = program_array(hm, card, cfg.with_overrides({"lut.max_MiB": 0.5}), seed=2)
    with pytest.raises(CimError, match="lut.max_MiB"):
        small.evaluate(pts, "lut")


def test_width_modes():
    card = _card()
    cfg = load_preset("fgcim45")
    means = [[0.5, 0.5, 0.5], [1.5, 1.5, 0.5]]
    hm = _map(cfg, card, means, [0.5, 0.5], sigma=0.05, alpha=0.1)
    with pytest.raises(CimError) as ei:
        program_array(hm, card, cfg)
    msg = str(ei.value)
    assert "refit" in msg and "from_device_card" in msg and "scale_V_per_m=[0.5, 0.5, 1.0]" in msg
    # the paper's mode: widths chosen in metres, given to the array at the DAC scale
    arr = program_array(hm, card, cfg, width_mode="metres")
    assert arr.width_mode == "metres" and not arr.info["physically_consistent"]
    np.testing.assert_allclose(arr.sigma_V[0], [0.025, 0.025, 0.05])
    np.testing.assert_allclose(arr.alpha_V[0], [0.05, 0.05, 0.1])


def test_seed_and_variability():
    card = _card()
    cfg = load_preset("fgcim45")
    rng = np.random.default_rng(0)
    hm = _map(cfg, card, rng.uniform(BOUNDS[0], BOUNDS[1], (10, 3)), np.full(10, 0.1))
    none = program_array(hm, card, cfg, seed=1, variability=False)
    zero = program_array(hm, card, cfg.with_overrides({"variability.sigma_vth_V": 0.0}), seed=1)
    np.testing.assert_array_equal(none.mu_V, zero.mu_V)
    np.testing.assert_array_equal(none.i0_A, zero.i0_A)
    var = cfg.with_overrides({"variability.sigma_vth_V": 0.03})
    a = program_array(hm, card, var, seed=1)
    b = program_array(hm, card, var, seed=1)
    c = program_array(hm, card, var, seed=2)
    np.testing.assert_array_equal(a.mu_V, b.mu_V)
    np.testing.assert_array_equal(a.i0_A, b.i0_A)
    assert not np.array_equal(a.mu_V, c.mu_V)
    # peak shifts and peak currents follow the card's sensitivities
    d_mu = a.mu_V - none.mu_V
    np.testing.assert_allclose(d_mu, a.dvth_variability_V @ card.dpeak_dvth.T, atol=1e-12)
    np.testing.assert_allclose(np.log(a.i0_A / none.i0_A), a.dvth_variability_V @ card.dlnIpeak_dvth, atol=1e-12)
    assert 0.02 < a.dvth_variability_V.std() < 0.04
    # programming reached every target within its tolerance
    assert a.program.all_converged
    assert np.all(np.abs(a.program.error_V) <= cfg.programming.verify_tol_V)


def test_bad_inputs():
    card = _card()
    cfg = load_preset("fgcim45")
    hm = _map(cfg, card, [[0.5, 0.5, 0.5]], [1.0])
    arr = program_array(hm, card, cfg)
    for bad in (np.nan, np.inf, -np.inf):
        for axis in range(3):
            pts = np.full((3, 4, 3), 0.5)
            pts[1, 2, axis] = bad  # one bad coordinate in the middle particle
            for path in ("lut", "direct"):
                with pytest.raises(CimError, match="non-finite"):
                    arr.evaluate(pts, path)
    with pytest.raises(CimError, match="points"):
        arr.evaluate(np.zeros((2, 3, 2)))
    with pytest.raises(CimError, match="up to 8 bits"):
        program_array(hm, card, cfg.with_overrides({"dac.bits": 10})).evaluate(np.zeros((1, 1, 3)), "lut")
    flat = SimpleNamespace(**{**vars(hm), "bounds_": np.array([[0, 0, 0], [1, 1, 0.0]])})
    with pytest.raises(CimError, match="positive extent"):
        program_array(flat, card, cfg)
    banked = cfg.with_overrides(
        {"banking.enabled": True, "banking.tiles": [2, 2, 1], "banking.overlap_m": [0.9, 0.9, 0.0]}
    )
    with pytest.raises(CimError, match="dvth_max_V"):
        program_array(_map(banked, card, [[0.5, 0.5, 0.5]], [1.0]), card, banked)
    with pytest.raises(CimError, match="lacks"):
        program_array(SimpleNamespace(means_=np.zeros((1, 3))), card, cfg)


def test_out_of_range_policy_floors_pixels_outside_the_box_on_both_paths():
    card = _card()
    cfg = load_preset("fgcim45").with_overrides({"variability.sigma_vth_V": 0.02})
    rng = np.random.default_rng(6)
    hm = _map(cfg, card, rng.uniform(BOUNDS[0], BOUNDS[1], (15, 3)), rng.dirichlet(np.ones(15)))
    arr = program_array(hm, card, cfg, seed=5)
    pts = rng.uniform(BOUNDS[0] - 0.3, BOUNDS[1] + 0.3, (12, 400, 3)).astype(np.float32)
    outside = np.any((pts < arr.mapping.lo_m.astype(np.float32)) | (pts > arr.mapping.hi_m.astype(np.float32)), -1)
    assert 0 < outside.sum() < outside.size
    want = arr.evaluate(pts, "direct").codes.copy()
    want[outside] = 0  # the floor code, without a conversion
    top = cfg.adc.levels - 1
    for path in ("direct", "lut"):
        ev = arr.evaluate(pts, path, return_codes=True, out_of_range="floor")
        np.testing.assert_array_equal(ev.codes, want)
        np.testing.assert_array_equal(ev.code_sum, want.sum(axis=1))
        np.testing.assert_array_equal(ev.adc_low, (want == 0).sum(axis=1))
        np.testing.assert_array_equal(ev.adc_high, (want == top).sum(axis=1))
        assert arr.evaluate(pts, path, out_of_range="floor").code_sum.tolist() == want.sum(axis=1).tolist()
        ll = arr.log_likelihood(pts, path, out_of_range="floor")
        np.testing.assert_allclose(ll, want.sum(axis=1) * arr.nats_per_code + 400 * arr.nats_offset, rtol=1e-12)
        px = arr.pixel_log_likelihood(pts, path, out_of_range="floor")
        np.testing.assert_array_equal(px, want * arr.nats_per_code + arr.nats_offset)
    # "clip" is the DACs' clipped conversion: never below the floored codes
    assert np.all(arr.log_likelihood(pts, out_of_range="clip") >= arr.log_likelihood(pts, out_of_range="floor"))
    assert arr.evaluate(pts, "lut", out_of_range="floor").codes is None
    with pytest.raises(CimError) as ei:
        arr.evaluate(pts, out_of_range="wrap")
    assert ei.value.field == "out_of_range"


def test_a_programmed_array_is_finished():
    import dataclasses

    card = _card()
    cfg = load_preset("fgcim45")
    hm = _map(cfg, card, [[0.5, 0.5, 0.5], [1.5, 1.0, 0.5]], [0.3, 0.7])
    arr = program_array(hm, card, cfg, seed=0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        arr.tia_gain_ohm = 2.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        arr.columns.mu_V = np.zeros((arr.n_columns, 3))
    # the TIA is set to full scale at headroom x the largest summed current at the means
    peak = arr.evaluate(np.asarray(hm.means_)[None], "direct").currents_A.max()
    assert arr.tia_gain_ohm == pytest.approx(cfg.adc.v_range_V / (cfg.tia.headroom * peak), rel=1e-15)
    fixed = program_array(hm, card, cfg.with_overrides({"tia.gain_ohm": 1e5}), seed=0)
    assert fixed.tia_gain_ohm == 1e5
    np.testing.assert_array_equal(fixed.mu_V, arr.mu_V)
    # building the tables fills the cache, not the array
    assert arr.lookup.n_built == 0 and arr.build_tables() == 1 and arr.lookup.n_built == 1
    arr.lookup.clear()
    assert arr.lookup.n_built == 0
