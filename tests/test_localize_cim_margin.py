"""The CIM backend's out-of-range floor beyond a margin: clipped near the mapped box, floored far from it.

Checked against the array's own two policies (``clip``: the DACs clamp a coordinate onto
the box's face; ``floor``: code 0 outside the box) and against points clamped onto the box
by hand, and the margin of :func:`cimloc.localize.pipeline.floor_margin_m` against eq. 10
evaluated by :mod:`cimloc.maps.hmg`.
"""

import numpy as np
import pytest

from cimloc.cim.modes import fit_map
from cimloc.localize.backends import BackendError, CimLikelihood
from cimloc.localize.pipeline import build_backend, floor_margin_m
from cimloc.maps.hmg import gaussian_like_exponent


@pytest.fixture(scope="module")
def array():
    rng = np.random.default_rng(0)
    wall = np.column_stack([rng.uniform(0, 2, 3000), np.zeros(3000), rng.uniform(0, 1, 3000)])  # the y = 0 face
    floor = np.column_stack([rng.uniform(0, 2, 3000), rng.uniform(0, 1.5, 3000), np.zeros(3000)])
    hmgm = fit_map(np.vstack([wall, floor]), "hmgm", n_components=48, max_iter=5, seed=0)
    return hmgm, build_backend("cim", hmgm, seed=0).array


def test_margin_is_where_eq10_falls_to_e_minus_2(array):
    hmgm, _ = array
    d = floor_margin_m(hmgm)
    assert d == pytest.approx(0.01 + np.sqrt(0.01**2 + 2 * 0.01 * 0.05), rel=1e-12)  # the paper's-mode widths
    assert gaussian_like_exponent(d, 0.01, 0.05) == pytest.approx(2.0, rel=1e-12)


def test_near_pixels_are_clipped_far_ones_floored(array):
    hmgm, arr = array
    margin = 0.05
    lo, hi = arr.mapping.lo_m, arr.mapping.hi_m
    inside = np.array([[1.0, 0.0 + 1e-3, 0.5], [0.5, 0.7, 0.0 + 1e-3]])
    near = np.array([[1.0, lo[1] - 0.02, 0.5], [0.5, 0.7, lo[2] - 0.04], [hi[0] + 0.01, 0.0, 0.5]])
    far = np.array([[1.0, lo[1] - 0.08, 0.5], [0.5, 0.7, hi[2] + 0.3]])
    pts = np.vstack([inside, near, far]).astype(np.float32)[None]
    margin_be = CimLikelihood(arr, out_of_range="floor", floor_margin_m=margin)
    clip = arr.pixel_log_likelihood(pts, out_of_range="clip")
    floor = arr.pixel_log_likelihood(pts, out_of_range="floor")
    clamped = arr.pixel_log_likelihood(np.clip(pts, lo, hi).astype(np.float32), out_of_range="floor")
    got = margin_be.log_likelihood_pixels(pts)
    n_in, n_near = len(inside), len(near)
    np.testing.assert_array_equal(got[0, :n_in], floor[0, :n_in])
    np.testing.assert_array_equal(got[0, n_in : n_in + n_near], clip[0, n_in : n_in + n_near])
    np.testing.assert_array_equal(got[0, n_in : n_in + n_near], clamped[0, n_in : n_in + n_near])
    assert np.all(floor[0, n_in : n_in + n_near] < got[0, n_in : n_in + n_near])  # the floor code is the lowest
    np.testing.assert_array_equal(got[0, n_in + n_near :], floor[0, n_in + n_near :])
    np.testing.assert_array_equal(got[0, n_in + n_near :], np.full(len(far), arr.nats_offset))
    assert margin_be.log_likelihood(pts)[0] == pytest.approx(got.sum(), rel=1e-12)
    np.testing.assert_array_equal(
        margin_be.log_likelihood(inside[None].astype(np.float32)),
        arr.log_likelihood(inside[None].astype(np.float32), out_of_range="floor"),
    )


def test_pipeline_backend_takes_the_maps_margin_and_bad_margins_are_refused(array):
    hmgm, arr = array
    assert build_backend("cim", hmgm, seed=0).floor_margin_m == floor_margin_m(hmgm)
    for bad in (-0.01, np.nan, np.inf):
        with pytest.raises(BackendError, match="floor_margin_m"):
            CimLikelihood(arr, floor_margin_m=bad)
