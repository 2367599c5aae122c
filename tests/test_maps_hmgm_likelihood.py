"""The HMGM likelihood passes: their exponential within one ulp of NumPy's, every density equal
to the scalar kernel's (the C library's ``exp``) to float rounding, with the same terms dropped,
and bit for bit to the passes point by point (no batches, no bounds deciding the list)."""

import numpy as np
import pytest
from numba import njit

from cimloc.maps import HMGM, hmgm_likelihood, kernels


@njit(cache=True)
def _exp_all(x, out):
    for i in range(x.shape[0]):
        out[i] = hmgm_likelihood.exp_nonpositive(x[i])


@njit(cache=True)
def _scalar_scores(X, means, alp, inv_sig, logc, grid, tail):
    """The scalar kernel's log-densities (:func:`cimloc.maps.kernels._hmgm_point`, likelihood mode)."""
    origin, inv_cell, dims, start, items, all_items, log_floor = grid
    t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, t_skip = tail
    m = means.shape[0]
    buf = np.empty((m, 2))
    keep = np.empty(m, np.int32)
    aux = np.empty((1, kernels.N_AUX))
    out = np.empty(X.shape[0])
    for i in range(X.shape[0]):
        out[i] = kernels._hmgm_point(
            X[i, 0], X[i, 1], X[i, 2], means, alp, inv_sig, logc,
            origin, inv_cell, dims, start, items, all_items, log_floor,
            t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, t_skip,
            buf, keep, aux, False,
        )[0]  # fmt: skip
    return out


@njit(cache=True)
def _point_by_point(X, means, alp, inv_sig, logc, grid, tail):
    """Each point alone: passes 1-3 with the absolute grid's list, again with the tail list when
    its density is below the floor (the rule of :func:`cimloc.maps.kernels._hmgm_point`)."""
    m = means.shape[0]
    origin, inv_cell, dims, start, items, all_items, floor = grid
    t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, skip = tail
    w, one = np.empty((4, m + 8)), np.zeros((5, m + 16))
    soas, loaded = np.empty((10, 10, m + 8)), np.full(9, -1, np.int64)
    hmgm_likelihood._load(means, alp, inv_sig, logc, all_items, 0, m, soas, 9)
    out = np.empty(X.shape[0])
    for i in range(X.shape[0]):
        for absolute in (True, False):
            x0, x1, x2 = X[i, 0], X[i, 1], X[i, 2]
            # fmt: off
            s, n, again = hmgm_likelihood._list(
                x0, x1, x2, means, alp, inv_sig, logc, origin, inv_cell, dims, start, items, all_items.shape[0],
                floor, t_origin, t_inv_cell, t_dims, t_start, t_items, t_log_ub, soas, loaded, absolute)
            # fmt: on
            top, k = hmgm_likelihood._terms(x0, x1, x2, soas, s, n, w, skip, one, 0)
            hmgm_likelihood._exp_terms(one, k)
            out[i] = hmgm_likelihood._log_sum(top, one, 0, k)
            if not (again and out[i] < floor):
                break
    return out


def test_exp_nonpositive_is_within_one_ulp_of_numpy():
    rng = np.random.default_rng(0)
    x = np.concatenate([-rng.uniform(0, 60, 200_000), -rng.uniform(0, 1e-3, 10_000), [0.0, -0.0, -5e-324, -60.0]])
    x = x[x >= -60.0]
    got = np.empty_like(x)
    _exp_all(x, got)
    want = np.exp(x)
    assert np.all(np.abs(got - want) <= np.spacing(want))
    assert got[x == 0.0].tolist() == [1.0, 1.0]


def _map(per_component: bool, alpha=0.05) -> HMGM:
    rng = np.random.default_rng(3)
    n = 2000
    X = np.concatenate(
        [
            np.column_stack([rng.uniform(0, 3, n), rng.uniform(0, 2.5, n), np.zeros(n)]),
            np.column_stack([np.zeros(n), rng.uniform(0, 2.5, n), rng.uniform(0, 4, n)]),
        ]
    ) + rng.normal(0, 0.01, (2 * n, 3))
    sig = np.linspace(0.02, 0.05, 30)[:, None] * np.array([1.0, 1.3, 0.8]) if per_component else 0.02
    return HMGM(30, sig, alpha, max_iter=3, random_state=0).fit(X)


