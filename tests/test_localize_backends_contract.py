"""The likelihood-backend contract: tests every backend passes (gmm, hmgm, cim in both modes, robust).

The maps are fitted to points on the six faces of a small box room; probes are points on
its floor lifted straight up, so their distance from the nearest surface is the lift.
Each backend is checked against the contract of :mod:`cimloc.localize.backends`
(shapes, finite values, a likelihood falling with the distance from the surface, refusal
of non-finite points) and against the numbers of what it wraps, recomputed here.
"""

import numpy as np
import pytest

from cimloc.cim.modes import fit_map
from cimloc.errors import CimlocError
from cimloc.localize.backends import (
    CimLikelihood,
    LikelihoodBackend,
    MapLikelihood,
    PixelBackend,
    RobustLikelihood,
)
from cimloc.localize.filter import FilterError, ParticleFilter
from cimloc.localize.pipeline import build_backend

ROOM = np.array([[0.0, 0.0, 0.0], [2.0, 1.5, 1.2]])
LIFTS_M = np.array([0.0, 0.03, 0.06, 0.1, 0.2])  # the nearest wall is 0.5 m from every probe
BACKENDS = ("gmm", "hmgm", "cim-paper", "cim-banked", "hmgm+robust")
OUTLIER_FRACTION = 0.2


def room_surface(step=0.05):
    """Points on the six faces of ROOM on a grid of ``step`` metres."""
    pts = []
    lo, hi = ROOM
    for axis in range(3):
        for side in (lo[axis], hi[axis]):
            g = [np.arange(lo[a], hi[a] + 1e-9, step) for a in range(3)]
            g[axis] = np.array([side])
            pts.append(np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3))
    return np.unique(np.concatenate(pts), axis=0)


@pytest.fixture(scope="module")
def maps():
    cloud = room_surface()
    return {
        "gmm": fit_map(cloud, "gmm", n_components=48, max_iter=15, seed=0),
        "paper": fit_map(cloud, "hmgm", n_components=48, cim_mode="paper", max_iter=15, seed=0),
        "banked": fit_map(cloud, "hmgm", n_components=48, cim_mode="banked", max_iter=15, seed=0),
    }


def _backend(name, maps):
    if name == "gmm":
        return build_backend("gmm", maps["gmm"])
    if name == "hmgm":
        return build_backend("hmgm", maps["paper"])
    if name == "hmgm+robust":
        return RobustLikelihood(build_backend("hmgm", maps["paper"]), OUTLIER_FRACTION, float(np.prod(np.ptp(ROOM, 0))))
    return build_backend("cim", maps[name.split("-")[1]], seed=0)


@pytest.fixture(scope="module", params=BACKENDS)
def backend(request, maps):
    return _backend(request.param, maps)


def probes(n=120, seed=0):
    """(len(LIFTS_M), n, 3) float32: particle k sees n floor points lifted by LIFTS_M[k]."""
    rng = np.random.default_rng(seed)
    floor = np.column_stack([rng.uniform(0.75, 1.25, n), rng.uniform(0.5, 1.0, n), np.zeros(n)])
    return (floor[None] + LIFTS_M[:, None, None] * np.array([0.0, 0.0, 1.0])).astype(np.float32)


def test_contract_shapes_and_finite_values(backend):
    assert isinstance(backend, LikelihoodBackend) and isinstance(backend, PixelBackend)
    assert isinstance(backend.name, str) and np.isfinite(backend.eq15_log_unit)
    p = probes()
    ll = backend.log_likelihood(p)
    px = backend.log_likelihood_pixels(p)
    assert ll.shape == (p.shape[0],) and ll.dtype == np.float64
    assert px.shape == p.shape[:2] and px.dtype == np.float64
    assert np.all(np.isfinite(ll)) and np.all(np.isfinite(px))
    # the per-particle likelihood is the sum of the per-pixel terms
    np.testing.assert_allclose(ll, px.sum(axis=1), rtol=1e-9, atol=1e-9)
    # a single particle and a single pixel keep their axes
    assert backend.log_likelihood(p[:1, :1]).shape == (1,)
    assert backend.log_likelihood_pixels(p[:1, :1]).shape == (1, 1)
    # the filter takes every backend
    from cimloc.geometry import PinholeCamera

    assert ParticleFilter(backend, PinholeCamera.tum()).backend is backend


def test_contract_likelihood_falls_with_the_distance_from_the_surface(backend):
    ll = backend.log_likelihood(probes())
    assert np.all(np.diff(ll) <= 0), ll  # never better farther from the floor
    assert ll[-1] < ll[0] - 1.0 * probes().shape[1] * 0.05, ll  # and clearly worse 0.2 m off it


def test_contract_non_finite_points_are_refused(backend):
    p = probes()
    for bad in (np.nan, np.inf, -np.inf):
        q = p.copy()
        q[2, 7, 1] = bad
        with pytest.raises(CimlocError) as ei:
            backend.log_likelihood(q)
        assert ei.value.field == "points"
        with pytest.raises(CimlocError):
            backend.log_likelihood_pixels(q)
    with pytest.raises(CimlocError):
        backend.log_likelihood(p[..., :2])


