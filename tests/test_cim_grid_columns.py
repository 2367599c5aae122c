"""cimloc.cim.grid_columns: each column's grid of the card's column table, against the table's own interpolation."""

import math

import numpy as np
import pytest

from cimloc.cim.grid_columns import grid_columns, table_offsets
from cimloc.device.card import load_default_card
from cimloc.device.column_table import trilinear


@pytest.fixture(scope="module")
def card():
    return load_default_card("nom")


def test_grids_interpolate_to_the_tables_current(card):
    rng = np.random.default_rng(0)
    D = rng.uniform(-0.4, 0.4, (5, 3))
    off = D + rng.normal(0, 0.005, (5, 3))
    ln_shift = rng.normal(0, 0.05, 5)
    i_ref = 1e-6
    grid, base, inv_step = grid_columns(card.column_table, D, off, ln_shift, 0.0, 1.0, i_ref)
    m = grid.shape[1]
    assert grid.dtype == np.float32 and grid.shape == (5, m, m, m) and inv_step == pytest.approx(20.0)
    # every grid covers the DAC range from its first node
    assert np.all(base <= 1e-9) and np.all(base + (m - 1) / inv_step >= 1.0 - 1e-9)
    v = rng.uniform(0.0, 1.0, (5, 50, 3))
    want = card.column_table.log_current(v, D, off) + ln_shift[:, None] - math.log(i_ref)
    for c in range(5):
        # the column's grid is the table's nodes from its first node on: read at V - base
        got = trilinear(grid[c].astype(np.float64), 0.0, 1.0 / inv_step, v[c] - base[c])
        np.testing.assert_allclose(got, want[c], rtol=0, atol=2e-5)  # float32 grids


def test_offsets_are_the_peak_move_and_the_current_change(card):
    D = np.array([[0.1, -0.2, 0.05]])
    mu = card.programmed_mu(D) + np.array([[0.003, -0.001, 0.0]])
    i0 = card.column_i0_A * np.exp(card.ln_ipeak_shift(D)) * 1.1
    off, ln_shift = table_offsets(card, D, mu, i0)
    np.testing.assert_allclose(off, D + [[0.003, -0.001, 0.0]], atol=1e-15)
    np.testing.assert_allclose(ln_shift, [math.log(1.1)], atol=1e-12)
