"""The filter's compiled step against its general path and against NumPy references, bit for bit.

The fused path (the step in a few compiled calls, :mod:`cimloc.localize.fused_step`, with
the CIM lookup tables scored inside the projection pass) must give the same trajectory as
the general path (the step piece by piece, world points written out,
``backend.log_likelihood``) for the same seeds, under every weighting, resampling, motion
and out-of-range setting, for the CIM and the float backends; the compiled
pixel draw, quaternion normalization and random-walk rotation must equal the NumPy forms
they replace (``np.flatnonzero``, ``quat_normalize``, ``quat_multiply(q, quat_from_rotvec(d))``).
"""

import numpy as np
import pytest

from cimloc.cim.modes import fit_map
from cimloc.datasets import procedural_scene
from cimloc.geometry import PinholeCamera, transform_points
from cimloc.geometry.rotations import quat_from_rotvec, quat_multiply, quat_normalize
from cimloc.localize.backends import CimLikelihood, CompiledBackend, RobustLikelihood
from cimloc.localize.filter import FilterConfig, ParticleFilter
from cimloc.localize.initialization import local_particles
from cimloc.localize.measure import BLOCK, draw_pixels, frame_points, project_log_likelihood
from cimloc.localize.particles import ParticleSet, normalized_quaternions
from cimloc.localize.pipeline import build_backend
from cimloc.localize.resampling import kld_resample, systematic


@pytest.fixture(scope="module")
def world():
    scene = procedural_scene(2, n_frames=8, n_points=6000, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.2))
    seq = scene.sequence()
    hmgm = fit_map(scene.cloud.points, "hmgm", n_components=24, max_iter=5, seed=0)
    return scene, seq, hmgm


def _frames(seq):
    return [f.depth_m for f in seq]


CONFIGS = {
    "paper": FilterConfig.local(185).with_overrides({"resampling.ess_fraction": 1.0}),
    "eq15": FilterConfig.local(185, weighting="eq15"),
    "global": FilterConfig.for_global(600, 128),
    "default": FilterConfig.local(185),
    "residual": FilterConfig.local(400, resampler="residual").with_overrides({"resampling.ess_fraction": 0.9}),
}


