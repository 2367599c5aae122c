"""Sweep specifications, cell ids and seeds, and the results folder (no cluster needed)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from cimloc.studies import ResultStore, StudyError, Sweep, execute_cell, read_results
from cimloc.studies.kinds import get_kind, parse_list
from cimloc.studies.provenance import git_revision
from cimloc.studies.store import cell_frame
from cimloc.studies.summary import summarize


def _sweep(**kw):
    base = dict(
        kind="kmeans-check",
        grid={"k": (2, 4)},
        trials=2,
        scenes=("none",),
        settings={"n_points": 2000, "true_k": 4, "rounds": 1},
    )
    base.update(kw)
    return Sweep(**base)


def test_cells_expand_the_grid_with_stable_ids_and_unique_seeds():
    cells = _sweep().cells()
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
    other = _sweep(grid={"k": (8, 4, 2)}).cells()
    same = {c.id: c.seed for c in other}
    for c in cells:
        assert same[c.id] == c.seed
    # another base seed gives other seeds, the same ids
    reseeded = {c.id: c.seed for c in _sweep(base_seed=1).cells()}
    assert set(reseeded) == {c.id for c in cells}
    assert all(reseeded[c.id] != c.seed for c in cells)
    assert all(0 <= c.seed < 2**63 for c in cells)


def test_same_seed_same_numbers_in_process():
    cell = _sweep().cells()[2]
    a, b = execute_cell(cell), execute_cell(cell)
    assert a == b
    other = _sweep().cells()[3]  # same k, next trial: other data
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
def test_bad_specs_name_the_field(kw, field):
    with pytest.raises(StudyError, match=f"field '{field}'"):
        _sweep(**kw)


def test_spec_round_trips_through_json():
    s = _sweep(grid={"bits": (2, 8, "fp")}, modes=("local", "global"))
    again = Sweep.from_dict(json.loads(json.dumps(s.to_dict())))
    assert again == s
    assert [c.id for c in again.cells()] == [c.id for c in s.cells()]


def test_parse_list():
    assert parse_list("2,4, 8,fp", field="--bits", convert=int, allowed=("fp",)) == (2, 4, 8, "fp")
    with pytest.raises(StudyError, match="--bits"):
        parse_list("2,x", field="--bits", convert=int, allowed=("fp",))
    with pytest.raises(StudyError, match="repeated"):
        parse_list("2,2", field="--bits", convert=int)


def test_unknown_kind_lists_the_known_ones():
    with pytest.raises(StudyError, match="kmeans-check"):
        get_kind("no-such-kind")


def test_store_writes_manifest_and_cells_and_refuses_another_sweep(tmp_path):
    sweep = _sweep(grid={"k": (2, 4, "auto")})
    store = ResultStore(tmp_path / "r")
    cells = store.open(sweep)
    m = json.loads((tmp_path / "r" / "manifest.json").read_text())
    assert m["sweep"] == sweep.to_dict()
    assert [c["seed"] for c in m["cells"]] == [c.seed for c in cells]
    assert m["cimloc_version"] and m["git_revision"] == git_revision()
    assert store.finished_ids() == set()
    # mixed int/str grid values are stored as text in every cell: one schema
    for c in cells[:3]:
        store.write_cell(cell_frame(sweep, c, [{"x": float(c.trial)}]), c.id)
    assert store.finished_ids() == {c.id for c in cells[:3]}
    df = store.read()
    assert list(df["cell_id"]) == [c.id for c in cells[:3]]
    assert df["k"].tolist() == ["2", "2", "4"]
    with pytest.raises(StudyError, match="cells are not finished"):
        store.read(require_complete=True)
    # a stray temporary file (a write cut short) is not a finished cell
    (store.cells_dir / f".{cells[3].id}.parquet.abc.parquet").write_bytes(b"partial")
    assert cells[3].id not in store.finished_ids()
    # another configuration in the same folder is refused, naming the field
    with pytest.raises(StudyError, match="field 'settings'.*another sweep"):
        ResultStore(tmp_path / "r").open(_sweep(grid={"k": (2, 4, "auto")}, settings={"n_points": 1}))
    # the same one reopens and keeps the finished cells
    ResultStore(tmp_path / "r").open(sweep)
    assert len(store.read()) == 3


def test_more_trials_extend_a_folder_and_keep_the_finished_cells(tmp_path):
    store = ResultStore(tmp_path / "r")
    cells = store.open(_sweep(trials=2))
    for c in cells:
        store.write_cell(cell_frame(_sweep(trials=2), c, [{"x": 1.0}]), c.id)
    more = ResultStore(tmp_path / "r").open(_sweep(trials=3))
    assert len(more) == 6 and {c.id for c in cells} <= {c.id for c in more}
    m = json.loads((tmp_path / "r" / "manifest.json").read_text())
    assert m["sweep"]["trials"] == 3 and len(m["cells"]) == 6 and len(m["runs"]) == 2
    assert store.finished_ids() == {c.id for c in cells}
    with pytest.raises(StudyError, match="field 'trials'.*another sweep"):  # fewer trials: refused
        ResultStore(tmp_path / "r").open(_sweep(trials=1))


def test_cell_rows_may_not_overwrite_identifiers(tmp_path):
    sweep = _sweep()
    c = sweep.cells()[0]
    with pytest.raises(StudyError, match="reserved"):
        cell_frame(sweep, c, [{"seed": 1}])
    with pytest.raises(StudyError, match="no rows"):
        cell_frame(sweep, c, [])


def test_read_results_rejects_foreign_folders(tmp_path):
    with pytest.raises(StudyError, match="no manifest"):
        read_results(tmp_path)
    (tmp_path / "manifest.json").write_text('{"format": "something-else"}')
    with pytest.raises(StudyError, match="field 'format'"):
        read_results(tmp_path)


def test_a_cell_file_with_foreign_rows_is_rejected(tmp_path):
    sweep = _sweep()
    store = ResultStore(tmp_path)
    cells = store.open(sweep)
    store.write_cell(cell_frame(sweep, cells[1], [{"x": 1.0}]), cells[0].id)
    with pytest.raises(StudyError, match="expected only"):
        store.read()


def test_summarize_means_over_trials():
    df = pd.DataFrame(
        {
            "cell_id": list("abcd"),
            "kind": "k",
            "scene": "s",
            "mode": "local",
            "trial": [0, 1, 0, 1],
            "seed": 1,
            "trial_seed": 1,
            "bits": ["2", "2", "fp", "fp"],
            "rmse_m": [1.0, 3.0, 0.5, 0.7],
        }
    )
    t = summarize(df, ["bits"])
    assert t["rmse_m"].tolist() == [2.0, 0.6]
    assert t["n"].tolist() == [2, 2]
    assert t["rmse_m_std"].iloc[0] == pytest.approx(np.sqrt(2.0))
