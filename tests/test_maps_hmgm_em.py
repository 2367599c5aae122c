"""The HMGM EM pass vectorized over the points of a cell (:mod:`cimloc.maps.hmgm_em`) against a plain
NumPy E-step with the M-step's Newton statistics, written from eq. 10-11 and their derivatives, on small
maps with tied and per-component widths, near and far from the map, with and without culling; the kept
pairs and both M-step objectives; the same numbers on one and two threads."""

import numba
import numpy as np
import pytest

from cimloc.maps import HMGM, hmgm_em, kernels
from cimloc.maps.culling import REL_BOUND
from cimloc.maps.hmg import gaussian_like_exponent


def _map(per_component: bool, cull_tol: float = 1e-22):
    rng = np.random.default_rng(5)
    centres = rng.uniform(0, 1.5, (6, 3))
    X = np.concatenate([rng.normal(c, 0.06, (500, 3)) for c in centres])
    X = np.concatenate([X, rng.uniform(-1.0, 2.5, (300, 3))])  # far from the map, off its grid too
    sig = np.linspace(0.02, 0.05, 12)[:, None] * np.array([1.0, 1.4, 0.8]) if per_component else 0.03
    model = HMGM(12, sig, 0.06, max_iter=3, random_state=0, cull_tol=cull_tol).fit(X)
    return model, X, rng.uniform(0.5, 2.0, X.shape[0])


def _numpy_pass(model, X, w):
    """Log-densities, responsibilities, log_hmg and the 10 statistics of every point and component."""
    d = X[:, None, :] - model.means_[None]  # (N, M, 3)
    s, a = model._sig[None], model._alp[None]
    g = gaussian_like_exponent(d, s, a)
    gm = g.max(axis=2, keepdims=True)
    ex = np.exp(g - gm)
    lh = -(gm[..., 0] + np.log(ex.sum(axis=2)))  # eq. 11: log_hmg
    p = ex / ex.sum(axis=2, keepdims=True)  # softmax of g over the axes
    terms = model._logc[None] + lh
    ll = np.logaddexp.reduce(terms, axis=1)
    r = np.exp(terms - ll[:, None])
    ad = np.abs(d)
    g1 = np.sign(d) * ad * (ad + 2 * a) / (s * (a + ad) ** 2)  # dg/dd
    g2 = 2 * a**2 / (s * (a + ad) ** 3)  # d2g/dd2
    q = p * g1
    wr = w[:, None] * r
    stats = np.zeros((model.n_components, 10))
    stats[:, 0] = wr.sum(0)
    stats[:, 1:4] = np.einsum("nm,nma->ma", wr, q)
    stats[:, 4:7] = -np.einsum("nm,nma->ma", wr, p * (g1**2 + g2) - q**2)
    for k, (u, v) in enumerate(((0, 1), (0, 2), (1, 2))):
        stats[:, 7 + k] = np.einsum("nm,nm->m", wr, q[..., u] * q[..., v])
    return ll, r, lh, stats


def _pass(model, X, w, prev=None, skip=kernels.SKIP, grid=None):
    n, k = X.shape[0], kernels.N_PAIRS
    prev = prev if prev is not None else (np.zeros((0, k), np.int32), np.zeros((0, k)))
    pairs = (np.full((n, k), -7, np.int32), np.zeros((n, k)))
    grid = grid if grid is not None else model._current_grid()
    widths = (model._sig, model._alp, model._inv_sig, model._logc)
    ll, stats = hmgm_em.hmgm_em_pass(
        X, w, model.means_, *widths, *grid.arrays, kernels.n_chunks_for(n), *prev, *pairs, skip
    )
    return ll, stats, pairs


def _rows(pair_j):
    """Each row's components up to its terminator."""
    out = []
    for row in pair_j:
        end = np.flatnonzero(row < 0)
        out.append(row[: end[0] if end.size else row.size].tolist())
    return out


