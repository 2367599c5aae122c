"""The map frame's checks and metadata: rigid transforms and gravity directions are checked against
hand-built matrices and SciPy's rotations, and the metadata entry round-trips through JSON."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cimloc.maps.errors import MapError
from cimloc.maps.frame import RIGID_TOL, check_direction, check_rigid, frame_meta, read_frame_meta


def _rigid(seed: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    T[:3, 3] = np.random.default_rng(seed).normal(size=3)
    return T


def test_rigid_transforms_pass_and_come_back_as_float64():
    for seed in range(5):
        T = _rigid(seed)
        out = check_rigid(T.tolist())
        assert out.dtype == np.float64 and out.shape == (4, 4)
        np.testing.assert_array_equal(out, T)
    # a rotation perturbed well inside the tolerance still passes
    T = _rigid(1)
    T[0, 0] += RIGID_TOL / 10
    check_rigid(T)


@pytest.mark.parametrize(
    "make, needle",
    [
        (lambda T: np.diag([1.0, 1.0, -1.0, 1.0]), "not a rigid transform"),  # a reflection: det -1
        (lambda T: np.diag([2.0, 1.0, 1.0, 1.0]), "not a rigid transform"),  # a scaling
        (lambda T: T + np.pad(np.full((1, 4), 0.5), ((3, 0), (0, 0))), "not a rigid transform"),  # last row
        (lambda T: T[:3], "got shape (3, 4)"),
        (lambda T: np.where(np.eye(4) > 0, np.nan, T), "finite 4x4"),
        (lambda T: "identity", "4x4 matrix of numbers"),
    ],
)
def test_non_rigid_transforms_name_the_field(make, needle):
    T = _rigid(3)
    with pytest.raises(MapError) as e:
        check_rigid(make(T), field="map_frame.T_map_world")
    assert needle in str(e.value) and e.value.field == "map_frame.T_map_world"


def test_a_rotation_off_by_more_than_the_tolerance_is_rejected():
    T = _rigid(2)
    T[1, 2] += 10 * RIGID_TOL
    with pytest.raises(MapError, match="not a rigid transform"):
        check_rigid(T)


def test_directions_are_normalised_and_zero_or_bad_ones_rejected():
    np.testing.assert_allclose(check_direction([0.0, 0.0, -9.81]), [0.0, 0.0, -1.0], rtol=0, atol=1e-15)
    v = np.array([3.0, -4.0, 12.0])
    np.testing.assert_allclose(check_direction(v), v / 13.0, rtol=1e-15)
    for bad, needle in (([0.0, 0.0, 0.0], "non-zero"), ([1.0, 2.0], "non-zero"), ([1, np.nan, 0], "non-zero")):
        with pytest.raises(MapError) as e:
            check_direction(bad)
        assert needle in str(e.value) and e.value.field == "gravity_world"
    with pytest.raises(MapError, match="3-vector of numbers"):
        check_direction(["up", "down", "x"], field="g")


def test_the_metadata_entry_round_trips_through_json_exactly():
    T = _rigid(4)
    g = np.array([0.1, -0.98, 0.05])
    meta = json.loads(json.dumps({"map_frame": frame_meta(T, g, "estimated")}))
    T2, g2, note = read_frame_meta(meta)
    np.testing.assert_array_equal(T2, T)  # floats written exactly
    np.testing.assert_allclose(g2, g / np.linalg.norm(g), rtol=1e-15)
    assert note == "estimated"
    T3, g3, note3 = read_frame_meta(json.loads(json.dumps({"map_frame": frame_meta(T, None, "")})))
    assert g3 is None and note3 == "" and np.array_equal(T3, T)


def test_metadata_without_a_frame_is_the_world_frame_and_bad_entries_name_their_field():
    T, g, note = read_frame_meta({})
    assert np.array_equal(T, np.eye(4)) and g is None and note == ""
    with pytest.raises(MapError) as e:
        read_frame_meta({"map_frame": [1, 2]})
    assert e.value.field == "map_frame"
    with pytest.raises(MapError) as e:
        read_frame_meta({"map_frame": {"T_map_world": np.diag([1, 1, -1, 1]).tolist()}})
    assert e.value.field == "map_frame.T_map_world"
    with pytest.raises(MapError) as e:
        read_frame_meta({"map_frame": {"gravity_world": [0, 0, 0]}})
    assert e.value.field == "map_frame.gravity_world"
