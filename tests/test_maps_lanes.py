"""The vector-lane steps of the likelihood passes against their plain definitions: ``2^k`` against
NumPy's ``ldexp``, the lane-wise maximum against ``max``, the compress against a boolean mask."""

import numpy as np
import pytest
from numba import njit

from cimloc.maps import lanes


@njit(cache=True)
def _pow2_all(k, out):
    for i in range(k.shape[0]):
        out[i] = lanes.pow2(k[i])


@njit(cache=True)
def _max(w, n_pad):
    return lanes.lanes_max(w, n_pad)


@njit(cache=True)
def _compress_all(w, buf, n, top, skip):
    k = 0
    for t in range(0, (n + lanes.LANES - 1) // lanes.LANES * lanes.LANES, lanes.LANES):
        k += lanes.compress_terms(w, buf, t, n, k, top, -skip)
    return k


def test_pow2_is_exact():
    k = np.arange(-1022, 1024)
    got = np.empty(k.size)
    _pow2_all(k, got)
    np.testing.assert_array_equal(got, np.ldexp(1.0, k))


@pytest.mark.parametrize("n", [8, 16, 40, 256])
def test_lanes_max_is_the_maximum(n):
    rng = np.random.default_rng(n)
    w = rng.normal(0, 30, (4, n + lanes.LANES))
    assert _max(w, n) == w[0, :n].max()
    w[0, 3] = np.nan  # skipped, as by max() in order
    assert _max(w, n) == np.nanmax(w[0, :n])
    assert _max(w, 0) == -np.inf
    w[0, :n] = -np.inf
    assert _max(w, n) == -np.inf


@pytest.mark.parametrize("n", [1, 5, 8, 9, 33, 64])
def test_compress_keeps_the_terms_within_skip_in_order(n):
    rng = np.random.default_rng(n)
    w = rng.normal(0, 20, (4, n + lanes.LANES))
    w[0, n:] = 1e9  # past the candidates: never kept
    top = w[0, :n].max()
    buf = np.full((5, n + lanes.LANES), np.nan)
    k = _compress_all(w, buf, n, top, 30.0)
    keep = w[0, :n] - top > -30.0
    assert k == keep.sum() and keep[np.argmax(w[0, :n])]
    np.testing.assert_array_equal(buf[0, :k], w[0, :n][keep] - top)
    np.testing.assert_array_equal(buf[1:4, :k], w[1:4, :n][:, keep])
    past = buf[:4, k:]
    assert np.all((past == 0.0) | np.isnan(past))  # nothing but zeros written past the count
