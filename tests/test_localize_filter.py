"""The particle filter step: weighting formulas, underflow, skipped frames, determinism, robustness.

The scene is an analytic box room with a pillar, a table and a shelf, rendered by exact ray casting, and the
likelihood a likelihood field (a Gaussian of the distance to the nearest surface sample):
real functions, small enough for fast tests.  Tracking on the procedural scene with the
real map backends is in ``test_localize_tracking.py``.
"""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from cimloc.geometry import PinholeCamera, pose_from_quat_trans, quat_from_rotvec
from cimloc.localize.backends import BackendError, MapLikelihood, RobustLikelihood, robust_pixel_log_likelihood
from cimloc.localize.filter import FilterConfig, FilterError, ParticleFilter, frame_points
from cimloc.localize.initialization import FreeSpace, local_particles
from cimloc.localize.metrics import position_errors
from cimloc.localize.motion import RandomWalk
from cimloc.localize.particles import ParticleSet
from cimloc.localize.resampling import kld_particle_count
from cimloc.localize.run import RunSettings, localize_sequence

ROOM = np.array([[-2.0, -1.2, -2.5], [2.5, 1.2, 2.0]])
# a pillar, a table standing on the floor (y points down) and a shelf on the left wall
BOXES = [
    np.array([[0.6, -1.2, 0.8], [1.1, 1.2, 1.3]]),
    np.array([[-0.5, 0.4, 0.9], [0.4, 1.2, 1.6]]),
    np.array([[-2.0, -0.6, -0.5], [-1.6, -0.3, 1.0]]),
]


def _box_hits(o, d, lo, hi, inside):
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - o) / d
        t2 = (hi - o) / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
    if inside:
        return tmax
    return np.where((tmax >= tmin) & (tmin > 0), tmin, np.inf)


def render(T_wc, camera):
    """Exact depth of the room and its boxes seen from ``T_wc`` (z-depth, metres)."""
    rays = camera.ray_directions().reshape(-1, 3)
    d = rays @ T_wc[:3, :3].T
    o = T_wc[:3, 3]
    t = _box_hits(o, d, ROOM[0], ROOM[1], True)
    for lo, hi in BOXES:
        t = np.minimum(t, _box_hits(o, d, lo, hi, False))
    return t.reshape(camera.shape).astype(np.float32)  # ray z-component is 1: t is the depth


def surface_samples(step=0.05):
    pts = []
    for lo, hi in [ROOM] + BOXES:
        for axis in range(3):
            for side in (lo[axis], hi[axis]):
                g = [np.arange(lo[a], hi[a] + 1e-9, step) for a in range(3)]
                g[axis] = np.array([side])
                pts.append(np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3))
    return np.concatenate(pts)


class LikelihoodField:
    """``log N(dist to surface; 0, sigma)`` per pixel, a real likelihood with ``score_samples``."""

    def __init__(self, points, sigma=0.05):
        self.tree = cKDTree(points)
        self.sigma = sigma
        self.means_ = points[::50]

    def score_samples(self, X):
        d, _ = self.tree.query(np.asarray(X, dtype=np.float64), k=1)
        return -0.5 * (d / self.sigma) ** 2 - np.log(np.sqrt(2 * np.pi) * self.sigma) - np.log(20.0)

    def log_likelihood_sum(self, points):
        P = np.asarray(points)
        return self.score_samples(P.reshape(-1, 3)).reshape(P.shape[:2]).sum(axis=1)


@pytest.fixture(scope="module")
def scene():
    cam = PinholeCamera.rgbd_scenes_v2().scaled(0.1)  # 64 x 48
    F = 30
    t = np.linspace(0, 1, F)
    pos = np.stack([-0.8 + 0.25 * t, 0.05 * np.sin(3 * t), -1.0 + 0.2 * t], axis=1)
    rv = np.stack([0.05 * np.sin(2 * t), 0.6 + 0.3 * t, np.zeros(F)], axis=1)  # looking towards the pillar
    poses = pose_from_quat_trans(quat_from_rotvec(rv), pos)
    depths = np.stack([render(T, cam) for T in poses])
    model = LikelihoodField(surface_samples())
    return cam, poses, depths, model


