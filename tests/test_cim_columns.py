"""Weights to integer column counts (Fig. 5a)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cimloc.cim import CimError, allocate_columns


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=300), st.integers(1, 2000))
def test_counts_sum_to_budget_and_follow_weights(w, budget):
    w = np.asarray(w)
    if w.sum() <= 0:
        w[0] = 1.0
    a = allocate_columns(w, budget)
    assert a.counts.sum() == budget
    assert np.all(a.counts >= 0)
    quota = w / w.sum() * budget
    # largest remainder: every count within one column of its quota, order follows the weights
    assert np.all(np.abs(a.counts - quota) < 1.0 + 1e-9)
    assert a.max_abs_error < 1.0 / budget + 1e-12
    order = np.argsort(quota)
    assert np.all(np.diff(a.counts[order]) >= -1)


def test_exact_weights_and_reported_error():
    a = allocate_columns([0.1, 0.2, 0.3, 0.4], 100)
    np.testing.assert_array_equal(a.counts, [10, 20, 30, 40])
    assert a.max_abs_error == pytest.approx(0.0, abs=1e-15)
    a = allocate_columns([1, 1, 1], 100)
    assert a.counts.sum() == 100 and sorted(a.counts) == [33, 33, 34]
    assert a.max_abs_error == pytest.approx(2 / 300)
    s = a.summary()
    assert s["budget"] == 100 and s["dropped"] == 0 and s["l1_weight_error"] == pytest.approx(4 / 300)


def test_many_components_small_budget_drops_and_minimum():
    w = np.linspace(1, 2, 256)
    a = allocate_columns(w, 100)
    assert a.counts.sum() == 100 and a.n_dropped == 156
    b = allocate_columns(w, 300, min_per_component=1)
    assert b.counts.sum() == 300 and b.counts.min() >= 1
    with pytest.raises(CimError, match="budget >= 256"):
        allocate_columns(w, 100, min_per_component=1)


@pytest.mark.parametrize("w", [[], [-1.0, 2.0], [np.nan, 1.0], [0.0, 0.0]])
def test_bad_weights(w):
    with pytest.raises(CimError, match="weights"):
        allocate_columns(w, 10)