@pytest.mark.parametrize("name", ["gmm", "hmgm"])
def test_float_maps_give_the_models_numbers(name, maps):
    be = _backend(name, maps)
    model = be.model
    p = probes()
    np.testing.assert_array_equal(be.log_likelihood(p), model.log_likelihood_sum(p))
    np.testing.assert_array_equal(
        be.log_likelihood_pixels(p), model.score_samples(p.reshape(-1, 3)).reshape(p.shape[:2])
    )
    # eq. 15's unit: the map's peak density expressed as the device card's peak column current
    from cimloc.device.card import load_card

    peak = model.score_samples(model.means_).max()
    assert be.eq15_log_unit == pytest.approx(np.log(load_card("default:nom").i0_A) - peak, rel=1e-12)
    assert be.chip_report(100, 256) is None and be.cim_mode is None


@pytest.mark.parametrize("mode", ["paper", "banked"])
def test_cim_gives_the_arrays_codes_with_out_of_range_pixels_floored(mode, maps):
    be = _backend(f"cim-{mode}", maps)
    assert isinstance(be, CimLikelihood) and be.cim_mode == mode and be.out_of_range == "floor"
    arr = be.array
    m = be.floor_margin_m  # the map's reach beyond the box (tests/test_localize_cim_margin.py)
    assert 0 < m < 0.3
    rng = np.random.default_rng(3)
    # particles whose pixels straddle the mapped box: some land outside it, some of those within the margin
    p = rng.uniform(ROOM[0] - 0.3, ROOM[1] + 0.3, (6, 200, 3)).astype(np.float32)
    codes = arr.evaluate(p, path="direct").codes.astype(np.int64)  # the DACs clip what is outside
    lo, hi = arr.mapping.lo_m, arr.mapping.hi_m
    outside = np.any((p < (lo - m).astype(np.float32)) | (p > (hi + m).astype(np.float32)), axis=2)
    near = ~outside & np.any((p < lo.astype(np.float32)) | (p > hi.astype(np.float32)), axis=2)
    assert 0 < outside.sum() < outside.size and near.any()
    codes[outside] = 0  # the digital front end knows these are out of range: the ADC's floor code
    a, b = arr.nats_per_code, arr.nats_offset
    np.testing.assert_array_equal(be.log_likelihood_pixels(p), codes * a + b)
    np.testing.assert_allclose(be.log_likelihood(p), codes.sum(axis=1) * a + p.shape[1] * b, rtol=1e-12)
    # inside the box the policy changes nothing
    inside = probes()
    np.testing.assert_array_equal(be.log_likelihood(inside), arr.log_likelihood(inside, out_of_range="clip"))
    # the clipping policy scores the outside pixels as the box's faces
    clip = CimLikelihood(arr, out_of_range="clip")
    assert np.all(clip.log_likelihood(p) >= be.log_likelihood(p))
    np.testing.assert_array_equal(clip.log_likelihood(p), arr.log_likelihood(p, path="direct"))
    report = be.chip_report(p.shape[0], p.shape[1])
    assert report["cim_mode"] == mode and report["energy_J"] > 0
    assert be.eq15_log_unit == -arr.ln_density_offset


def test_robust_wrapper_mixes_the_base_with_a_uniform_density(maps):
    be = _backend("hmgm+robust", maps)
    base = be.base
    volume = float(np.prod(np.ptp(ROOM, 0)))
    p = probes()
    expect = np.log((1 - OUTLIER_FRACTION) * np.exp(base.log_likelihood_pixels(p)) + OUTLIER_FRACTION / volume)
    np.testing.assert_allclose(be.log_likelihood_pixels(p), expect, rtol=1e-12)
    np.testing.assert_allclose(be.log_likelihood(p), expect.sum(axis=1), rtol=1e-12)
    assert be.name == "hmgm+robust" and be.eq15_log_unit == base.eq15_log_unit
    # the wrapper keeps the chip of a CIM backend
    cim = _backend("cim-banked", maps)
    wrapped = RobustLikelihood(cim, OUTLIER_FRACTION, volume)
    wrapped.log_likelihood(p)
    assert wrapped.cim_mode == "banked" and wrapped.chip_report(5, 120) == cim.chip_report(5, 120)
    assert be.chip_report(5, 120) is None


class _SumOnly:
    name = "sum-only"
    eq15_log_unit = 0.0

    def log_likelihood(self, points_world):
        return np.zeros(np.shape(points_world)[0])


def test_what_is_not_a_backend_is_refused_where_it_is_taken():
    from cimloc.geometry import PinholeCamera
    from cimloc.localize.backends import BackendError

    with pytest.raises(FilterError) as ei:
        ParticleFilter(object(), PinholeCamera.tum())
    assert ei.value.field == "backend"
    assert isinstance(_SumOnly(), LikelihoodBackend) and not isinstance(_SumOnly(), PixelBackend)
    with pytest.raises(BackendError, match="per-pixel"):
        RobustLikelihood(_SumOnly())
    with pytest.raises(BackendError) as ei:
        MapLikelihood(object(), "nothing")
    assert ei.value.field == "map"
    with pytest.raises(BackendError) as ei:
        CimLikelihood(object())
    assert ei.value.field == "cim"
