"""The tail grid of HMGM components: the culled kernels give the exhaustive sum bit for bit, near
the map, in free space and far off it, for tied and per-component widths; lists really cull."""

import copy

import numpy as np
import pytest

from cimloc.maps import HMGM, hmgm_likelihood, kernels
from cimloc.maps.hmg import log_hmg
from cimloc.maps.tail_culling import build_tail_grid, tail_cell, tail_off


def _map(per_component: bool) -> HMGM:
    """A 40-component HMGM on two noisy walls and a floor (3 x 2.5 x 4 m), EM-fitted."""
    rng = np.random.default_rng(5)
    n = 3000
    walls = [
        np.column_stack([rng.uniform(0, 3, n), rng.uniform(0, 2.5, n), np.zeros(n)]),
        np.column_stack([np.zeros(n), rng.uniform(0, 2.5, n), rng.uniform(0, 4, n)]),
        np.column_stack([rng.uniform(0, 3, n), np.zeros(n), rng.uniform(0, 4, n)]),
    ]
    X = np.concatenate(walls) + rng.normal(0, 0.01, (3 * n, 3))
    sig = np.linspace(0.02, 0.05, 40)[:, None] * np.array([1.0, 1.3, 0.8]) if per_component else 0.02
    return HMGM(40, sig, 0.05, max_iter=4, random_state=0).fit(X)


@pytest.fixture(scope="module", params=[False, True], ids=["tied", "per-component"])
def model(request):
    return _map(request.param)


def _points(rng):
    """Points on the map, in the room's free space, around it, and far beyond the tail grid."""
    return np.concatenate(
        [
            rng.uniform([0, 0, 0], [3, 2.5, 4], (3000, 3)),
            rng.uniform(-4, 8, (3000, 3)),
            rng.uniform(-40, 40, (300, 3)),
            np.array([[0.0, 0.0, 0.0], [1e6, -1e6, 3.0], [-7.5, 1.25, 2.0]]),
        ]
    )


def _kernel_scores(m: HMGM, X: np.ndarray, tail) -> np.ndarray:
    """The compiled per-point scores with the absolute culling grid off, so every point takes the tail path."""
    off = copy.copy(m)
    off._tau = 0.0
    grid = off._build_grid()  # tau = 0: no cells, every point goes past the absolute grid
    assert grid.dims.sum() == 0
    return hmgm_likelihood.hmgm_score_samples(X, m.means_, m._alp, m._inv_sig, m._logc, grid.arrays, tail.arrays)


def test_tail_lists_give_the_exhaustive_sum_bit_for_bit(model):
    X = _points(np.random.default_rng(1))
    tail = build_tail_grid(model.means_, model._alp, model._inv_sig, model._logc)
    assert tail.dims.prod() > 0
    culled = _kernel_scores(model, X, tail)
    exhaustive = _kernel_scores(model, X, tail_off())
    np.testing.assert_array_equal(culled, exhaustive)
    # and both are eq. 11's mixture, evaluated independently in NumPy (log-sum-exp over all components)
    terms = np.stack(
        [log_hmg(X, model.means_[j], model._sig[j], model._alp[j]) + model._logc[j] for j in range(40)], axis=1
    )
    top = terms.max(axis=1)
    expected = top + np.log(np.exp(terms - top[:, None]).sum(axis=1))
    np.testing.assert_allclose(culled, expected, rtol=1e-12, atol=1e-12)


def test_model_paths_use_the_tail_grid_and_agree(model):
    """``score_samples`` and ``log_likelihood_sum`` (absolute grid and tail grid together) against the
    exhaustive model (culling off): within the absolute grid's bound, and exactly where a point
    takes the tail path (off the absolute grid)."""
    from cimloc.maps.culling import REL_BOUND

    X = _points(np.random.default_rng(2))
    exhaustive = copy.copy(model)
    exhaustive.cull_tol, exhaustive._tau, exhaustive._grid = 0.0, 0.0, None
    exact = exhaustive.score_samples(X)
    assert exhaustive._current_tail().dims.sum() == 0  # culling off: no tail grid either
    got = model.score_samples(X)
    assert model._current_tail().items.size > 0
    assert np.all(exact - got >= -1e-12 * np.abs(exact))
    assert np.all(exact - got <= np.log1p(REL_BOUND) + 1e-12)
    g = model._current_grid()
    off_grid = np.array([not kernels.cell_range(*x, g.origin, g.inv_cell, g.dims, g.start)[2] for x in X])
    assert off_grid.sum() > 2000
    np.testing.assert_array_equal(got[off_grid], exact[off_grid])
    P = X[:6000].reshape(60, 100, 3)
    np.testing.assert_allclose(model.log_likelihood_sum(P), exact[:6000].reshape(60, 100).sum(axis=1), rtol=1e-12)