@pytest.mark.parametrize(
    "per_component, alpha, rtol", [(False, 0.05, 0.0), (True, 0.05, 0.0), (False, 0.0, 0.0), (False, 0.05, 1e-6)]
)
def test_passes_equal_the_scalar_kernel_to_rounding(per_component, alpha, rtol):
    """Near the map, in free space, far off the tail grid; tied and per-component widths, ``alpha = 0``
    (eq. 10's exponent then ``|d| / sigma``, 0 at the mean) and a likelihood tolerance."""
    m = _map(per_component, alpha)
    m.likelihood_rtol = rtol
    rng = np.random.default_rng(4)
    X = np.concatenate(
        [
            rng.uniform([0, 0, 0], [3, 2.5, 4], (3000, 3)),
            rng.uniform(-4, 8, (3000, 3)),
            rng.uniform(-40, 40, (200, 3)),
            m.means_[:5],
        ]
    )
    args = (m.means_, m._alp, m._inv_sig, m._logc, m._current_grid().arrays, m._current_tail().arrays)
    want = _scalar_scores(X, *args)
    got = m.score_samples(X)
    assert X.shape[0] >= hmgm_likelihood.ORDER_MIN  # the cell-ordered path
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(m.score_samples(X[:1000]), want[:1000], rtol=1e-14, atol=1e-14)  # given order
    assert np.all(np.isfinite(got))
    np.testing.assert_array_equal(got, _point_by_point(X, *args))
    P = X[: 200 * 24].reshape(200, 24, 3)
    np.testing.assert_array_equal(
        m.log_likelihood_sum(P), np.cumsum(_point_by_point(X[: 200 * 24], *args).reshape(200, 24), axis=1)[:, -1]
    )


def _numpy_mixture(X, means, sig, alp, logc):
    """Eq. 11's mixture over every component, in NumPy (``log_hmg`` per component, a log-sum-exp)."""
    from cimloc.maps.hmg import log_hmg

    terms = np.stack([log_hmg(X, means[j], sig[j], alp[j]) + logc[j] for j in range(means.shape[0])], axis=1)
    top = terms.max(axis=1)
    return top + np.log(np.exp(terms - top[:, None]).sum(axis=1))


@pytest.mark.parametrize("m", [1, 2, 7, 8, 9, 15, 16, 17, 33])
def test_every_list_length_gives_the_mixture(m):
    """The passes are padded to whole vector lanes: lists of every length mod 8 (all components,
    culling off) give NumPy's exhaustive mixture, for points near and far from the components."""
    from cimloc.maps.culling import _off
    from cimloc.maps.tail_culling import tail_off

    rng = np.random.default_rng(m)
    means = rng.uniform(0, 1, (m, 3))
    sig = rng.uniform(0.01, 0.05, (m, 3))
    alp = rng.uniform(0.0, 0.1, (m, 3))
    logc = rng.normal(0, 3, m)
    X = np.concatenate([means + rng.normal(0, 0.02, (m, 3)), rng.uniform(-0.5, 1.5, (500, 3))])
    got = hmgm_likelihood.hmgm_score_samples(X, means, alp, 1.0 / sig, logc, _off(m).arrays, tail_off().arrays)
    np.testing.assert_allclose(got, _numpy_mixture(X, means, sig, alp, logc), rtol=1e-12, atol=1e-12)


def test_points_across_absolute_cells_in_any_order():
    """A tail-grid cell overlaps several cells of the absolute grid (each point's list is loaded
    once per run, one slot per cell parity): points of the same cells in cell order, interleaved
    and reversed, each equal to the scalar kernel's value for it."""
    m = _map(False)
    g, t = m._current_grid(), m._current_tail()
    assert np.all(1.0 / g.inv_cell >= 1.0 / t.inv_cell)  # the absolute grid's cells are the larger
    rng = np.random.default_rng(11)
    X = m.means_[rng.integers(0, m.n_components, 6000)] + rng.normal(0, 0.15, (6000, 3))
    args = (m.means_, m._alp, m._inv_sig, m._logc, g.arrays, t.arrays)
    want = _scalar_scores(X, *args)
    cells = np.floor((X - g.origin) * g.inv_cell).astype(int)
    assert len({tuple(c) for c in cells}) > 8
    for idx in (np.arange(X.shape[0]), np.argsort(cells[:, 0] % 2, kind="stable"), np.arange(X.shape[0])[::-1]):
        np.testing.assert_allclose(m.score_samples(X[idx]), want[idx], rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(m.score_samples(X[idx][:500]), want[idx][:500], rtol=1e-14, atol=1e-14)