@pytest.mark.parametrize("per_component", [False, True])
def test_em_pass_equals_a_numpy_e_step(per_component):
    model, X, w = _map(per_component, cull_tol=0.0)  # every component listed everywhere
    ll, stats, (pair_j, pair_wr) = _pass(model, X, w)
    ll_np, r, lh, st_np = _numpy_pass(model, X, w)
    np.testing.assert_allclose(ll, ll_np, rtol=1e-13, atol=1e-13)
    err = np.abs(stats[:, :10] - st_np) / np.abs(st_np).max(axis=0)  # relative to each statistic's scale
    assert err.max() < 1e-11, err.max(axis=0)
    # pairs: the components with r >= PAIR_R_MIN (in order), the 8 largest where there are more, with w r
    got = _rows(pair_j)
    mask = np.zeros_like(r, dtype=bool)
    n_full = 0
    for i, row in enumerate(r):
        v = np.flatnonzero(row >= kernels.PAIR_R_MIN)
        if v.size > kernels.N_PAIRS:
            v = np.sort(v[np.argsort(-row[v], kind="stable")[: kernels.N_PAIRS]])
            n_full += 1
            assert sorted(got[i]) == v.tolist()
        else:
            assert got[i] == v.tolist()
        mask[i, v] = True
        np.testing.assert_allclose(pair_wr[i, : v.size], w[i] * r[i, got[i]], rtol=1e-12)
    assert n_full > 0 or not per_component  # the far points of per-component widths fill their rows
    q0 = np.einsum("nm,nm->m", np.where(mask, w[:, None] * r, 0.0), np.where(mask, lh, 0.0))
    np.testing.assert_allclose(stats[:, 10], q0, rtol=1e-11, atol=1e-11 * np.abs(q0).max())


def test_the_previous_pairs_objective_is_eq11_at_the_new_means():
    model, X, w = _map(False, cull_tol=0.0)
    _, _, prev = _pass(model, X, w)
    moved = model.means_ + np.random.default_rng(1).normal(0, 0.01, model.means_.shape)
    model.means_ = np.ascontiguousarray(moved)
    _, stats, _ = _pass(model, X, w, prev=prev)
    _, _, lh, _ = _numpy_pass(model, X, w)
    q = np.zeros(model.n_components)
    for i, row in enumerate(_rows(prev[0])):
        for s, j in enumerate(row):
            q[j] += prev[1][i, s] * lh[i, j]
    np.testing.assert_allclose(stats[:, 11], q, rtol=1e-11, atol=1e-11 * np.abs(q).max())


@pytest.mark.parametrize("cull_tol", [1e-22, 1e-3])
def test_culled_pass_is_within_the_culling_bound_with_its_fallbacks(cull_tol):
    """With culling, log-densities are within the relative bound of the exhaustive ones (points far
    off the map fall back to every component, where the loose 1e-3 grid would be too coarse)."""
    model, X, w = _map(True, cull_tol=cull_tol)
    grid = model._current_grid()
    assert grid.dims[0] > 0 and grid.items.size < model.n_components * (grid.start.size - 1)
    ll, stats, _ = _pass(model, X, w, grid=grid)
    ll_np, _, _, st_np = _numpy_pass(model, X, w)
    assert np.all(ll_np - ll >= -1e-12 * np.abs(ll_np))
    assert np.all(ll_np - ll <= np.log1p(REL_BOUND) + 1e-12)
    np.testing.assert_allclose(stats[:, 0], st_np[:, 0], rtol=1e-7)


def test_rtol_pass_drops_only_what_its_tolerance_allows():
    model, X, w = _map(False, cull_tol=0.0)
    exact, _, _ = _pass(model, X, w)
    approx, _, _ = _pass(model, X, w, skip=kernels.skip_for_rtol(1e-6, model.n_components))
    assert np.all(exact - approx >= -1e-13) and np.all(exact - approx <= -np.log1p(-1e-6))


def test_same_numbers_on_one_and_two_threads():
    model, X, w = _map(True)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = _pass(model, X, w)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = _pass(model, X, w)
    finally:
        numba.set_num_threads(before)
    for a, b in zip((one[0], one[1], *one[2]), (two[0], two[1], *two[2]), strict=True):
        assert np.array_equal(a, b)


def test_in_cell_order_sorts_by_cell_and_is_reused_for_the_same_points():
    model, X, w = _map(False)
    grid = model._current_grid()
    cached = hmgm_em.in_cell_order(None, X, w, grid)
    src, order, Xs, ws = cached
    assert src is X and np.array_equal(np.sort(order), np.arange(X.shape[0]))
    assert np.array_equal(Xs, X[order]) and np.array_equal(ws, w[order])
    idx = np.floor((Xs - grid.origin) * grid.inv_cell).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < grid.dims), axis=1)
    cell = (idx[:, 0] * grid.dims[1] + idx[:, 1]) * grid.dims[2] + idx[:, 2]
    cell = np.where(inside, cell, 0)
    listed = inside & (grid.start[cell + 1] > grid.start[cell])
    key = np.where(listed, grid.start[cell], grid.items.size)
    assert np.all(np.diff(key) >= 0)  # by the cell's list, off-grid points last
    assert hmgm_em.in_cell_order(cached, X, w, grid) is cached
    assert hmgm_em.in_cell_order(cached, X.copy(), w, grid) is not cached
