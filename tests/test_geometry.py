"""cimloc.geometry: quaternion and pose algebra (hypothesis), the camera, eq. 5."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cimloc.errors import InputError
from cimloc.geometry import (
    GeometryError,
    PinholeCamera,
    backproject,
    depth_to_world,
    euler_to_rotmat,
    pose_compose,
    pose_from_quat_trans,
    pose_interpolate,
    pose_inverse,
    pose_to_quat_trans,
    project_points,
    quat_multiply,
    quat_normalize,
    quat_slerp,
    quat_to_rotmat,
    quat_validate,
    rotmat_to_euler,
    rotmat_to_quat,
    select_pixels,
    transform_points,
)

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
quats = arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 1e-3)
vec3 = arrays(np.float64, 3, elements=finite)


def same_rotation(q1, q2):
    return min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max())


@given(quats)
def test_quat_rotmat_round_trip(q):
    R = quat_to_rotmat(q)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    assert same_rotation(rotmat_to_quat(R), quat_normalize(q)) < 1e-9


@given(quats, quats)
def test_quat_multiply_matches_matrix_product(q1, q2):
    assert np.allclose(quat_to_rotmat(quat_multiply(q1, q2)), quat_to_rotmat(q1) @ quat_to_rotmat(q2), atol=1e-9)


@given(quats, vec3)
def test_pose_inverse_and_round_trip(q, t):
    T = pose_from_quat_trans(q, t)
    assert np.allclose(pose_compose(T, pose_inverse(T)), np.eye(4), atol=1e-9)
    assert np.allclose(pose_compose(pose_inverse(T), T), np.eye(4), atol=1e-9)
    q2, t2 = pose_to_quat_trans(T)
    assert same_rotation(q2, quat_normalize(q)) < 1e-9 and np.allclose(t2, t)


@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_euler_round_trip(roll, pitch, yaw):
    R = euler_to_rotmat(roll, pitch, yaw)
    assert np.allclose(euler_to_rotmat(*rotmat_to_euler(R)), R, atol=1e-9)
    r, p, y = rotmat_to_euler(R)
    assert np.allclose([r, p, y], [roll, pitch, yaw], atol=1e-6)


def test_euler_convention_is_zyx():
    # yaw of 90 degrees turns the body x axis onto world y; positive pitch tips x downwards
    assert np.allclose(euler_to_rotmat(0, 0, np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(euler_to_rotmat(0, np.pi / 2, 0) @ [1, 0, 0], [0, 0, -1])
    assert np.allclose(euler_to_rotmat(np.pi / 2, 0, 0) @ [0, 1, 0], [0, 0, 1])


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


def test_quat_validate_rejects_bad_input():
    with pytest.raises(GeometryError, match="zero-norm"):
        quat_validate([0, 0, 0, 0])
    with pytest.raises(GeometryError, match="non-finite") as exc:
        quat_validate([[1, 0, 0, 0], [np.nan, 0, 0, 0]], where="test input")
    assert exc.value.index == 1 and "test input" in str(exc.value)
    assert isinstance(exc.value, InputError)
    with pytest.raises(GeometryError, match=r"\(\.\.\., 4\)"):
        quat_validate([1, 0, 0])


def test_camera_presets_and_scaling():
    c = PinholeCamera.rgbd_scenes_v2()
    assert (c.fx, c.cx, c.cy, c.width, c.height, c.depth_scale) == (570.3, 320, 240, 640, 480, 1000)
    t = PinholeCamera.tum()
    assert (t.fx, t.cx, t.depth_scale) == (525.0, 319.5, 5000)
    h = t.scaled(0.5)
    assert (h.width, h.height) == (320, 240) and h.fx == pytest.approx(262.5) and h.cx == pytest.approx(159.5)
    # a pixel centre keeps its ray: the centre of the 2x2 block (0..1) maps to pixel 0 of the half image
    assert (0.5 - t.cx) / t.fx == pytest.approx((0 - h.cx) / h.fx)
    with pytest.raises(GeometryError, match="fx"):
        PinholeCamera(-1, 1, 0, 0, 10, 10, 1000)


def test_select_pixels_modes():
    d = np.zeros((6, 8), np.float32)
    d[1:5, 2:7] = 2.0
    d[3, 3] = np.nan
    v, u = select_pixels(d)
    assert v.size == 19 and np.all(d[v, u] > 0)
    v, u = select_pixels(d, mode="stride", stride=2)
    assert np.all(v % 2 == 0) and np.all(u % 2 == 0) and np.all(d[v, u] > 0)
    a = select_pixels(d, mode="random", n=5, rng=3)
    b = select_pixels(d, mode="random", n=5, rng=np.random.default_rng(3))
    assert np.array_equal(a[0], b[0]) and a[0].size == 5 and len(set(zip(*a))) == 5
    v, u = select_pixels(d, mode="count", n=40)
    assert v.size == 40 and np.all(d[v, u] > 0)
    with pytest.raises(GeometryError, match="rng"):
        select_pixels(d, mode="random", n=3)
    with pytest.raises(GeometryError, match="no valid pixel"):
        select_pixels(np.zeros((3, 3)), mode="count", n=3)
    with pytest.raises(GeometryError, match="mode"):
        select_pixels(d, mode="bogus")


def test_backproject_inverts_projection():
    cam = PinholeCamera.tum()
    rng = np.random.default_rng(0)
    d = rng.uniform(0.5, 5.0, size=cam.shape).astype(np.float32)
    v, u = select_pixels(d, mode="random", n=500, rng=rng)
    p = backproject(d, cam, v, u)
    assert p.dtype == np.float32 and p.shape == (500, 3)
    uu, vv, zz = project_points(p, cam)
    assert np.allclose(uu, u, atol=1e-3) and np.allclose(vv, v, atol=1e-3) and np.allclose(zz, d[v, u])


def test_transform_points_matches_numpy_for_many_poses():
    rng = np.random.default_rng(1)
    T = pose_from_quat_trans(rng.normal(size=(7, 4)), rng.normal(size=(7, 3)))
    p = rng.normal(size=(50, 3)).astype(np.float32)
    out = transform_points(T, p)
    ref = np.einsum("kij,nj->kni", T[:, :3, :3], p) + T[:, None, :3, 3]
    assert out.dtype == np.float32 and out.shape == (7, 50, 3)
    assert np.allclose(out, ref, atol=1e-5)
    buf = np.empty_like(out)
    assert transform_points(T, p, out=buf) is buf
    assert transform_points(T[0], p).shape == (50, 3)
    with pytest.raises(GeometryError, match="out"):
        transform_points(T, p, out=np.empty((7, 50, 3)))


def test_depth_of_a_plane_back_projects_onto_the_plane():
    """A fronto-parallel plane seen by a tilted camera: every world point lies on it."""
    cam = PinholeCamera.rgbd_scenes_v2().scaled(0.25)
    # camera 2 m above the floor z = 0, looking straight down (camera z = world -z)
    R = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [0.3, -0.2, 2.0]
    depth = np.full(cam.shape, 2.0, np.float32)
    pts = depth_to_world(depth, cam, T[None])
    assert pts.shape == (1, cam.width * cam.height, 3)
    assert np.allclose(pts[0, :, 2], 0.0, atol=1e-5)
