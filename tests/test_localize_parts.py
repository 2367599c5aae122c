"""Particle set, motion models, initialization, estimates, recovery and metrics of cimloc.localize."""

import numpy as np
import pytest

from cimloc.geometry import (
    pose_from_quat_trans,
    quat_align_vectors,
    quat_from_rotvec,
    quat_multiply,
    quat_to_rotmat,
    quat_to_rotvec,
    quat_weighted_mean,
    rotmat_to_euler,
)
from cimloc.localize.estimates import estimate_pose, weighted_quantile
from cimloc.localize.initialization import (
    FreeSpace,
    InitializationError,
    global_particles,
    gravity_aligned_quaternions,
    local_particles,
    simulate_imu_gravity,
)
from cimloc.localize.metrics import (
    ate_rmse,
    convergence_frame,
    position_errors,
    rotation_errors_deg,
    trajectory_metrics,
)
from cimloc.localize.motion import MotionError, NoisyOdometry, RandomWalk, odometry_increments
from cimloc.localize.particles import ParticleError, ParticleSet
from cimloc.localize.recovery import InjectionMonitor, RecoveryError


def _pose(rotvec, t):
    return pose_from_quat_trans(quat_from_rotvec(np.asarray(rotvec, float)), np.asarray(t, float))


def test_rotvec_maps_round_trip_and_match_rotation_matrix():
    rng = np.random.default_rng(0)
    rv = rng.normal(0, 1.0, (200, 3))
    rv[0] = 0.0
    rv[1] = [1e-10, 0, 0]
    back = quat_to_rotvec(quat_from_rotvec(rv))
    ang = np.linalg.norm(rv, axis=1)
    ok = ang < np.pi
    np.testing.assert_allclose(back[ok], rv[ok], atol=1e-9)
    # rotation about z by 90 deg takes x to y
    R = quat_to_rotmat(quat_from_rotvec(np.array([0, 0, np.pi / 2])))
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_particle_set_normalizes_and_validates():
    p = ParticleSet(np.zeros((3, 3)), np.tile([2.0, 0, 0, 0], (3, 1)), np.array([0.0, np.log(2), -np.inf]))
    np.testing.assert_allclose(p.weights, [1 / 3, 2 / 3, 0])
    np.testing.assert_allclose(p.quaternions[:, 0], 1.0)
    assert len(p.take([1, 1, 0, 2])) == 4
    with pytest.raises(ParticleError):
        ParticleSet(np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (2, 1)), np.zeros(3))
    with pytest.raises(ParticleError):
        ParticleSet(np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)), np.full(2, -np.inf))


def test_particle_euler_is_rotmat_to_euler_of_the_rotations_bit_for_bit():
    """The compiled matrix arithmetic with NumPy's arcsin and arctan2, gimbal-locked rows included,
    against the NumPy chain, and against the angles the rotations were built from."""
    from cimloc.geometry import euler_to_rotmat, rotmat_to_quat

    rng = np.random.default_rng(3)
    q = rng.normal(size=(4000, 4))
    roll, pitch, yaw = rng.uniform(-3, 3, 40), np.pi / 2 * rng.choice([-1.0, 1.0], 40), rng.uniform(-3, 3, 40)
    q[:40] = rotmat_to_quat(euler_to_rotmat(roll, pitch, yaw))  # gimbal lock: pitch +-90 degrees
    p = ParticleSet.uniform(np.zeros((4000, 3)), q)
    got = p.euler()
    np.testing.assert_array_equal(got, np.stack(rotmat_to_euler(quat_to_rotmat(p.quaternions)), axis=-1))
    np.testing.assert_allclose(np.abs(got[:40, 1]), np.pi / 2, atol=1e-6)
    np.testing.assert_allclose(euler_to_rotmat(*got.T), quat_to_rotmat(p.quaternions), atol=1e-9)
    assert got.shape == (4000, 3) and np.all(np.abs(got[40:, 1]) < np.pi / 2)


