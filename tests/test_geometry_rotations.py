"""cimloc.geometry.rotations: every hand-written rotation function against SciPy's Rotation.

Random rotations plus the edge cases each formula has a branch for: the identity, half
turns (w = 0), tiny angles (Taylor branches), gimbal lock for Euler angles, the sign of w.
The compiled ``*_nb`` forms are called from Python on the same inputs.
"""

import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation, Slerp

from cimloc.errors import InputError
from cimloc.geometry.errors import GeometryError
from cimloc.geometry.rotations import (
    euler_to_rotmat,
    quat_align_vectors,
    quat_conjugate,
    quat_from_rotvec,
    quat_multiply,
    quat_multiply_nb,
    quat_normalize,
    quat_slerp,
    quat_to_euler_nb,
    quat_to_rotmat,
    quat_to_rotvec,
    quat_to_rotvec_nb,
    quat_validate,
    quat_weighted_mean,
    rotmat_to_euler,
    rotmat_to_quat,
)

TOL = 1e-12
finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
quats = arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 1e-3)
vec3 = arrays(np.float64, 3, elements=finite)


def scipy_rot(q) -> Rotation:
    return Rotation.from_quat(np.asarray(q, dtype=np.float64), scalar_first=True)


def scipy_quat(r: Rotation) -> np.ndarray:
    return r.as_quat(canonical=True, scalar_first=True)


def rotation_distance(q1, q2) -> np.ndarray:
    """Largest component difference of two quaternion batches, up to the sign of each row."""
    q1, q2 = np.atleast_2d(q1), np.atleast_2d(q2)
    return np.minimum(np.abs(q1 - q2).max(axis=-1), np.abs(q1 + q2).max(axis=-1))


def wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))


@pytest.fixture(scope="module")
def rand():
    """500 uniform random rotations as SciPy objects and as (w, x, y, z), sign-mixed and unnormalized."""
    rng = np.random.default_rng(11)
    r = Rotation.random(500, rng=rng)
    q = scipy_quat(r)
    scale = rng.uniform(0.2, 5.0, (500, 1)) * rng.choice([-1.0, 1.0], (500, 1))
    return r, q, q * scale


def half_turns():
    """Rotations by pi about the axes and about a generic axis: w = 0."""
    axes = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [1.0, -2.0, 0.5], [0, 1.0, 1.0]])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return np.pi * axes


# --------------------------------------------------------------------------- quaternions


def test_quat_normalize_is_scipys_canonical_quaternion(rand):
    r, q, q_scaled = rand
    assert np.abs(quat_normalize(q_scaled) - scipy_quat(scipy_rot(q_scaled))).max() < TOL
    # the sign of w: q and -q are one rotation and normalize to the same w >= 0 quaternion
    assert np.array_equal(quat_normalize(-q_scaled), quat_normalize(q_scaled))
    assert np.all(quat_normalize(-q)[:, 0] >= 0)
    assert np.array_equal(quat_normalize([2.0, 0, 0, 0]), [1.0, 0, 0, 0])


def test_quat_conjugate_is_the_inverse(rand):
    r, q, _ = rand
    assert np.abs(quat_normalize(quat_conjugate(q)) - scipy_quat(r.inv())).max() < TOL


def test_quat_multiply_is_scipys_composition(rand):
    r, q, _ = rand
    r2 = r[::-1]
    prod = quat_multiply(q, q[::-1])
    assert np.abs(np.linalg.norm(prod, axis=1) - 1.0).max() < TOL
    assert np.abs(quat_normalize(prod) - scipy_quat(r * r2)).max() < TOL
    # broadcasting one quaternion against a batch, and the identity
    assert np.abs(quat_normalize(quat_multiply(q[0], q)) - scipy_quat(r[0] * r)).max() < TOL
    assert np.array_equal(quat_multiply([1.0, 0, 0, 0], q), q)


def test_quat_to_rotmat_is_scipys_matrix(rand):
    r, q, q_scaled = rand
    assert np.abs(quat_to_rotmat(q_scaled) - r.as_matrix()).max() < TOL
    assert np.array_equal(quat_to_rotmat([1.0, 0, 0, 0]), np.eye(3))
    v = np.random.default_rng(0).normal(size=(500, 3))
    assert np.abs(np.einsum("kij,kj->ki", quat_to_rotmat(q), v) - r.apply(v)).max() < TOL * 10
    h = Rotation.from_rotvec(half_turns())
    assert np.abs(quat_to_rotmat(scipy_quat(h)) - h.as_matrix()).max() < TOL