@pytest.mark.parametrize("policy", ["floor", "clip", "floor beyond a margin"])
@pytest.mark.parametrize("config", sorted(CONFIGS))
def test_fused_and_general_paths_give_the_same_trajectory(world, config, policy):
    scene, seq, hmgm = world
    be = build_backend("cim", hmgm, seed=0)
    kw = {"out_of_range": "floor", "floor_margin_m": 0.05} if policy.endswith("margin") else {"out_of_range": policy}
    backends = [CimLikelihood(be.array, cim_mode=be.cim_mode, **kw) for _ in range(2)]
    K = 600 if config == "global" else 100
    pfs = []
    for backend, fused in zip(backends, (True, False)):
        pf = ParticleFilter(backend, seq.camera, config=CONFIGS[config], rng=7, fused=fused)
        pf.initialize(local_particles(K, np.random.default_rng(1), scene.poses[0]))
        pfs.append(pf)
    frames = _frames(seq)
    for i in range(12):
        a, b = (pf.step(frames[i % len(frames)]) for pf in pfs)
        fa, fb = pfs
        assert fa.info.path == ("fused" if i > 0 else "general") and fb.info.path == "general"
        np.testing.assert_array_equal(fa.info.loglik, fb.info.loglik)
        for name in ("positions", "quaternions", "log_weights"):
            np.testing.assert_array_equal(getattr(fa.particles, name), getattr(fb.particles, name))
        for name in ("T_mean", "T_best", "lower", "upper", "covariance"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert a.ess == b.ess


def _same_step(a, b, fa, fb):
    assert fa.info.resampled == fb.info.resampled and fa.info.temperature == fb.info.temperature
    for name in ("positions", "quaternions", "log_weights"):
        np.testing.assert_array_equal(getattr(fa.particles, name), getattr(fb.particles, name))
    for name in ("T_mean", "T_best", "lower", "upper", "covariance"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.ess == b.ess and a.updated == b.updated


@pytest.mark.parametrize("motion", ["random-walk", "adaptive"])
@pytest.mark.parametrize("config", ["paper", "default", "residual", "global"])
def test_compiled_step_of_a_float_map_equals_the_general_step(world, config, motion):
    from cimloc.localize.motion import make_motion

    scene, seq, hmgm = world
    be = build_backend("hmgm", hmgm)
    K = 600 if config == "global" else 100
    pfs = []
    for fused in (True, False):
        pf = ParticleFilter(be, seq.camera, config=CONFIGS[config], rng=3, fused=fused, motion=make_motion(motion))
        pf.initialize(local_particles(K, np.random.default_rng(2), scene.poses[0]))
        pfs.append(pf)
    frames = _frames(seq)
    frames[3] = np.zeros_like(frames[3])  # no valid pixel: predict only
    for i in range(10):
        a, b = (pf.step(frames[i % len(frames)]) for pf in pfs)
        _same_step(a, b, *pfs)
        assert pfs[0].info.timings_s.keys() != pfs[1].info.timings_s.keys()  # the compiled step ran


def test_projected_likelihood_equals_the_backend_on_world_points(world):
    scene, seq, hmgm = world
    be = build_backend("cim", hmgm, seed=0)
    assert isinstance(be, CompiledBackend)
    assert not isinstance(RobustLikelihood(be), CompiledBackend)
    rng = np.random.default_rng(3)
    parts = local_particles(50, rng, scene.poses[1])
    pts = frame_points(seq[1].depth_m, seq.camera, 300, rng)
    pw = transform_points(parts.poses(), pts)
    ref = be.log_likelihood(pw)  # the first call records the chip activity; the entry point opens after it
    like, params = be.compiled_log_likelihood()
    ll, bad = project_log_likelihood(parts.quaternions, parts.positions, pts, like, params)
    assert bad == 0
    np.testing.assert_array_equal(ll, ref)


def test_compiled_entry_closed_before_the_first_frame(world):
    _, _, hmgm = world
    assert build_backend("cim", hmgm, seed=0).compiled_log_likelihood() is None


@pytest.mark.parametrize("shape", [(48, 64), (37, 53), (1, 7), (5, 3 * BLOCK + 1)])
def test_pixel_draw_equals_flatnonzero_of_the_valid_mask(shape):
    rng = np.random.default_rng(sum(shape))
    depth = rng.uniform(0.3, 4.0, shape).astype(np.float32)
    u = rng.random(shape)
    depth[u < 0.2] = 0.0
    depth[(u >= 0.2) & (u < 0.25)] = np.nan
    depth[(u >= 0.25) & (u < 0.3)] = np.inf
    depth[(u >= 0.3) & (u < 0.33)] = -1.0
    depth[(u >= 0.33) & (u < 0.35)] = -np.inf
    flat = np.flatnonzero(np.isfinite(depth) & (depth > 0))
    for dtype in (np.float32, np.float64):
        v, c = draw_pixels(depth.astype(dtype), 500, np.random.default_rng(9))
        ref = flat[np.random.default_rng(9).integers(0, flat.size, 500)]
        np.testing.assert_array_equal(v * shape[1] + c, ref)


@pytest.mark.parametrize("shape", [(48, 64), (120, 160), (3, 5 * BLOCK - 7)])
def test_pixel_draw_in_frames_with_full_blocks_and_large_holes(shape):
    """Whole valid blocks, empty blocks and large invalid regions (a band, a corner): the block
    search starts from a uniform-density guess, far from the pixel where the density is not."""
    rng = np.random.default_rng(shape[1])
    depth = rng.uniform(0.3, 4.0, shape).astype(np.float32)
    depth[: shape[0] // 3] = 0.0  # the top third invalid
    depth[shape[0] // 2 :, : shape[1] // 2] = np.nan  # a corner
    depth[rng.random(shape) < 0.02] = 0.0  # and a few scattered holes
    flat = np.flatnonzero(np.isfinite(depth) & (depth > 0))
    v, c = draw_pixels(depth, 2000, np.random.default_rng(3))
    ref = flat[np.random.default_rng(3).integers(0, flat.size, 2000)]
    np.testing.assert_array_equal(v * shape[1] + c, ref)
    one = np.zeros(shape, dtype=np.float32)
    one.flat[-1] = 1.0  # a single valid pixel, in the last block
    v, c = draw_pixels(one, 5, np.random.default_rng(0))
    assert np.all(v * shape[1] + c == one.size - 1)


def test_pixel_draw_of_integer_depths_and_an_empty_frame():
    depth = np.array([[0, 3, 0], [7, 0, 1]], dtype=np.uint16)
    v, u = draw_pixels(depth, 1000, np.random.default_rng(0))
    assert set(zip(v.tolist(), u.tolist())) == {(0, 1), (1, 0), (1, 2)}
    v, u = draw_pixels(np.zeros((4, 4)), 10, np.random.default_rng(0))
    assert v.size == 0 and u.size == 0


def test_quaternion_normalization_and_rotation_equal_numpy():
    rng = np.random.default_rng(5)
    q = rng.normal(size=(20000, 4))
    np.testing.assert_array_equal(normalized_quaternions(q, "q"), quat_normalize(q))
    d = rng.normal(0.0, 0.05, (20000, 3))
    d[:50] *= 1e-10  # the Taylor branch of sin(a/2)/a
    pos = rng.normal(size=(20000, 3))
    parts = ParticleSet.uniform(pos, q)
    moved = parts.perturbed(np.zeros((20000, 3)), d)
    np.testing.assert_array_equal(
        moved.quaternions, quat_normalize(quat_multiply(parts.quaternions, quat_from_rotvec(d)))
    )
    with pytest.raises(Exception, match="non-finite"):
        normalized_quaternions(np.array([[1.0, np.nan, 0.0, 0.0]]), "particle quaternions")


def _kld_reference(w, states, rng, bin_size, n_min, n_max):
    """Fox's KLD sampling with systematic batches, in plain Python (sets of bin tuples)."""
    from scipy import stats

    z = stats.norm.ppf(0.99)
    w = w / w.sum()
    chosen, keys, total, needed = [], set(), 0, n_min
    while total < needed and total < n_max:
        take = min(n_min, n_max - total)
        idx = systematic(w, rng, take)
        chosen.append(idx)
        total += take
        keys |= set(map(tuple, np.floor(states[idx] / bin_size).astype(np.int64)))
        k = len(keys)
        a = 2.0 / (9.0 * (k - 1)) if k > 1 else 0.0
        needed = (
            n_min if k <= 1 else int(np.clip(np.ceil((k - 1) / 0.1 * (1.0 - a + np.sqrt(a) * z) ** 3), n_min, n_max))
        )
    return np.sort(np.concatenate(chosen)[: max(needed, n_min)])


@pytest.mark.parametrize("dims", [3, 6])
def test_compiled_kld_resampling_equals_the_python_algorithm(dims):
    rng = np.random.default_rng(dims)
    for trial in range(10):
        K = int(rng.integers(20, 3000))
        w = rng.random(K) ** rng.uniform(1, 20)
        states = rng.normal(0, rng.uniform(0.01, 3), (K, dims))
        bins = np.full(dims, 0.15)
        n_min, n_max = int(rng.integers(1, 200)), int(rng.integers(200, 5000))
        ours = kld_resample(w, states, np.random.default_rng(trial), bin_size=bins, n_min=n_min, n_max=n_max)
        ref = _kld_reference(w, states, np.random.default_rng(trial), bins, n_min, n_max)
        np.testing.assert_array_equal(ours, ref)


def test_radix_argsort_is_the_merge_sort_permutation():
    from cimloc.localize.estimates import RADIX_SORT_MIN, stable_argsort

    rng = np.random.default_rng(4)
    for _ in range(60):
        n = int(rng.integers(1, 6 * RADIX_SORT_MIN))
        x = rng.normal(size=n) * 10.0 ** rng.integers(-300, 300)
        x[rng.random(n) < 0.3] = x[0]  # ties: the order among them is the input order
        x[rng.random(n) < 0.05] = 0.0
        x[rng.random(n) < 0.05] = -0.0  # equal to 0.0
        x[rng.random(n) < 0.02] = np.inf
        x[rng.random(n) < 0.02] = -np.inf
        np.testing.assert_array_equal(stable_argsort(x), np.argsort(x, kind="mergesort"))