def test_random_walk_step_statistics():
    rng = np.random.default_rng(1)
    p = ParticleSet.uniform(np.zeros((20000, 3)), np.tile([1.0, 0, 0, 0], (20000, 1)))
    out = RandomWalk(sigma_pos_m=0.02, sigma_rot_rad=0.01).predict(p, rng)
    np.testing.assert_allclose(out.positions.std(axis=0), 0.02, rtol=0.03)
    np.testing.assert_allclose(quat_to_rotvec(out.quaternions).std(axis=0), 0.01, rtol=0.03)
    with pytest.raises(MotionError):
        RandomWalk(sigma_pos_m=-1)


def test_noisy_odometry_applies_the_increment_in_the_camera_frame():
    rng = np.random.default_rng(2)
    T0 = _pose([0, 0, np.pi / 2], [1.0, 2.0, 3.0])  # camera x axis points along world y
    u = _pose([0, 0, 0.1], [0.5, 0, 0])  # move 0.5 m along camera x, turn 0.1 rad
    p = ParticleSet.from_poses(np.repeat(T0[None], 5000, axis=0))
    out = NoisyOdometry().predict(p, rng, u)
    np.testing.assert_allclose(out.positions.mean(axis=0), [1.0, 2.5, 3.0], atol=0.005)
    yaw = rotmat_to_euler(out.rotations())[2]
    assert abs(np.mean(yaw) - (np.pi / 2 + 0.1)) < 0.003
    # noise grows with the motion: 0.002 + 0.1 * 0.5 + 0.02 * 0.1 m per axis
    np.testing.assert_allclose(out.positions.std(axis=0), 0.054, rtol=0.05)
    with pytest.raises(MotionError):
        NoisyOdometry().predict(p, rng, None)
    T = np.stack([T0, T0 @ u])
    np.testing.assert_allclose(odometry_increments(T)[1], u, atol=1e-12)


def test_free_space_and_global_particles():
    rng = np.random.default_rng(3)
    wall = np.stack(np.meshgrid(np.linspace(0, 4, 41), np.linspace(0, 3, 31), [2.0]), -1).reshape(-1, 3)
    fs = FreeSpace([[0, 0, 0], [4, 3, 4]], wall, clearance_m=0.5)
    p = global_particles(3000, rng, fs)
    d = np.linalg.norm(p.positions[:, None, :] - wall[None, :, :], axis=2).min(axis=1)
    assert np.all(d >= 0.5) and np.all(np.abs(p.positions[:, 2] - 2.0) > 0.45)
    assert np.all((p.positions >= 0) & (p.positions <= [4, 3, 4]))
    np.testing.assert_allclose(p.weights, 1 / 3000)
    # uniform over SO(3): the mean rotation matrix is close to zero
    assert np.abs(p.rotations().mean(axis=0)).max() < 0.05
    with pytest.raises(InitializationError, match="free space too small"):
        FreeSpace([[0, 0, 0], [1, 1, 1]], np.array([[0.5, 0.5, 0.5]]), clearance_m=5.0).sample(10, rng)
    with pytest.raises(InitializationError):
        FreeSpace([[0, 0, 0], [0, 1, 1]])


