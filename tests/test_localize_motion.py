"""Motion models of eq. 4a: the adaptive constant-velocity model against hand-derived predictions,
its compiled kernel against the NumPy composition, and the paper's random walk unchanged."""

import numpy as np
import pytest

from cimloc.geometry import pose_from_quat_trans, quat_from_rotvec, quat_multiply, quat_to_rotmat, quat_to_rotvec
from cimloc.localize.estimates import PoseEstimate
from cimloc.localize.motion import (
    AdaptiveMotion,
    MotionError,
    NoisyOdometry,
    RandomWalk,
    make_motion,
    predict_increment_kernel,
)
from cimloc.localize.particles import ParticleSet
from cimloc.localize.run import RunError, RunSettings, _motion_model


def _pose(rotvec, t):
    return pose_from_quat_trans(quat_from_rotvec(np.asarray(rotvec, float)), np.asarray(t, float))


def _estimate(T, cov=None):
    z = np.zeros(6)
    return PoseEstimate(T, T, z, z, np.zeros((6, 6)) if cov is None else cov, 1.0, 1)


def _cloud(T, K):
    return ParticleSet.from_poses(np.repeat(T[None], K, axis=0))


def _feed(model, poses, K=2000, seed=0):
    """Run ``model`` like the filter does on a known trajectory of estimates; return the last prediction."""
    rng = np.random.default_rng(seed)
    model.reset(_cloud(poses[0], K))
    out = None
    for t, T in enumerate(poses):
        if t > 0:
            out = model.predict(_cloud(poses[t - 1], K), rng)
        model.observe(_estimate(T))
    return model.predict(_cloud(poses[-1], K), rng), out


def test_constant_velocity_prediction_and_noise_are_the_hand_derived_ones():
    V = _pose([0, 0, 0], [0.03, 0.0, 0.0])  # 3 cm per frame along camera x
    E0 = _pose([0.2, 0.1, 0.3], [1.0, 2.0, 0.5])
    poses = [E0, E0 @ V, E0 @ V @ V]
    m = AdaptiveMotion()
    nxt, _ = _feed(m, poses)
    # the velocity starts at rest and follows each step with weight smoothing = 0.3:
    # frame 1 predicted at E0 (correction 3 cm), velocity 0.3 V; frame 2 predicted at E1 + 0.9 cm
    # (correction 2.1 cm), velocity 0.7 * 0.3 V + 0.3 V = 0.51 V; the mean square correction per
    # axis (rate 0.3): 0.7 * 0.03^2 / 3 + 0.3 * 0.021^2 / 3
    s_pos, s_rot = m.sigmas
    assert s_pos == pytest.approx(m.gain * np.sqrt((0.7 * 0.03**2 + 0.3 * 0.021**2) / 3), rel=1e-9)
    assert s_rot == pytest.approx(0.0, abs=1e-9)
    expected = (poses[-1] @ _pose([0, 0, 0], [0.51 * 0.03, 0, 0]))[:3, 3]
    K = len(nxt)
    np.testing.assert_allclose(nxt.positions.mean(axis=0), expected, atol=4 * s_pos / np.sqrt(K))
    np.testing.assert_allclose(nxt.positions.std(axis=0), s_pos, rtol=0.06)


def test_constant_turn_is_predicted_in_the_body_frame():
    V = _pose([0, 0, 0.1], [0.05, 0.0, 0.0])  # forward 5 cm and 0.1 rad left per frame: a circle
    poses = [np.eye(4)]
    for _ in range(39):  # the smoothed velocity reaches the step to 0.7^39 = 1e-6 of it
        poses.append(poses[-1] @ V)
    m = AdaptiveMotion()
    nxt, _ = _feed(m, poses)
    # the body-frame step is the same every frame: the prediction is the next point of the circle
    # p_k = sum_{j<k} Rz(0.1 j) (0.05, 0, 0); heading 0.1 k
    k = 40
    ang = 0.1 * np.arange(k)
    p = 0.05 * np.array([np.cos(ang).sum(), np.sin(ang).sum(), 0.0])
    s_pos, s_rot = m.sigmas
    np.testing.assert_allclose(nxt.positions.mean(axis=0), p, atol=4 * s_pos / np.sqrt(len(nxt)) + 1e-6)
    yaw = quat_to_rotvec(nxt.quaternions)[:, 2]
    yaw = np.angle(np.exp(1j * (yaw - 0.1 * k)))  # wrapped to the expected heading
    assert np.mean(yaw) == pytest.approx(0.0, abs=4 * s_rot / np.sqrt(len(nxt)) + 1e-6)


def test_noise_grows_with_the_corrections_and_shrinks_without_them():
    m = AdaptiveMotion()
    m.reset(_cloud(np.eye(4), 4))
    rng = np.random.default_rng(0)
    m.observe(_estimate(np.eye(4)))
    m.predict(_cloud(np.eye(4), 4), rng)
    m.observe(_estimate(_pose([0, 0, 0], [0.1, 0, 0])))  # a 10 cm surprise
    big = m.sigmas[0]
    assert big == pytest.approx(np.sqrt(0.1**2 / 3), rel=1e-9)
    # the covariance of the estimate enters as a floor: floor * its per-axis spread
    cov = np.diag([4e-4] * 3 + [1e-4] * 3)
    for _ in range(40):
        m.predict(_cloud(np.eye(4), 4), rng)
        m.observe(_estimate(m._pred, cov))  # the prediction was exactly right
    s_pos, s_rot = m.sigmas
    assert s_pos == pytest.approx(np.hypot(m.gain * big * 0.7**20, m.floor * 0.02), rel=1e-2)
    assert s_rot == pytest.approx(m.floor * 0.01, rel=1e-2)
    with pytest.raises(MotionError):
        AdaptiveMotion(rate=0.0)
    with pytest.raises(MotionError):
        AdaptiveMotion(gain=-1.0)


