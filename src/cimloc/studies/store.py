"""The results folder of a sweep: a JSON manifest and one Parquet file per finished cell.

Layout::

    DIR/manifest.json            configuration, cells and their seeds, cimloc version, git revision
    DIR/cells/<cell id>.parquet  the rows of one finished cell, written atomically

A cell file appears only once its cell is complete (temp file + rename via
:func:`cimloc.fileio.atomic_path`), so a crash or a killed worker never leaves half a
cell, and a re-run skips exactly the cells whose files are there.  Reading concatenates
the cell files in the manifest's cell order.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

import cimloc
from cimloc.fileio import atomic_path, read_json, write_json
from cimloc.paths import REPO_ROOT
from cimloc.studies.errors import StudyError
from cimloc.studies.spec import Cell, Sweep

MANIFEST = "manifest.json"
CELLS = "cells"
MANIFEST_FORMAT = "cimloc.sweep"
MANIFEST_VERSION = 1

#: Columns every result row carries, before the grid parameters and the metrics.
CELL_COLUMNS = ("cell_id", "kind", "scene", "mode", "trial", "seed", "trial_seed")


def git_revision(repo: str | os.PathLike = REPO_ROOT) -> str:
    """``git rev-parse HEAD`` of the source tree (``+dirty`` if it has changes), or ``"unknown"``."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return "unknown"
        dirty = (
            subprocess.run(
                ["git", "diff", "--quiet", "HEAD", "--", "src"], cwd=repo, capture_output=True, timeout=10
            ).returncode
            != 0
        )
        return rev.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def cell_frame(sweep: Sweep, cell: Cell, rows: list[dict[str, Any]]) -> pd.DataFrame:
    """The table of one cell: its identifying columns, its grid values, then the metric rows.

    Grid parameters that hold any string in the sweep (``bits`` with ``fp``) are stored as
    text in every cell, so all cell files share one schema.
    """
    if not rows:
        raise StudyError(f"cell {cell.id} of kind {cell.kind!r} returned no rows", field="rows")
    reserved = set(CELL_COLUMNS) | set(cell.params)
    records = []
    for r in rows:
        clash = reserved & set(r)
        if clash:
            raise StudyError(
                f"cell function of kind {cell.kind!r} returned reserved columns {sorted(clash)}", field="rows"
            )
        rec = {
            "cell_id": cell.id,
            "kind": cell.kind,
            "scene": cell.scene,
            "mode": cell.mode,
            "trial": cell.trial,
            "seed": cell.seed,
            "trial_seed": cell.trial_seed,
        }
        for name, value in cell.params.items():
            rec[name] = str(value) if sweep.param_is_text(name) else value
        rec.update(r)
        records.append(rec)
    return pd.DataFrame.from_records(records)


