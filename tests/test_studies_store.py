"""cimloc.studies.store: the results folder, its manifest (with cimloc.studies.provenance's revision) and cell files."""

from __future__ import annotations

import json

import pytest

from cimloc.studies import ResultStore, StudyError, read_results
from cimloc.studies.provenance import git_revision
from cimloc.studies.store import cell_frame


def test_store_writes_manifest_and_cells_and_refuses_another_sweep(kmeans_sweep, tmp_path):
    sweep = kmeans_sweep(grid={"k": (2, 4, "auto")})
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
        ResultStore(tmp_path / "r").open(kmeans_sweep(grid={"k": (2, 4, "auto")}, settings={"n_points": 1}))
    # the same one reopens and keeps the finished cells
    ResultStore(tmp_path / "r").open(sweep)
    assert len(store.read()) == 3


def test_more_trials_extend_a_folder_and_keep_the_finished_cells(kmeans_sweep, tmp_path):
    store = ResultStore(tmp_path / "r")
    cells = store.open(kmeans_sweep(trials=2))
    for c in cells:
        store.write_cell(cell_frame(kmeans_sweep(trials=2), c, [{"x": 1.0}]), c.id)
    more = ResultStore(tmp_path / "r").open(kmeans_sweep(trials=3))
    assert len(more) == 6 and {c.id for c in cells} <= {c.id for c in more}
    m = json.loads((tmp_path / "r" / "manifest.json").read_text())
    assert m["sweep"]["trials"] == 3 and len(m["cells"]) == 6 and len(m["runs"]) == 2
    assert store.finished_ids() == {c.id for c in cells}
    with pytest.raises(StudyError, match="field 'trials'.*another sweep"):  # fewer trials: refused
        ResultStore(tmp_path / "r").open(kmeans_sweep(trials=1))


def test_cell_rows_may_not_overwrite_identifiers(kmeans_sweep, tmp_path):
    sweep = kmeans_sweep()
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


def test_a_cell_file_with_foreign_rows_is_rejected(kmeans_sweep, tmp_path):
    sweep = kmeans_sweep()
    store = ResultStore(tmp_path)
    cells = store.open(sweep)
    store.write_cell(cell_frame(sweep, cells[1], [{"x": 1.0}]), cells[0].id)
    with pytest.raises(StudyError, match="expected only"):
        store.read()
