"""The maps layer's input checks: points and sample weights come back as contiguous float64, and bad
ones raise MapError naming the field and what was wrong."""

import numpy as np
import pytest

from cimloc.errors import CimlocError
from cimloc.maps.checks import check_points, check_weights
from cimloc.maps.errors import MapError


def test_points_come_back_as_contiguous_float64_with_the_same_values():
    P = np.arange(12, dtype=np.int32).reshape(3, 4)[:, 1:]  # a non-contiguous int view
    X = check_points(P)
    assert X.dtype == np.float64 and X.flags.c_contiguous and X.shape == (3, 3)
    np.testing.assert_array_equal(X, P.astype(np.float64))
    assert check_points([[0.5, 1, 2]]).tolist() == [[0.5, 1.0, 2.0]]


@pytest.mark.parametrize(
    "points, needle",
    [
        (np.zeros((4, 2)), "got shape (4, 2)"),
        (np.zeros(3), "got shape (3,)"),
        (np.zeros((2, 3, 1)), "got shape (2, 3, 1)"),
        ([["a", "b", "c"]], "expected a (P, 3) array of floats"),
        (np.zeros((0, 3)), "at least 1 points, got 0"),
    ],
)
def test_bad_point_shapes_name_the_field_and_the_shape(points, needle):
    with pytest.raises(MapError) as e:
        check_points(points, field="cloud")
    assert needle in str(e.value) and "field 'cloud'" in str(e.value)
    assert isinstance(e.value, CimlocError) and e.value.field == "cloud"


def test_too_few_points_and_the_first_non_finite_row_are_reported():
    with pytest.raises(MapError, match="at least 5 points, got 4"):
        check_points(np.zeros((4, 3)), min_points=5)
    X = np.zeros((6, 3))
    X[2, 1] = np.nan
    X[4, 0] = np.inf
    with pytest.raises(MapError) as e:
        check_points(X)
    msg = str(e.value)
    assert "field 'points'" in msg and "2 points are not finite" in msg and "row 2 = [0.0, nan, 0.0]" in msg


def test_weights_default_to_ones_and_keep_their_values():
    np.testing.assert_array_equal(check_weights(None, 4), np.ones(4))
    w = check_weights(np.array([0, 1, 2, 3], dtype=np.int64)[::-1], 4)
    assert w.dtype == np.float64 and w.flags.c_contiguous
    assert w.tolist() == [3.0, 2.0, 1.0, 0.0]


@pytest.mark.parametrize(
    "w, needle",
    [
        (np.ones(3), "expected 4 weights, got shape (3,)"),
        (np.ones((4, 1)), "expected 4 weights, got shape (4, 1)"),
        ([1.0, -0.5, 1.0, 1.0], "finite and >= 0"),
        ([1.0, np.nan, 1.0, 1.0], "finite and >= 0"),
        ([1.0, np.inf, 1.0, 1.0], "finite and >= 0"),
        (np.zeros(4), "sum to zero"),
    ],
)
def test_bad_weights_name_the_field(w, needle):
    with pytest.raises(MapError) as e:
        check_weights(w, 4)
    assert needle in str(e.value) and e.value.field == "sample_weight"