def test_gravity_prior_fixes_roll_and_pitch_and_leaves_yaw_uniform():
    rng = np.random.default_rng(4)
    g_w = np.array([0.0, 1.0, 0.0])
    T_true = _pose([0.3, -0.5, 0.2], [0, 0, 0])
    g_c = simulate_imu_gravity(T_true, g_w, 0.0, rng)
    np.testing.assert_allclose(T_true[:3, :3] @ g_c, g_w, atol=1e-12)
    q = gravity_aligned_quaternions(4000, g_c, g_w, 0.0, rng)
    R = quat_to_rotmat(q)
    np.testing.assert_allclose(np.einsum("kij,j->ki", R, g_c), np.tile(g_w, (4000, 1)), atol=1e-9)
    # the free angle about gravity is uniform: heading of the camera z axis around g_w
    z = R[:, :, 2]
    heading = np.arctan2(z[:, 0], z[:, 2])
    hist, _ = np.histogram(heading, bins=8, range=(-np.pi, np.pi))
    assert hist.min() > 0.8 * 500 and hist.max() < 1.2 * 500
    # with tilt noise the angle between R g_c and g_w has the stated spread
    q = gravity_aligned_quaternions(4000, g_c, g_w, 0.02, rng)
    cosang = np.einsum("kij,j->ki", quat_to_rotmat(q), g_c) @ g_w
    ang = np.arccos(np.clip(cosang, -1, 1))
    assert 0.015 < np.sqrt(np.mean(ang**2)) / np.sqrt(2) < 0.025
    q = quat_align_vectors(np.array([1.0, 0, 0]), np.array([-1.0, 0, 0]))
    np.testing.assert_allclose(quat_to_rotmat(q) @ [1, 0, 0], [-1, 0, 0], atol=1e-12)


def test_local_particles_spread_around_the_pose():
    rng = np.random.default_rng(5)
    T0 = _pose([0.1, 0.2, 0.3], [1, 2, 3])
    p = local_particles(5000, rng, T0, sigma_pos_m=0.05, sigma_rot_rad=0.02)
    np.testing.assert_allclose(p.poses()[0], T0, atol=1e-12)
    np.testing.assert_allclose(p.positions.std(axis=0), 0.05, rtol=0.05)
    q0 = quat_from_rotvec(np.array([0.1, 0.2, 0.3]))
    dev = quat_to_rotvec(quat_multiply(q0 * [1, -1, -1, -1], p.quaternions))
    np.testing.assert_allclose(dev.std(axis=0), 0.02, rtol=0.05)


def test_estimate_mean_bounds_covariance():
    rng = np.random.default_rng(6)
    K = 20000
    q0 = quat_from_rotvec(np.array([0.0, 0.0, 3.1]))  # near the yaw wrap-around
    qs = quat_multiply(q0, quat_from_rotvec(rng.normal(0, 0.05, (K, 3))))
    qs[::2] *= -1  # sign ambiguity must not matter
    pos = rng.normal([1, 2, 3], [0.1, 0.2, 0.3], (K, 3))
    est = estimate_pose(ParticleSet.uniform(pos, qs))
    np.testing.assert_allclose(est.T_mean[:3, 3], [1, 2, 3], atol=0.01)
    ang = np.degrees(np.arccos(np.clip((np.trace(quat_to_rotmat(q0).T @ est.T_mean[:3, :3]) - 1) / 2, -1, 1)))
    assert ang < 0.2
    np.testing.assert_allclose(np.sqrt(np.diag(est.covariance)), [0.1, 0.2, 0.3, 0.05, 0.05, 0.05], rtol=0.05)
    # 95 % bounds: +- 1.96 sigma; the yaw interval does not wrap
    np.testing.assert_allclose(est.upper[:3] - est.lower[:3], 2 * 1.96 * np.array([0.1, 0.2, 0.3]), rtol=0.05)
    assert 0 < est.upper[5] - est.lower[5] < 0.3
    assert est.ess == pytest.approx(K)
    # best particle is the heaviest
    lw = np.zeros(K)
    lw[7] = 5.0
    est = estimate_pose(ParticleSet(pos, qs, lw))
    np.testing.assert_allclose(est.T_best[:3, 3], pos[7])
    np.testing.assert_allclose(weighted_quantile(np.arange(5.0)[:, None], np.ones(5), (0.5,)), [[2.0]])
    np.testing.assert_allclose(np.abs(quat_weighted_mean(np.tile(q0, (3, 1)), np.ones(3) / 3)), np.abs(q0), atol=1e-12)


