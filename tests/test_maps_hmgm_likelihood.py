"""The HMGM likelihood passes: their exponential within one ulp of NumPy's, and every density equal
to the scalar kernel's (the C library's ``exp``) to float rounding, with the same terms dropped."""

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