def test_start_noise_is_the_initial_particle_spread():
    rng = np.random.default_rng(1)
    pos = rng.normal(0, 0.03, (5000, 3))
    q = quat_from_rotvec(rng.normal(0, 0.02, (5000, 3)))
    m = AdaptiveMotion()
    m.reset(ParticleSet.uniform(pos, q))
    s_pos, s_rot = m.sigmas
    assert s_pos == pytest.approx(0.03, rel=0.05) and s_rot == pytest.approx(0.02, rel=0.05)


def test_compiled_kernel_matches_the_numpy_composition():
    rng = np.random.default_rng(2)
    K = 50
    pos = rng.normal(0, 1, (K, 3))
    q = quat_from_rotvec(rng.normal(0, 1, (K, 3)))
    inc = _pose([0.05, -0.02, 0.1], [0.1, 0.02, -0.03])
    q_inc, t_inc = _quat(inc), np.ascontiguousarray(inc[:3, 3])  # as the filter passes it (one compile)
    n_pos, n_rot = rng.standard_normal((K, 3)), rng.standard_normal((K, 3))
    out_p, out_q = np.empty((K, 3)), np.empty((K, 4))
    predict_increment_kernel(pos, q, t_inc, q_inc, 0.01, 0.02, n_pos, n_rot, out_p, out_q)
    ref_p = pos + np.einsum("kij,kj->ki", quat_to_rotmat(q), t_inc + 0.01 * n_pos)
    ref_q = quat_multiply(quat_multiply(q, q_inc[None]), quat_from_rotvec(0.02 * n_rot))
    ref_q *= np.sign(ref_q[:, :1])
    np.testing.assert_allclose(out_p, ref_p, atol=1e-12)
    np.testing.assert_allclose(out_q, ref_q, atol=1e-12)


def _quat(T):
    from cimloc.geometry.poses import pose_to_quat_trans

    return pose_to_quat_trans(T)[0]


def test_odometry_replaces_the_velocity():
    m = AdaptiveMotion()
    m.reset(_cloud(np.eye(4), 10))
    m.observe(_estimate(np.eye(4)))
    u = _pose([0, 0.1, 0], [0, 0, 0.2])
    out = m.predict(_cloud(np.eye(4), 10), np.random.default_rng(0), u)
    np.testing.assert_allclose(out.positions, np.tile([0, 0, 0.2], (10, 1)), atol=1e-12)  # start spread 0
    with pytest.raises(MotionError):
        m.predict(_cloud(np.eye(4), 10), np.random.default_rng(0), np.eye(3))


def test_odometry_frames_take_the_odometry_model_and_missed_frames_the_velocity():
    m = make_motion("adaptive", odometry=True)
    start = _cloud(np.eye(4), 50)
    m.reset(start)
    m.observe(_estimate(np.eye(4)))
    u = _pose([0, 0, 0.02], [0.05, 0, 0])
    out = m.predict(start, np.random.default_rng(3), u)
    ref = NoisyOdometry().predict(start, np.random.default_rng(3), u)  # bit for bit: same draws, same model
    assert np.array_equal(out.positions, ref.positions) and np.array_equal(out.quaternions, ref.quaternions)
    # the estimate lands where the odometry said: no correction, and a velocity of 0.3 of the step
    m.observe(_estimate(u))
    missed = m.predict(_cloud(u, 50), np.random.default_rng(4), None)
    inc = _pose([0, 0, 0.3 * 0.02], [0.3 * 0.05, 0, 0])
    np.testing.assert_allclose(missed.positions, np.tile((u @ inc)[:3, 3], (50, 1)), atol=1e-12)  # noise 0


def test_random_walk_is_the_papers_stochastic_deviation_bit_for_bit():
    K = 100
    rng0 = np.random.default_rng(5)
    p = ParticleSet.from_poses(np.stack([_pose(rng0.normal(0, 1, 3), rng0.normal(0, 1, 3)) for _ in range(K)]))
    model = _motion_model(RunSettings(motion="random-walk"), odometry=False)
    assert model == RandomWalk(0.015, 0.015)
    out = model.predict(p, np.random.default_rng(7))
    rng = np.random.default_rng(7)
    d_pos, d_rot = rng.normal(0.0, 0.015, (K, 3)), rng.normal(0.0, 0.015, (K, 3))
    assert np.array_equal(out.positions, p.positions + d_pos)
    ref_q = ParticleSet(p.positions, quat_multiply(p.quaternions, quat_from_rotvec(d_rot)), p.log_weights).quaternions
    assert np.array_equal(out.quaternions, ref_q)


def test_motion_choices():
    assert isinstance(make_motion("adaptive"), AdaptiveMotion)
    assert isinstance(make_motion("random-walk", odometry=True), NoisyOdometry)
    with_odometry = make_motion("adaptive", odometry=True)  # odometry: noise sized by the motion
    assert isinstance(with_odometry, AdaptiveMotion) and with_odometry.odometry == NoisyOdometry()
    assert isinstance(_motion_model(RunSettings(), odometry=False), AdaptiveMotion)
    assert RunSettings(odometry=True).odometry == "auto" and RunSettings(odometry=False).odometry == "none"
    with pytest.raises(MotionError):
        make_motion("teleport")
    with pytest.raises(RunError):
        RunSettings(motion="teleport")