class _Seq:
    def __init__(self, cam, poses, depths):
        self.camera, self.poses, self.depths = cam, poses, depths
        self.timestamps = np.arange(len(poses)) / 30.0

    def __len__(self):
        return len(self.poses)

    def __getitem__(self, i):
        from types import SimpleNamespace

        return SimpleNamespace(timestamp=self.timestamps[i], depth_m=self.depths[i], T_wc=self.poses[i])


class _Constant:
    """A backend returning given log-likelihoods (to check the weighting arithmetic)."""

    name = "constant"
    eq15_log_unit = 0.0

    def __init__(self, values):
        self.values = np.asarray(values, dtype=np.float64)

    def log_likelihood(self, points_world):
        return self.values[: points_world.shape[0]]


def _filter(backend, cam, n_pixels, weighting="bayesian", overrides=None):
    """A filter with ``FilterConfig.local(n_pixels, weighting=...)`` and dotted ``overrides``."""
    cfg = FilterConfig.local(n_pixels, weighting=weighting).with_overrides(overrides or {})
    return ParticleFilter(backend, cam, config=cfg, rng=0)


def test_local_tracking_on_the_box_room(scene):
    cam, poses, depths, model = scene
    run = localize_sequence(
        _Seq(cam, poses, depths),
        MapLikelihood(model, "field"),
        settings=RunSettings(mode="local", n_particles=100),
        config=FilterConfig.local(128),
        seed=3,
    )
    err = position_errors(run.T_est, run.T_gt)
    assert err.max() < 0.1, err
    assert np.all(np.isfinite(run.covariance))


def test_same_seed_same_trajectory_other_seed_differs(scene):
    cam, poses, depths, model = scene
    seq = _Seq(cam, poses[:8], depths[:8])
    be = MapLikelihood(model, "field")
    cfg = FilterConfig.local(64)
    a = localize_sequence(seq, be, settings=RunSettings(n_particles=40), config=cfg, seed=11)
    b = localize_sequence(seq, be, settings=RunSettings(n_particles=40), config=cfg, seed=11)
    c = localize_sequence(seq, be, settings=RunSettings(n_particles=40), config=cfg, seed=12)
    np.testing.assert_array_equal(a.T_est, b.T_est)
    np.testing.assert_array_equal(a.lower, b.lower)
    assert not np.array_equal(a.T_est, c.T_est)


def test_all_zero_and_missing_frames_skip_the_update(scene):
    cam, poses, depths, model = scene
    d = depths[:10].copy()
    d[4] = 0.0
    seq = _Seq(cam, poses[:10], list(d))
    seq.depths[6] = None
    run = localize_sequence(
        seq,
        MapLikelihood(model, "field"),
        settings=RunSettings(n_particles=40),
        config=FilterConfig.local(64),
        seed=0,
    )
    assert run.n_pixels[4] == 0 and run.n_pixels[6] == 0 and run.n_pixels[5] == 64
    assert np.all(np.isfinite(run.T_est)) and np.all(np.isfinite(run.lower)) and np.all(np.isfinite(run.ess))
    assert position_errors(run.T_est, run.T_gt).max() < 0.1
    assert run.metrics()["skipped_frames"] == 2
    assert frame_points(np.zeros(cam.shape, np.float32), cam, 10, np.random.default_rng(0)) is None


def _particles(K, rng):
    return local_particles(K, rng, np.eye(4), sigma_pos_m=0.1, sigma_rot_rad=0.1)