def test_rotmat_to_quat_is_scipys_from_matrix(rand):
    r, q, _ = rand
    assert np.abs(rotmat_to_quat(r.as_matrix()) - scipy_quat(r)).max() < TOL
    assert np.array_equal(rotmat_to_quat(np.eye(3)), [1.0, 0, 0, 0])
    # half turns (w = 0: the quaternion's sign is a convention) and just short of them
    for rv in (half_turns(), half_turns() * (1 - 1e-9)):
        h = Rotation.from_rotvec(rv)
        assert rotation_distance(rotmat_to_quat(h.as_matrix()), scipy_quat(h)).max() < TOL
    # leading shape kept
    assert rotmat_to_quat(r.as_matrix().reshape(5, 100, 3, 3)).shape == (5, 100, 4)


def test_quat_from_rotvec_is_scipys_exponential_map(rand):
    r, q, _ = rand
    rv = r.as_rotvec()
    assert np.abs(quat_from_rotvec(rv) - q).max() < TOL
    assert np.array_equal(quat_from_rotvec(np.zeros(3)), [1.0, 0, 0, 0])
    # the Taylor branch below 1e-8 rad and the half turn
    for v in (np.array([3e-9, -1e-9, 2e-9]), np.array([1e-7, 0, 0]), half_turns()):
        assert rotation_distance(quat_from_rotvec(v), scipy_quat(Rotation.from_rotvec(v))).max() < TOL
    # angles beyond pi give w < 0 (not canonical) but the same rotation
    big = np.array([0.0, 4.0, 3.0])
    assert quat_from_rotvec(big)[0] < 0
    assert rotation_distance(quat_from_rotvec(big), scipy_quat(Rotation.from_rotvec(big))).max() < TOL


def test_quat_to_rotvec_is_scipys_logarithmic_map(rand):
    r, q, q_scaled = rand
    assert np.abs(quat_to_rotvec(q_scaled) - r.as_rotvec()).max() < TOL
    assert np.array_equal(quat_to_rotvec([1.0, 0, 0, 0]), np.zeros(3))
    tiny = np.array([1.0, 1e-14, -2e-14, 5e-15])
    assert np.abs(quat_to_rotvec(tiny) - scipy_rot(tiny).as_rotvec()).max() < 1e-20
    # a half turn: the angle is pi and the vector names the same rotation
    for rv in half_turns():
        back = quat_to_rotvec(scipy_quat(Rotation.from_rotvec(rv)))
        assert np.linalg.norm(back) == pytest.approx(np.pi, abs=TOL)
        assert np.abs(Rotation.from_rotvec(back).as_matrix() - Rotation.from_rotvec(rv).as_matrix()).max() < TOL


def test_quat_slerp_is_scipys_slerp(rand):
    r, q, _ = rand
    ts = np.linspace(0.0, 1.0, 7)
    for i in range(0, 40, 2):
        ref = Slerp([0.0, 1.0], Rotation.concatenate([r[i], r[i + 1]]))(ts)
        got = quat_slerp(q[i], q[i + 1], ts)
        assert np.abs(got - scipy_quat(ref)).max() < TOL
        # endpoints: t = 0 is q0, t = 1 is q1, whatever the sign q1 is given with
        assert np.abs(quat_slerp(q[i], -q[i + 1], 0.0) - q[i]).max() < TOL
        assert np.abs(quat_slerp(q[i], -q[i + 1], 1.0) - q[i + 1]).max() < TOL
    # a batch of pairs with one t each
    t = np.random.default_rng(1).uniform(0, 1, 250)
    got = quat_slerp(q[:250], q[250:], t)
    step = (r[:250].inv() * r[250:]).as_rotvec()
    ref = r[:250] * Rotation.from_rotvec(t[:, None] * step)
    assert np.abs(got - scipy_quat(ref)).max() < TOL
    # identical rotations stay put
    assert np.abs(quat_slerp(q[3], q[3], 0.4) - q[3]).max() < TOL


