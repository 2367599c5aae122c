"""cimloc.studies.spec: sweep specifications, cell ids and seeds (no cluster needed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cimloc.studies import StudyError, Sweep, execute_cell


def test_cells_expand_the_grid_with_stable_ids_and_unique_seeds(kmeans_sweep):
    cells = kmeans_sweep().cells()
    assert len(cells) == 4
    assert len({c.id for c in cells}) == 4
    assert len({c.seed for c in cells}) == 4
    # trial seeds are shared across grid points (common random numbers), distinct across trials
    by_trial = {}
    for c in cells:
        by_trial.setdefault(c.trial, set()).add(c.trial_seed)
    assert all(len(s) == 1 for s in by_trial.values())
    assert by_trial[0] != by_trial[1]
    # the same cell has the same id and seed whatever the order or size of the grid
    other = kmeans_sweep(grid={"k": (8, 4, 2)}).cells()
    same = {c.id: c.seed for c in other}
    for c in cells:
        assert same[c.id] == c.seed
    # another base seed gives other seeds, the same ids
    reseeded = {c.id: c.seed for c in kmeans_sweep(base_seed=1).cells()}
    assert set(reseeded) == {c.id for c in cells}
    assert all(reseeded[c.id] != c.seed for c in cells)
    assert all(0 <= c.seed < 2**63 for c in cells)


def test_same_seed_same_numbers_in_process(kmeans_sweep):
    cell = kmeans_sweep().cells()[2]
    a, b = execute_cell(cell), execute_cell(cell)
    assert a == b
    other = kmeans_sweep().cells()[3]  # same k, next trial: other data
    assert execute_cell(other)[0]["distortion_m2"] != a[0]["distortion_m2"]


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(trials=0), "trials"),
        (dict(modes=("sideways",)), "modes"),
        (dict(grid={"k": ()}), "k"),
        (dict(grid={"k": (2, 2)}), "k"),
        (dict(grid={"k": (np.nan,)}), "k"),
        (dict(grid={"k": ([1, 2],)}), "k"),
        (dict(scenes=()), "scenes"),
    ],
)
def test_bad_specs_name_the_field(kmeans_sweep, kw, field):
    with pytest.raises(StudyError, match=f"field '{field}'"):
        kmeans_sweep(**kw)


def test_spec_round_trips_through_json(kmeans_sweep):
    s = kmeans_sweep(grid={"bits": (2, 8, "fp")}, modes=("local", "global"))
    again = Sweep.from_dict(json.loads(json.dumps(s.to_dict())))
    assert again == s
    assert [c.id for c in again.cells()] == [c.id for c in s.cells()]
