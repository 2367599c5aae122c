"""cimloc.geometry.poses: 4x4 pose algebra (against SciPy's Rotation and NumPy) and eq. 5b."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation, Slerp

from cimloc.geometry.errors import GeometryError
from cimloc.geometry.poses import (
    pose_compose,
    pose_from_quat_trans,
    pose_from_rotmat_trans,
    pose_interpolate,
    pose_inverse,
    pose_to_quat_trans,
    pose_to_xyz_rpy,
    pose_validate,
    transform_points,
)
from cimloc.geometry.rotations import quat_normalize, quat_slerp

TOL = 1e-12
finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
quats = arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 1e-3)
vec3 = arrays(np.float64, 3, elements=finite)


def same_rotation(q1, q2):
    return min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max())


@pytest.fixture(scope="module")
def rand():
    rng = np.random.default_rng(21)
    r = Rotation.random(200, rng=rng)
    t = rng.normal(size=(200, 3))
    return r, r.as_quat(canonical=True, scalar_first=True), t


def test_pose_from_quat_trans_and_back_agree_with_scipy(rand):
    r, q, t = rand
    T = pose_from_quat_trans(q, t)
    assert np.abs(T[:, :3, :3] - r.as_matrix()).max() < TOL
    assert np.array_equal(T[:, :3, 3], t) and np.array_equal(T[:, 3], np.tile([0.0, 0, 0, 1], (200, 1)))
    q2, t2 = pose_to_quat_trans(T)
    assert np.abs(q2 - q).max() < TOL and np.array_equal(t2, t)
    assert np.array_equal(pose_from_rotmat_trans(T[:, :3, :3], t), T)
    # one rotation broadcast against many translations
    assert pose_from_rotmat_trans(np.eye(3), t).shape == (200, 4, 4)


def test_pose_inverse_and_compose_agree_with_scipy(rand):
    r, q, t = rand
    T = pose_from_quat_trans(q, t)
    inv = pose_inverse(T)
    assert np.abs(inv - np.linalg.inv(T)).max() < 1e-12
    assert np.abs(inv[:, :3, :3] - r.inv().as_matrix()).max() < TOL
    assert np.abs(inv[:, :3, 3] + r.inv().apply(t)).max() < TOL
    AB = pose_compose(T, T[::-1])
    assert np.abs(AB[:, :3, :3] - (r * r[::-1]).as_matrix()).max() < TOL
    assert np.abs(AB[:, :3, 3] - (r.apply(t[::-1]) + t)).max() < TOL


def test_pose_interpolate_agrees_with_scipys_slerp(rand):
    r, q, t = rand
    T = pose_from_quat_trans(q, t)
    s = np.array([0.0, 0.25, 0.5, 1.0])
    for i in range(0, 20, 2):
        Ts = pose_interpolate(T[i], T[i + 1], s)
        ref = Slerp([0.0, 1.0], Rotation.concatenate([r[i], r[i + 1]]))(s)
        assert np.abs(Ts[:, :3, :3] - ref.as_matrix()).max() < TOL
        assert np.abs(Ts[:, :3, 3] - ((1 - s)[:, None] * t[i] + s[:, None] * t[i + 1])).max() < TOL
        assert np.abs(Ts[0] - T[i]).max() < TOL and np.abs(Ts[-1] - T[i + 1]).max() < TOL


def test_pose_to_xyz_rpy_agrees_with_scipys_euler(rand):
    r, q, t = rand
    s = pose_to_xyz_rpy(pose_from_quat_trans(q, t))
    ypr = r.as_euler("ZYX")
    assert s.shape == (200, 6) and np.array_equal(s[:, :3], t)
    d = np.angle(np.exp(1j * (s[:, 3:] - ypr[:, ::-1])))
    assert np.abs(d).max() < TOL


def test_pose_validate_rejects_bad_poses():
    T = np.tile(np.eye(4), (3, 1, 1))
    assert pose_validate(T) is not None
    T[2, 3, 0] = 0.5
    with pytest.raises(GeometryError, match="last row") as exc:
        pose_validate(T, where="poses")
    assert exc.value.index == 2 and "poses" in str(exc.value)
    T[1, 0, 0] = np.inf
    with pytest.raises(GeometryError, match="non-finite") as exc:
        pose_validate(T)
    assert exc.value.index == 1
    with pytest.raises(GeometryError, match=r"\(\.\.\., 4, 4\)"):
        pose_validate(np.eye(3))
    with pytest.raises(GeometryError, match="translation"):
        pose_from_quat_trans([1.0, 0, 0, 0], [np.nan, 0, 0])


@given(quats, vec3)
def test_pose_inverse_and_round_trip(q, t):
    T = pose_from_quat_trans(q, t)
    assert np.allclose(pose_compose(T, pose_inverse(T)), np.eye(4), atol=1e-9)
    assert np.allclose(pose_compose(pose_inverse(T), T), np.eye(4), atol=1e-9)
    q2, t2 = pose_to_quat_trans(T)
    assert same_rotation(q2, quat_normalize(q)) < 1e-9 and np.allclose(t2, t)


@settings(max_examples=50)
@given(quats, quats, vec3, vec3, st.floats(0, 1))
def test_slerp_and_pose_interpolation(q0, q1, t0, t1, s):
    T0, T1 = pose_from_quat_trans(q0, t0), pose_from_quat_trans(q1, t1)
    assert np.allclose(pose_interpolate(T0, T1, 0.0), T0, atol=1e-9)
    assert np.allclose(pose_interpolate(T0, T1, 1.0), T1, atol=1e-9)
    Ts = pose_interpolate(T0, T1, s)
    assert np.allclose(Ts[:3, 3], (1 - s) * t0 + s * t1)
    # the rotation angle from q0 grows linearly along the short arc
    qa, qb = quat_normalize(q0), quat_normalize(q1)
    full = 2 * np.arccos(min(abs(np.dot(qa, qb)), 1.0))
    qs = quat_slerp(qa, qb, s)
    part = 2 * np.arccos(min(abs(np.dot(qa, qs)), 1.0))
    assert part == pytest.approx(s * full, abs=1e-6)


def test_transform_points_is_numpys_ieee_float32_sum_bit_for_bit():
    # fastmath's fused multiply-adds rounded about half of these coordinates differently
    rng = np.random.default_rng(7)
    q = rng.normal(size=(64, 4))
    T = pose_from_quat_trans(q / np.linalg.norm(q, axis=1, keepdims=True), 3 * rng.normal(size=(64, 3)))
    p = (2 * rng.normal(size=(2000, 3))).astype(np.float32)
    R, t = T[:, :3, :3].astype(np.float32), T[:, :3, 3].astype(np.float32)
    ref = np.stack(
        [((R[:, None, i, 0] * p[:, 0] + R[:, None, i, 1] * p[:, 1]) + R[:, None, i, 2] * p[:, 2]) + t[:, None, i]
         for i in range(3)],
        axis=-1,
    )  # fmt: skip
    assert ref.dtype == np.float32
    np.testing.assert_array_equal(transform_points(T, p), ref)


def test_transform_points_matches_numpy_and_scipy_for_many_poses(rand):
    r, q, t = rand
    rng = np.random.default_rng(1)
    T = pose_from_quat_trans(q[:7], t[:7])
    p = rng.normal(size=(50, 3)).astype(np.float32)
    out = transform_points(T, p)
    ref = np.einsum("kij,nj->kni", T[:, :3, :3], p) + T[:, None, :3, 3]
    assert out.dtype == np.float32 and out.shape == (7, 50, 3)
    assert np.allclose(out, ref, atol=1e-5)
    for k in range(7):  # float32 arithmetic: agreement to float32 precision
        assert np.abs(out[k] - (r[k].apply(p.astype(np.float64)) + t[k])).max() < 1e-5
    buf = np.empty_like(out)
    assert transform_points(T, p, out=buf) is buf
    assert transform_points(T[0], p).shape == (50, 3)
    with pytest.raises(GeometryError, match="out"):
        transform_points(T, p, out=np.empty((7, 50, 3)))
    with pytest.raises(GeometryError, match="points"):
        transform_points(T, p[:, :2])