def test_cell_bounds_hold_the_density_from_above(model):
    """Every cell's ``log_ub`` is at least the exhaustive log-density of points anywhere in it."""
    tail = build_tail_grid(model.means_, model._alp, model._inv_sig, model._logc)
    X = _points(np.random.default_rng(6))[:6000]
    cells = np.array([tail_cell(*x, tail.origin, tail.inv_cell, tail.dims) for x in X])
    inside = cells >= 0
    assert inside.sum() > 4000
    exact = _kernel_scores(model, X[inside], tail_off())
    assert np.all(tail.log_ub[cells[inside]] >= exact)
    assert np.median(tail.log_ub[cells[inside]] - exact) < 40.0  # and not far above it


def test_lists_are_ascending_and_cull(model):
    tail = build_tail_grid(model.means_, model._alp, model._inv_sig, model._logc)
    counts = np.diff(tail.start)
    assert counts.min() >= 1 and counts.mean() < 0.5 * model.n_components
    for c in np.random.default_rng(0).choice(counts.size, 200, replace=False):
        assert np.all(np.diff(tail.items[tail.start[c] : tail.start[c + 1]]) > 0)
    # the grid covers the means' box padded by its largest side on every side
    lo, hi = model.means_.min(0), model.means_.max(0)
    pad = np.max(hi - lo)
    np.testing.assert_allclose(tail.origin, lo - pad)
    assert np.all(tail.origin + tail.dims / tail.inv_cell >= hi + pad - 1e-9)


def test_cell_lookup_refuses_points_off_the_grid():
    tail = build_tail_grid(
        np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]), np.full((2, 3), 0.05), np.full((2, 3), 50.0), np.zeros(2)
    )
    args = (tail.origin, tail.inv_cell, tail.dims)
    c = tail_cell(0.5, 0.5, 0.5, *args)
    assert c >= 0 and np.all(
        np.floor((np.array([0.5, 0.5, 0.5]) - tail.origin) * tail.inv_cell) == np.unravel_index(c, tail.dims)
    )
    for x in ([np.nan, 0.5, 0.5], [0.5, 0.5, 1e9], [-1.01, 0.5, 0.5], [0.5, 2.5, 0.5]):
        assert tail_cell(*x, *args) == -1
    assert tail_cell(0.5, 0.5, 0.5, *tail_off().arrays[:3]) == -1
    # no components, or a non-finite width: no grid
    assert build_tail_grid(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)).dims.sum() == 0
    assert build_tail_grid(np.zeros((1, 3)), np.zeros((1, 3)), np.full((1, 3), np.inf), np.zeros(1)).dims.sum() == 0


def test_cell_order_changes_no_bit(model):
    """From ``ORDER_MIN`` points on the kernels evaluate in the tail grid's cell order: the same
    values as batches below it (given order), and per-particle sums equal to the direct loop's."""
    X = _points(np.random.default_rng(7))[:6000]
    assert X.shape[0] >= hmgm_likelihood.ORDER_MIN
    big = model.score_samples(X)
    pieces = np.concatenate([model.score_samples(X[i : i + 1000]) for i in range(0, X.shape[0], 1000)])
    np.testing.assert_array_equal(big, pieces)
    P = np.ascontiguousarray(X.reshape(60, 100, 3))
    direct = np.zeros(60)  # each particle's 100 points (below ORDER_MIN: the given order), summed in order
    for k in range(60):
        for v in model.score_samples(P[k]):
            direct[k] += v
    np.testing.assert_array_equal(model.log_likelihood_sum(P), direct)