def test_quat_weighted_mean_is_scipys_mean(rand):
    r, q, q_scaled = rand
    rng = np.random.default_rng(3)
    # a cloud around one rotation (with signs mixed: q and -q are the same particle), and a uniform one
    centre = Rotation.from_rotvec([0.3, -2.0, 1.1])
    cloud = centre * Rotation.from_rotvec(rng.normal(0, 0.3, (300, 3)))
    qc = scipy_quat(cloud) * rng.choice([-1.0, 1.0], (300, 1))
    for quats_, rots in ((qc, cloud), (q, r)):
        w = rng.uniform(0, 1, len(rots))
        w /= w.sum()
        assert np.abs(quat_weighted_mean(quats_, w) - scipy_quat(rots.mean(weights=w))).max() < TOL
    # one particle carrying all the weight is the mean; equal copies average to themselves
    w = np.zeros(500)
    w[7] = 1.0
    assert np.abs(quat_weighted_mean(q, w) - q[7]).max() < TOL
    assert np.abs(quat_weighted_mean(np.tile(-q[4], (5, 1)), np.full(5, 0.2)) - q[4]).max() < TOL


def test_quat_align_vectors_is_scipys_shortest_arc():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(200, 3))
    b = rng.normal(size=(200, 3))
    got = quat_align_vectors(a, b)
    ref = np.stack([scipy_quat(Rotation.align_vectors(b[i][None], a[i][None])[0]) for i in range(200)])
    assert np.abs(got - ref).max() < TOL
    # parallel: the identity; antiparallel: a half turn about an axis orthogonal to a
    assert np.abs(quat_align_vectors([0, 0, 2.0], [0, 0, 1.0]) - [1.0, 0, 0, 0]).max() < TOL
    for v in ([1.0, 0, 0], [0, 0, 1.0], [1.0, 2.0, -0.5]):
        v = np.asarray(v) / np.linalg.norm(v)
        qa = quat_align_vectors(v, -v)
        assert abs(qa[0]) < TOL and abs(np.dot(qa[1:], v)) < TOL
        assert np.abs(quat_to_rotmat(qa) @ v + v).max() < TOL
    with pytest.raises(GeometryError, match="non-zero 3-vector"):
        quat_align_vectors([0, 0, 0], [1.0, 0, 0])


# --------------------------------------------------------------------------- Euler angles


def test_euler_to_rotmat_is_scipys_intrinsic_zyx(rand):
    r, _, _ = rand
    ypr = r.as_euler("ZYX")
    assert np.abs(euler_to_rotmat(ypr[:, 2], ypr[:, 1], ypr[:, 0]) - r.as_matrix()).max() < TOL
    for pitch in (np.pi / 2, -np.pi / 2):
        ref = Rotation.from_euler("ZYX", [0.4, pitch, -1.1]).as_matrix()
        assert np.abs(euler_to_rotmat(-1.1, pitch, 0.4) - ref).max() < TOL
    assert np.array_equal(euler_to_rotmat(0.0, 0.0, 0.0), np.eye(3))


def test_rotmat_to_euler_is_scipys_intrinsic_zyx(rand):
    r, _, _ = rand
    roll, pitch, yaw = rotmat_to_euler(r.as_matrix())
    ypr = r.as_euler("ZYX")
    assert np.abs(wrap(roll - ypr[:, 2])).max() < TOL
    assert np.abs(pitch - ypr[:, 1]).max() < TOL
    assert np.abs(wrap(yaw - ypr[:, 0])).max() < TOL
    assert [float(a) for a in rotmat_to_euler(np.eye(3))] == [0.0, 0.0, 0.0]
    # half turns about each axis land on the branch cuts of roll and yaw
    for rv in half_turns()[:3]:
        h = Rotation.from_rotvec(rv)
        got = np.array(rotmat_to_euler(h.as_matrix()))
        assert np.abs(euler_to_rotmat(*got) - h.as_matrix()).max() < TOL


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2])
def test_rotmat_to_euler_at_gimbal_lock_puts_the_turn_into_yaw_as_scipy_does(pitch):
    R = Rotation.from_euler("ZYX", [0.7, pitch, 0.3])
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Gimbal lock detected")
        ypr = R.as_euler("ZYX")
    roll, p, yaw = rotmat_to_euler(R.as_matrix())
    assert roll == 0.0 and ypr[2] == 0.0
    assert abs(p - ypr[1]) < TOL and abs(wrap(yaw - ypr[0])) < TOL
    assert np.abs(euler_to_rotmat(roll, p, yaw) - R.as_matrix()).max() < TOL