@pytest.mark.parametrize("weighting", ["bayesian", "eq15"])
def test_weights_stay_finite_when_every_likelihood_underflows(scene, weighting):
    cam, poses, depths, _ = scene
    rng = np.random.default_rng(0)
    for values in (
        np.full(5, -np.inf),
        np.array([-1e300, -2e300, -5e299, -1e300, -3e300]),
        np.array([-1e5, -1e5 - 1000, -1e5 - 3, -np.inf, -1e5]),
    ):
        pf = _filter(_Constant(values), cam, 32, weighting)
        pf.initialize(_particles(5, rng))
        est = pf.step(depths[0])
        w = pf.particles.weights
        assert np.all(np.isfinite(w)) and w.sum() == pytest.approx(1.0)
        assert np.all(np.isfinite(est.T_mean)) and np.isfinite(est.ess)


def test_bayesian_weighting_follows_its_formula(scene):
    cam, _, depths, _ = scene
    rng = np.random.default_rng(1)
    ll = np.array([-300.0, -310.0, -305.0, -400.0])
    pf = _filter(
        _Constant(ll), cam, 64, overrides={"weighting.independent_pixels": 16, "resampling.ess_fraction": 0.01}
    )
    prior = np.log(np.array([0.1, 0.2, 0.3, 0.4]))
    pf.initialize(ParticleSet(_particles(4, rng).positions, _particles(4, rng).quaternions, prior))
    pf.step(depths[0])
    T = 64 / 16
    expected = np.exp(prior + ll / T)
    np.testing.assert_allclose(pf.particles.weights, expected / expected.sum(), rtol=1e-12)


def test_eq15_weighting_follows_its_formula(scene):
    cam, _, depths, _ = scene
    rng = np.random.default_rng(2)
    ll = np.array([-300.0, -310.0, -305.0, -400.0])
    be = _Constant(ll)
    be.eq15_log_unit = -2.0
    pf = _filter(be, cam, 64, "eq15", overrides={"resampling.ess_fraction": 0.01})
    pf.initialize(_particles(4, rng))
    pf.step(depths[0])
    ms = -ll / 64 + 2.0  # eq. 13: negative mean log-likelihood in the chip's unit
    inv = 1 / ms
    np.testing.assert_allclose(pf.particles.weights, inv / inv.sum(), rtol=1e-12)


def test_resampling_triggered_by_ess_and_kld_shrinks_a_concentrated_set(scene):
    cam, _, depths, _ = scene
    rng = np.random.default_rng(3)
    K = 400
    ll = np.full(K, -1e4)
    ll[:3] = -100.0
    pf = _filter(
        _Constant(ll), cam, 32, overrides={"kld.enabled": True, "kld.n_min": 20, "weighting.independent_pixels": 32}
    )
    pf.initialize(_particles(K, rng))
    pf.step(depths[0])
    # three distinct survivors occupy three KLD bins: Fox's bound for k = 3 (~93), far below K
    assert pf.info.resampled and len(pf.particles) == max(20, kld_particle_count(3, 0.05, 0.01, 20, 50000))
    assert len(pf.particles) < K / 4
    pf = _filter(_Constant(np.zeros(K)), cam, 32, overrides={"resampling.ess_fraction": 0.5})
    pf.initialize(_particles(K, rng))
    pf.step(depths[0])
    assert not pf.info.resampled  # equal likelihoods: ESS stays K


def test_pixel_budget_sets_the_pixels_drawn_per_frame(scene):
    cam, _, depths, _ = scene
    cfg = FilterConfig.local(256).with_overrides({"pixels.budget": 6400, "pixels.minimum": 16})
    pf = ParticleFilter(_Constant(np.zeros(400)), cam, config=cfg, rng=0)
    for K, expected in ((20, 256), (100, 64), (400, 16)):  # 6400 // K, clipped to [16, 256]
        pf.initialize(_particles(K, np.random.default_rng(K)))
        pf.step(depths[0])
        assert pf.info.n_pixels == expected
    with pytest.raises(FilterError, match="initialize"):
        ParticleFilter(_Constant([0.0]), PinholeCamera.tum()).step(None)