@pytest.mark.parametrize("rtol", [1e-6, 1e-3])
def test_likelihood_rtol_is_a_one_sided_bound(model, rtol):
    """``likelihood_rtol`` drops terms provably below its share: every density at most ``rtol``
    relative below the exact path's, never above; 0 restores the exact path bit for bit."""
    X = _points(np.random.default_rng(8))
    m = copy.copy(model)
    exact = m.score_samples(X)
    m.likelihood_rtol = rtol
    assert m._skip == kernels.skip_for_rtol(rtol, m.n_components) < kernels.SKIP
    got = m.score_samples(X)
    assert m._current_tail().skip == m._skip
    diff = exact - got
    assert diff.min() >= 0.0
    assert diff.max() <= -np.log1p(-rtol)
    assert (diff > 0).any()  # something was dropped
    P = np.ascontiguousarray(X[:6000].reshape(60, 100, 3))
    np.testing.assert_allclose(m.log_likelihood_sum(P), got[:6000].reshape(60, 100).sum(axis=1), rtol=1e-12)
    m.likelihood_rtol = 0.0
    np.testing.assert_array_equal(m.score_samples(X), exact)
    # each tolerance's grid is kept while the parameters stay, and rebuilt when they change
    tail = m._current_tail()
    m.likelihood_rtol = rtol
    rtol_tail = m._current_tail()
    m.likelihood_rtol = 0.0
    assert m._current_tail() is tail and tail.skip == kernels.SKIP and rtol_tail.skip < kernels.SKIP
    m.weights_ = m.weights_[::-1].copy()
    m._update_logc()
    assert m._current_tail() is not tail


def test_likelihood_rtol_checks_and_round_trips(tmp_path, model):
    from cimloc.maps.errors import MapError

    assert kernels.skip_for_rtol(0.0, 40) == kernels.SKIP
    assert kernels.skip_for_rtol(1e-300, 40) == kernels.SKIP  # beyond the exact sum's own resolution
    np.testing.assert_allclose(kernels.skip_for_rtol(1e-6, 40), np.log(3 * 40 / 1e-6))
    m = copy.copy(model)
    for bad in (-1e-9, 0.5, np.nan, None):
        with pytest.raises(MapError, match="likelihood_rtol"):
            m.likelihood_rtol = bad
    m.likelihood_rtol = 1e-5
    m.save(tmp_path / "m.npz")
    back = HMGM.load(tmp_path / "m.npz")
    assert back.likelihood_rtol == 1e-5
    X = _points(np.random.default_rng(9))[:500]
    np.testing.assert_array_equal(back.score_samples(X), m.score_samples(X))


def test_scalar_kernel_with_the_tail_lists_is_the_exhaustive_sum_bit_for_bit(model):
    """The lists leave out only terms more than ``SKIP`` below a point's largest: the EM
    module's scalar kernel (its division-free first pass, the C library's ``exp``) gives with
    them the exhaustive sum bit for bit, as the vector passes do."""
    from numba import njit

    @njit
    def scalar(X, means, alp, inv_sig, logc, tail):
        t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, t_skip = tail
        m = means.shape[0]
        buf = np.empty((m, 2))
        keep = np.empty(m, np.int32)
        aux = np.empty((1, kernels.N_AUX))
        all_items = np.arange(m).astype(np.int32)
        out = np.empty(X.shape[0])
        for i in range(X.shape[0]):
            c = tail_cell(X[i, 0], X[i, 1], X[i, 2], t_origin, t_inv_cell, t_dims)
            cand, lo, hi = (t_items, t_start[c], t_start[c + 1]) if c >= 0 else (all_items, 0, m)
            out[i] = kernels._hmgm_logs(
                X[i, 0], X[i, 1], X[i, 2], means, alp, inv_sig, logc, cand, lo, hi, buf, keep, aux, False, t_skip
            )[0]
        return out

    X = _points(np.random.default_rng(12))
    widths = (model.means_, model._alp, model._inv_sig, model._logc)
    tail = build_tail_grid(*widths)
    np.testing.assert_array_equal(scalar(X, *widths, tail.arrays), scalar(X, *widths, tail_off().arrays))
