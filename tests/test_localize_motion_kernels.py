"""The adaptive motion model's compiled pose arithmetic against the NumPy forms of cimloc.geometry."""

import numpy as np

from cimloc.geometry import pose_from_quat_trans, quat_from_rotvec, quat_to_rotvec
from cimloc.geometry.poses import pose_compose, pose_inverse, pose_to_quat_trans
from cimloc.geometry.rotations import rotmat_to_quat
from cimloc.localize.estimates import PoseEstimate
from cimloc.localize.motion import AdaptiveMotion
from cimloc.localize.motion_kernels import compose_kernel, pose_quat_trans_kernel
from cimloc.localize.particles import ParticleSet


def _poses(rng, n, angle=1.0):
    return pose_from_quat_trans(quat_from_rotvec(rng.normal(0, angle, (n, 3))), rng.normal(0, 1, (n, 3)))


def test_quaternion_of_a_pose_is_shepperds_bit_for_bit_in_every_case():
    rng = np.random.default_rng(0)
    # angles near pi make x, y or z the largest component: every branch of Shepperd's method
    rv = rng.normal(0, 1, (400, 3))
    rv *= (rng.uniform(0, np.pi, 400) / np.linalg.norm(rv, axis=1))[:, None]
    T = pose_from_quat_trans(quat_from_rotvec(rv), rng.normal(0, 1, (400, 3)))
    ref_q, ref_t = pose_to_quat_trans(T)
    out = np.empty(7)
    cases = set()
    for k in range(len(T)):
        pose_quat_trans_kernel(T[k], out)
        assert np.array_equal(out[:4], ref_q[k]) and np.array_equal(out[4:], ref_t[k])
        m = T[k, :3, :3]
        cases.add(int(np.argmax([np.trace(m), m[0, 0], m[1, 1], m[2, 2]])))
    assert cases == {0, 1, 2, 3}
    assert np.array_equal(rotmat_to_quat(np.eye(3)), [1.0, 0.0, 0.0, 0.0])


def test_composition_is_the_matrix_product():
    rng = np.random.default_rng(1)
    A, B = _poses(rng, 2)
    out = np.empty((4, 4))
    compose_kernel(A, B, out)
    np.testing.assert_allclose(out, A @ B, rtol=0, atol=1e-15)


class _NumpyAdaptive:
    """AdaptiveMotion's bookkeeping written with the NumPy pose functions (its form before compiling)."""

    def __init__(self, m: AdaptiveMotion):
        self.m = m
        self.last = self.pred = self.ms = self.vel = self.inc = None
        self.spread = m._spread.copy()
        self.start = m._start.copy()

    def observe(self, T, cov):
        m = self.m
        self.spread = np.array([np.trace(cov[:3, :3]) / 3.0, np.trace(cov[3:, 3:]) / 3.0])
        if self.pred is not None:
            q, t = pose_to_quat_trans(pose_compose(pose_inverse(self.pred), T))
            c2 = np.array([t @ t, np.sum(quat_to_rotvec(q) ** 2)]) / 3.0
            self.ms = c2 if self.ms is None else (1.0 - m.rate) * self.ms + m.rate * c2
        if self.last is not None:
            q, t = pose_to_quat_trans(pose_compose(pose_inverse(self.last), T))
            step = np.concatenate([t, quat_to_rotvec(q)])
            vel = np.zeros(6) if self.vel is None else self.vel
            self.vel = (1.0 - m.smoothing) * vel + m.smoothing * step
            self.inc = pose_from_quat_trans(quat_from_rotvec(self.vel[3:]), self.vel[:3])
        self.last = T

    def increment(self):
        m = self.m
        inc = np.eye(4) if self.inc is None else self.inc
        if self.last is not None:
            self.pred = pose_compose(self.last, inc)
        floor2 = m.floor**2 * self.spread
        s = np.sqrt(np.maximum(self.start, floor2)) if self.ms is None else np.sqrt(m.gain**2 * self.ms + floor2)
        q, t = pose_to_quat_trans(inc)
        return q, t, s


def test_observe_and_increment_follow_the_numpy_composition():
    rng = np.random.default_rng(2)
    start = ParticleSet.from_poses(_poses(rng, 50, 0.05))
    m = AdaptiveMotion()
    m.reset(start)
    ref = _NumpyAdaptive(m)
    V = _poses(rng, 1, 0.05)[0]
    T = np.eye(4)
    for _ in range(30):
        q, t, s_pos, s_rot = m.increment()
        rq, rt, rs = ref.increment()
        np.testing.assert_allclose(np.concatenate([q, t]), np.concatenate([rq, rt]), rtol=0, atol=1e-12)
        np.testing.assert_allclose([s_pos, s_rot], rs, rtol=1e-12)
        if ref.pred is not None:
            np.testing.assert_allclose(m._pred, ref.pred, rtol=0, atol=1e-12)
        T = T @ V @ _poses(rng, 1, 0.01)[0]  # the estimate: a constant turn with jitter
        T[:3, 3] += rng.normal(0, 0.01, 3)
        cov = np.diag(rng.uniform(1e-5, 1e-3, 6))
        m.observe(PoseEstimate(T, T, np.zeros(6), np.zeros(6), cov, 1.0, 50))
        ref.observe(T, cov)
        np.testing.assert_allclose(m._spread, ref.spread, rtol=1e-15)
        if ref.ms is not None:
            np.testing.assert_allclose(m._ms, ref.ms, rtol=1e-9, atol=1e-18)
        if ref.vel is not None:
            np.testing.assert_allclose(m._vel, ref.vel, rtol=0, atol=1e-12)
            np.testing.assert_allclose(m._inc, ref.inc, rtol=0, atol=1e-12)
    assert ref.ms is not None and ref.vel is not None