def test_robust_likelihood_survives_an_occluder(scene):
    cam, poses, depths, model = scene
    occluded = depths.copy()
    # a person-sized slab 0.8 m in front of the camera over the left third of every frame
    occluded[:, :, : cam.width // 3] = 0.8
    be = MapLikelihood(model, "field")
    fs = FreeSpace(ROOM)
    robust = RobustLikelihood(be, outlier_fraction=0.3, volume_m3=fs.volume_m3)
    settings = RunSettings(mode="local", n_particles=60)
    cfg = FilterConfig.local(96)
    plain = localize_sequence(_Seq(cam, poses, occluded), be, settings=settings, config=cfg, seed=5)
    rob = localize_sequence(_Seq(cam, poses, occluded), robust, settings=settings, config=cfg, seed=5)
    e_plain = position_errors(plain.T_est, plain.T_gt)
    e_rob = position_errors(rob.T_est, rob.T_gt)
    assert e_rob.max() < 0.12
    assert np.sqrt(np.mean(e_rob**2)) < np.sqrt(np.mean(e_plain**2))
    # the mixture formula itself
    ll = np.array([[-50.0, 2.0]])
    np.testing.assert_allclose(robust_pixel_log_likelihood(ll, 0.1, 10.0), np.log(0.9 * np.exp(ll) + 0.1 / 10.0))
    with pytest.raises(BackendError):
        RobustLikelihood(_Constant([0.0]))


def test_recovery_injects_particles_when_the_filter_is_kidnapped(scene):
    cam, poses, depths, model = scene
    from cimloc.localize.initialization import global_particles

    be = MapLikelihood(model, "field")
    fs = FreeSpace(ROOM, model.means_, clearance_m=0.3)
    rng = np.random.default_rng(7)
    T_wrong = poses[0].copy()
    T_wrong[:3, 3] += [1.0, 0.0, 1.2]  # the filter believes it is 1.6 m away
    cfg = FilterConfig.local(96, recovery=True).with_overrides(
        {"recovery.alpha_slow": 0.05, "recovery.alpha_fast": 0.5}
    )
    # the paper's fixed-noise walk keeps the kidnapped set where it is (the adaptive model's
    # noise grows with its corrections and spreads the set instead), so only injection helps
    pf = ParticleFilter(
        be, cam, motion=RandomWalk(), config=cfg, rng=1, injector=lambda n, r: global_particles(n, r, fs)
    )
    pf.initialize(local_particles(300, rng, T_wrong, sigma_pos_m=0.05, sigma_rot_rad=0.05))
    injected = []
    for i in range(len(poses)):
        pf.step(depths[i])
        injected.append(pf.info.injected)
    # the likelihood at the wrong pose is poor from the start, but the slow and fast averages
    # only part once the track keeps failing: injection follows within the sequence
    assert sum(injected) > 0
    assert np.all(np.isfinite(pf.particles.positions))
    with pytest.raises(FilterError, match="injector"):
        ParticleFilter(be, cam, config=cfg)


def test_converged_compares_the_spread_with_the_initial_sets(scene):
    cam, _, _, _ = scene
    from cimloc.localize.estimates import PoseEstimate
    from cimloc.localize.initialization import global_particles

    K = 2000
    pf = ParticleFilter(_Constant(np.zeros(K)), cam, motion=RandomWalk(), config=FilterConfig.for_global(K, 32), rng=0)
    start = global_particles(K, np.random.default_rng(4), FreeSpace(ROOM))
    pf.initialize(start)
    # the initial position spread by hand: per-axis standard deviation of equally weighted positions
    s_pos = np.sqrt(np.trace(np.cov(start.positions.T, bias=True)) / 3.0)
    np.testing.assert_allclose(pf._initial_spread[0], s_pos, rtol=1e-9)
    assert pf._initial_spread[1] > 0.5  # uniform yaw: radians of spread

    def est(pos_std, rot_std, updated=True):
        cov = np.diag([pos_std**2] * 3 + [rot_std**2] * 3)
        return PoseEstimate(np.eye(4), np.eye(4), np.zeros(6), np.zeros(6), cov, 1.0, K, updated)

    f = pf.config.handover.spread_fraction
    s_rot = pf._initial_spread[1]
    assert pf.converged(est(0.99 * f * s_pos, 0.99 * f * s_rot))
    assert not pf.converged(est(1.01 * f * s_pos, 0.5 * f * s_rot))  # position still spread
    assert not pf.converged(est(0.5 * f * s_pos, 1.01 * f * s_rot))  # yaw still ambiguous
    assert not pf.converged(est(0.0, 0.0, updated=False))  # a frame without depth decides nothing
    local = ParticleFilter(_Constant(np.zeros(K)), cam, config=FilterConfig.local(32), rng=0)
    local.initialize(start)
    assert not local.converged(est(0.0, 0.0))  # local mode never hands over


def test_hand_over_waits_for_handover_frames_compact_frames_in_a_row(scene, monkeypatch):
    """A set compact on fewer than ``handover.frames`` consecutive frames keeps searching."""
    cam, _, depths, _ = scene
    from cimloc.localize.initialization import global_particles

    K = 200
    for n, verdicts, handed in (
        (3, [True, True, False, True, True, False, True, True, True, True], 8),
        (1, [False, True, False], 1),
        (3, [True, True, False, True, True], None),
    ):
        cfg = FilterConfig.for_global(K, 16).with_overrides({"handover.frames": n})
        pf = ParticleFilter(_Constant(np.zeros(K)), cam, motion=RandomWalk(), config=cfg, rng=0)
        pf.initialize(global_particles(K, np.random.default_rng(4), FreeSpace(ROOM)))
        script = iter(verdicts)
        monkeypatch.setattr(pf, "converged", lambda est, script=script: next(script))
        for _ in verdicts:
            if pf.handover_frame is not None:
                break
            pf.step(depths[0])
        assert pf.handover_frame == handed, (n, verdicts)
        # the search's settings until then, the tracking's after
        assert pf.config == (cfg if handed is None else cfg.tracking())


def test_global_localization_hands_over_to_tracking(scene):
    cam, poses, depths, model = scene
    from cimloc.localize.motion import AdaptiveMotion

    K = 3000
    seq = _Seq(cam, poses, depths)
    be = MapLikelihood(model, "field")
    fs = FreeSpace(ROOM, model.means_, clearance_m=0.3)
    handed = {}

    def on_frame(i, fr, pf, est):
        if pf.handover_frame is not None and not handed:
            handed.update(
                frame=i, motion=type(pf.motion), odometry=pf.motion.odometry, config=pf.config, K=len(pf.particles)
            )

    cfg = FilterConfig.for_global(K, 48)
    run = localize_sequence(
        seq,
        be,
        settings=RunSettings(mode="global", n_particles=K),
        config=cfg,
        seed=2,
        free_space=fs,
        on_frame=on_frame,
    )
    assert run.extra["handover_frame"] == handed["frame"] < 20
    # after the hand-over: the adaptive motion model, no tempering, no roughening, the rest as before
    assert handed["motion"] is AdaptiveMotion and handed["odometry"] is None
    assert handed["config"] == cfg.tracking()
    assert handed["config"].weighting.min_ess_fraction is None and handed["config"].resampling.roughening == 0.0
    assert (handed["config"].kld, handed["config"].pixels) == (cfg.kld, cfg.pixels)
    err = position_errors(run.T_est, run.T_gt)
    assert err[handed["frame"] :].max() < 0.1, err
    # without the hand-over the run is the search alone to the end
    off = localize_sequence(
        seq,
        be,
        settings=RunSettings(mode="global", n_particles=K),
        config=cfg.with_overrides({"handover.enabled": False}),
        seed=2,
        free_space=fs,
        frames=5,
    )
    assert off.extra["handover_frame"] is None
    # nor with odometry: its increments move every particle already, and the run records it
    odo = localize_sequence(
        seq,
        be,
        settings=RunSettings(mode="global", n_particles=K, odometry="simulated"),
        config=cfg,
        seed=2,
        free_space=fs,
        frames=5,
    )
    assert odo.extra["handover_frame"] is None and odo.config["handover"]["enabled"] is False