class ResultStore:
    """A sweep's results folder (see the module docstring for the layout)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.cells_dir = self.path / CELLS
        self.manifest_path = self.path / MANIFEST

    # -- manifest -------------------------------------------------------------------------
    def exists(self) -> bool:
        return self.manifest_path.is_file()

    def read_manifest(self) -> dict[str, Any]:
        m = read_json(self.manifest_path)
        if not isinstance(m, dict) or m.get("format") != MANIFEST_FORMAT:
            raise StudyError(
                f"not a cimloc sweep manifest (format {m.get('format') if isinstance(m, dict) else None!r}, "
                f"expected {MANIFEST_FORMAT!r})",
                path=self.manifest_path,
                field="format",
            )
        if not isinstance(m.get("format_version"), int) or m["format_version"] > MANIFEST_VERSION:
            raise StudyError(
                f"manifest format version {m.get('format_version')!r} is not supported "
                f"(this cimloc reads 1..{MANIFEST_VERSION})",
                path=self.manifest_path,
                field="format_version",
            )
        for key in ("sweep", "cells"):
            if key not in m:
                raise StudyError("missing", path=self.manifest_path, field=key)
        return m

    def sweep(self) -> Sweep:
        return Sweep.from_dict(self.read_manifest()["sweep"])

    def open(self, sweep: Sweep) -> list[Cell]:
        """Create the manifest for ``sweep`` or check that the folder holds the same sweep.

        Returns the sweep's cells.  A folder holding another sweep is refused with the
        fields that differ, so results of different configurations are never mixed.  The one
        change accepted is more trials: a cell's id and seeds do not depend on the number of
        trials, so the finished trials stay valid and only the new ones run.
        """
        cells = sweep.cells()
        spec = sweep.to_dict()
        now = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        if self.exists():
            m = self.read_manifest()
            old = m["sweep"]
            diff = sorted(k for k in set(old) | set(spec) if old.get(k) != spec.get(k))
            if diff == ["trials"] and int(spec["trials"]) > int(old["trials"]):
                m["sweep"], m["cells"] = spec, self._cell_records(cells)
                diff = []
            if diff:
                details = "; ".join(f"{k}: folder has {old.get(k)!r}, this run asks {spec.get(k)!r}" for k in diff)
                raise StudyError(
                    f"holds another sweep ({details}); use another output folder",
                    path=self.manifest_path,
                    field=diff[0],
                )
            m["runs"] = m.get("runs", []) + [self._run_record(now)]
        else:
            m = {
                "format": MANIFEST_FORMAT,
                "format_version": MANIFEST_VERSION,
                "sweep": spec,
                "cimloc_version": cimloc.__version__,
                "git_revision": git_revision(),
                "created": now,
                "runs": [self._run_record(now)],
                "cells": self._cell_records(cells),
            }
        self.cells_dir.mkdir(parents=True, exist_ok=True)
        write_json(self.manifest_path, m)
        return cells

    @staticmethod
    def _cell_records(cells: list[Cell]) -> list[dict[str, Any]]:
        return [
            {
                "id": c.id,
                "params": c.params,
                "scene": c.scene,
                "mode": c.mode,
                "trial": c.trial,
                "seed": c.seed,
                "trial_seed": c.trial_seed,
            }
            for c in cells
        ]

    @staticmethod
    def _run_record(now: str) -> dict[str, Any]:
        return {
            "started": now,
            "cimloc_version": cimloc.__version__,
            "git_revision": git_revision(),
            "host": platform.node(),
            "python": platform.python_version(),
        }

    # -- cells ----------------------------------------------------------------------------
    def cell_path(self, cell_id: str) -> Path:
        return self.cells_dir / f"{cell_id}.parquet"

    def finished_ids(self) -> set[str]:
        """Ids of the cells whose result file is in place (temporary files are ignored)."""
        if not self.cells_dir.is_dir():
            return set()
        return {p.stem for p in self.cells_dir.glob("*.parquet") if not p.name.startswith(".")}

    def write_cell(self, frame: pd.DataFrame, cell_id: str) -> Path:
        """Write one cell's table atomically as ``cells/<cell_id>.parquet``."""
        path = self.cell_path(cell_id)
        table = pa.Table.from_pandas(frame, preserve_index=False)
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
        return path

    def read(self, require_complete: bool = False) -> pd.DataFrame:
        """All finished cells' rows, in the manifest's cell order (an empty table if none).

        With ``require_complete`` a missing cell raises :class:`StudyError` naming how many.
        """
        m = self.read_manifest()
        order = [c["id"] for c in m["cells"]]
        done = self.finished_ids()
        missing = [i for i in order if i not in done]
        if require_complete and missing:
            raise StudyError(
                f"{len(missing)} of {len(order)} cells are not finished "
                f"(first: {missing[0]}); re-run the sweep to complete it",
                path=self.path,
                field="cells",
            )
        frames = []
        for cid in order:
            if cid not in done:
                continue
            p = self.cell_path(cid)
            try:
                df = pq.read_table(p).to_pandas()
            except (pa.ArrowException, OSError) as exc:
                raise StudyError(f"unreadable cell file ({exc})", path=p) from None
            if "cell_id" not in df.columns or set(df["cell_id"]) != {cid}:
                raise StudyError(
                    f"holds rows of cells {sorted(set(df.get('cell_id', [])))}, expected only {cid}",
                    path=p,
                    field="cell_id",
                )
            frames.append(df)
        if not frames:
            return pd.DataFrame(columns=list(CELL_COLUMNS))
        return pd.concat(frames, ignore_index=True)


def read_results(path: str | os.PathLike, require_complete: bool = False) -> tuple[pd.DataFrame, dict]:
    """Read a sweep folder: ``(rows, manifest)``."""
    store = ResultStore(path)
    if not store.exists():
        raise StudyError("not a sweep results folder (no manifest.json)", path=path)
    return store.read(require_complete=require_complete), store.read_manifest()