@pytest.mark.parametrize("rotvec", [[0.1, 0.2, 0.3], [0.0, 0.0, np.pi - 1e-3], [0.0, np.pi / 2, 0.0]])
def test_estimate_kernel_matches_the_numpy_formulas(rotvec):
    """The compiled estimate equals the formulas written with the NumPy geometry helpers,
    also at the yaw wrap-around and at gimbal lock."""
    rng = np.random.default_rng(9)
    K = 150
    qs = quat_multiply(quat_from_rotvec(np.array(rotvec)), quat_from_rotvec(rng.normal(0, 0.2, (K, 3))))
    p = ParticleSet(rng.normal(0, 1, (K, 3)), qs, rng.normal(0, 2, K))
    est = estimate_pose(p)
    w = p.weights
    q_mean = quat_weighted_mean(p.quaternions, w)
    p_mean = w @ p.positions
    drot = quat_to_rotvec(quat_multiply((q_mean * [1, -1, -1, -1])[None], p.quaternions))
    dev = np.concatenate([p.positions - p_mean, drot], axis=1)
    np.testing.assert_allclose(est.covariance, (dev * w[:, None]).T @ dev, atol=1e-12)
    np.testing.assert_allclose(est.T_mean, pose_from_quat_trans(q_mean, p_mean), atol=1e-12)
    eul_mean = np.array(rotmat_to_euler(quat_to_rotmat(q_mean)))
    d = np.angle(np.exp(1j * (p.euler() - eul_mean)))
    states = np.concatenate([p.positions, eul_mean + d], axis=1)
    order = np.argsort(states, axis=0)
    for a in range(6):
        xs, ws = states[order[:, a], a], w[order[:, a]]
        cdf = (np.cumsum(ws) - 0.5 * ws) / ws.sum()
        np.testing.assert_allclose([est.lower[a], est.upper[a]], np.interp([0.025, 0.975], cdf, xs), atol=1e-12)
    assert est.ess == pytest.approx(1.0 / np.sum(w * w))


def test_recovery_monitor_injects_when_likelihood_drops():
    mon = InjectionMonitor(alpha_slow=0.05, alpha_fast=0.5, max_fraction=0.3)
    lw = np.full(10, -np.log(10))
    fr = [mon.update(np.full(10, -2.0 * 100), 100, lw) for _ in range(30)]
    assert max(fr) == 0.0
    fr = [mon.update(np.full(10, -6.0 * 100), 100, lw) for _ in range(3)]
    assert fr[-1] > 0.2
    assert mon.update(np.full(10, -np.inf), 100, lw) == 0.3
    with pytest.raises(RecoveryError):
        InjectionMonitor(alpha_slow=0.5, alpha_fast=0.1)


def test_metrics_known_values():
    F = 10
    T_gt = np.repeat(np.eye(4)[None], F, axis=0)
    T_est = T_gt.copy()
    T_est[:, 0, 3] = np.r_[np.full(4, 1.0), np.full(6, 0.1)]
    T_est[:, :3, :3] = quat_to_rotmat(quat_from_rotvec(np.array([0, 0, np.deg2rad(10.0)])))
    np.testing.assert_allclose(position_errors(T_est, T_gt), T_est[:, 0, 3])
    np.testing.assert_allclose(rotation_errors_deg(T_est, T_gt), 10.0, atol=1e-6)
    assert ate_rmse(T_est, T_gt) == pytest.approx(np.sqrt((4 + 6 * 0.01) / 10))
    assert convergence_frame(T_est[:, 0, 3]) == 4
    assert convergence_frame(np.r_[0.1, 0.3]) is None
    assert convergence_frame(np.r_[0.1, 0.1]) == 0
    m = trajectory_metrics(T_est, T_gt)
    assert m["converged_frame"] == 4 and m["ate_rmse_converged_m"] == pytest.approx(0.1)