# --------------------------------------------------------------------------- compiled forms


def test_quat_multiply_nb_is_scipys_composition(rand):
    r, q, _ = rand
    for i in range(0, 500, 5):
        got = np.array(quat_multiply_nb(*q[i], *q[i + 1]))
        assert np.abs(quat_normalize(got) - scipy_quat(r[i] * r[i + 1])).max() < TOL
        assert np.array_equal(got, quat_multiply(q[i], q[i + 1]))


def test_quat_to_rotvec_nb_is_scipys_logarithmic_map(rand):
    r, _, q_scaled = rand
    rv = r.as_rotvec()
    for i in range(0, 500, 5):
        assert np.abs(np.array(quat_to_rotvec_nb(*q_scaled[i])) - rv[i]).max() < TOL
    assert quat_to_rotvec_nb(-3.0, 0.0, 0.0, 0.0) == (0.0, 0.0, 0.0)
    tiny = np.array([-1.0, 1e-14, -2e-14, 5e-15])  # w < 0: the short way round
    assert np.abs(np.array(quat_to_rotvec_nb(*tiny)) - scipy_rot(tiny).as_rotvec()).max() < 1e-20
    for v in half_turns():
        back = np.array(quat_to_rotvec_nb(*scipy_quat(Rotation.from_rotvec(v))))
        assert np.linalg.norm(back) == pytest.approx(np.pi, abs=TOL)


def test_quat_to_euler_nb_is_scipys_intrinsic_zyx(rand):
    r, _, q_scaled = rand
    ypr = r.as_euler("ZYX")
    for i in range(0, 500, 5):
        roll, pitch, yaw = quat_to_euler_nb(*q_scaled[i])
        assert abs(wrap(roll - ypr[i, 2])) < TOL and abs(pitch - ypr[i, 1]) < TOL and abs(wrap(yaw - ypr[i, 0])) < TOL
    assert quat_to_euler_nb(1.0, 0.0, 0.0, 0.0) == (0.0, 0.0, 0.0)
    for pitch in (np.pi / 2, -np.pi / 2):
        R = Rotation.from_euler("ZYX", [0.7, pitch, 0.3])
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Gimbal lock detected")
            ref = R.as_euler("ZYX")
        roll, p, yaw = quat_to_euler_nb(*scipy_quat(R))
        assert roll == 0.0 and abs(p - ref[1]) < TOL and abs(wrap(yaw - ref[0])) < TOL


# --------------------------------------------------------------------------- properties and input checks


@given(quats)
def test_quat_rotmat_round_trip(q):
    R = quat_to_rotmat(q)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    assert rotation_distance(rotmat_to_quat(R), quat_normalize(q)).max() < 1e-9


@given(quats, quats)
def test_quat_multiply_matches_matrix_product(q1, q2):
    assert np.allclose(quat_to_rotmat(quat_multiply(q1, q2)), quat_to_rotmat(q1) @ quat_to_rotmat(q2), atol=1e-9)


@given(vec3)
def test_rotvec_round_trip(rv):
    back = quat_to_rotvec(quat_from_rotvec(rv))
    assert np.allclose(quat_to_rotmat(quat_from_rotvec(back)), quat_to_rotmat(quat_from_rotvec(rv)), atol=1e-9)
    assert np.linalg.norm(back) <= np.pi + 1e-12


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


def test_quat_validate_rejects_bad_input():
    with pytest.raises(GeometryError, match="zero-norm"):
        quat_validate([0, 0, 0, 0])
    with pytest.raises(GeometryError, match="non-finite") as exc:
        quat_validate([[1, 0, 0, 0], [np.nan, 0, 0, 0]], where="test input")
    assert exc.value.index == 1 and "test input" in str(exc.value)
    assert isinstance(exc.value, InputError)
    with pytest.raises(GeometryError, match=r"\(\.\.\., 4\)"):
        quat_validate([1, 0, 0])
    with pytest.raises(GeometryError, match=r"\(\.\.\., 3, 3\)"):
        rotmat_to_quat(np.eye(4))
