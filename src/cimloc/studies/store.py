"""The results folder of a sweep: a JSON manifest and one Parquet file per finished cell.

Layout::

    DIR/manifest.json            configuration, cells and their seeds, cimloc version, git revision
    DIR/cells/<cell id>.parquet  the rows of one finished cell, written atomically

A cell file appears only once its cell is complete (temp file + rename via
:func:`cimloc.fileio.atomic_path`), so a crash or a killed worker never leaves half a
cell, and a re-run skips exactly the cells whose files are there.  Reading concatenates
the cell files in the manifest's cell order.

One writer: a sweep holds an ``fcntl`` lock on ``DIR/.lock`` for its whole life
(:meth:`ResultStore.lock`), and a second sweep on the folder is refused naming the
process that holds it.  The manifest is created with an exclusive link (it appears whole,
and only once).  A finished cell is trusted only if its file reads back and holds the
cell's id and seeds (the seeds depend on the base seed and on every setting, through the
cell id), so cells of another sweep are never adopted; an unreadable cell file is moved
to ``DIR/damaged/`` with a warning naming it, and its cell runs again.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import platform
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

import cimloc
from cimloc.fileio import atomic_path, make_dirs, read_json, umask, write_error, write_json
from cimloc.locks import exclusive_lock
from cimloc.studies.errors import StudyError
from cimloc.studies.provenance import git_revision
from cimloc.studies.spec import Cell, Sweep, resolved_defaults

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
CELLS = "cells"
DAMAGED = "damaged"
LOCK = ".lock"
#: Parquet schema-metadata key holding a cell file's identity (id, seeds, base seed, kind).
CELL_META_KEY = b"cimloc.cell"
MANIFEST_FORMAT = "cimloc.sweep"
MANIFEST_VERSION = 1
_NONE = object()

#: Columns every result row carries, before the grid parameters and the metrics.
CELL_COLUMNS = ("cell_id", "kind", "scene", "mode", "trial", "seed", "trial_seed")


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

    # -- one writer ---------------------------------------------------------------------
    def lock(self):
        """Hold the folder's lock (created if needed) for a ``with`` block; refused if another process has it."""
        make_dirs(self.path)
        return exclusive_lock(self.path / LOCK, what=f"results folder {self.path}")

    def check_writable(self) -> None:
        """Before any work: refuse a path that is a file, a folder of someone else's files, or unwritable.

        Creates nothing.  A sweep folder holds only ``manifest.json``, ``cells/``, ``damaged/``
        and the lock file, so a folder with other entries and no manifest is not one.
        """
        from cimloc.outdirs import check_output_dir

        if self.path.is_dir() and not self.exists():
            others = sorted(set(os.listdir(self.path)) - {LOCK, CELLS, DAMAGED, "config.toml"})
            if others:
                raise StudyError(
                    f"holds {len(others)} entries and no {MANIFEST} ({', '.join(others[:3])}); a sweep writes "
                    "only into a new, empty or its own results folder",
                    path=self.path,
                )
        check_output_dir(self.path, overwrite=True)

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

    def open(self, sweep: Sweep, defaults: Mapping[str, Any] | None = None) -> list[Cell]:
        """Create the manifest for ``sweep`` or check that the folder holds the same sweep.

        Returns the sweep's cells.  A folder holding another sweep is refused with the
        fields that differ, so results of different configurations are never mixed.  The one
        change accepted is more trials: a cell's id and seeds do not depend on the number of
        trials, so the finished trials stay valid and only the new ones run.  ``defaults``
        (the kind's, :attr:`cimloc.studies.kinds.SweepKind.defaults`) are what the cells read
        when the settings lack them: those in use are recorded as the manifest's
        ``defaults``, and a folder written with other values is refused the same way (a
        default changed in the code would otherwise mix old and new numbers under one id).
        """
        cells = sweep.cells()
        spec = sweep.to_dict()
        used = resolved_defaults(sweep.settings, defaults or {})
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
            was = m.get("defaults", used)  # a folder of a cimloc that recorded none: taken as is
            changed = sorted(k for k in set(was) | set(used) if was.get(k, _NONE) != used.get(k, _NONE))
            if changed:
                details = "; ".join(
                    f"{k}: folder has {was.get(k, 'none')!r}, this cimloc {used.get(k, 'none')!r}" for k in changed
                )
                raise StudyError(
                    f"was computed with other default settings ({details}); the cells would mix them; use another "
                    "output folder (or the cimloc that wrote this one)",
                    path=self.manifest_path,
                    field=changed[0],
                )
            m["defaults"] = used
            m["runs"] = m.get("runs", []) + [self._run_record(now)]
            write_json(self.manifest_path, m)
        else:
            stray = self.finished_ids()
            if stray:
                raise StudyError(
                    f"holds {len(stray)} cell files but no {MANIFEST}; they cannot be checked against this sweep, "
                    "so use another output folder (or restore the manifest)",
                    path=self.path,
                    field="cells",
                )
            m = {
                "format": MANIFEST_FORMAT,
                "format_version": MANIFEST_VERSION,
                "sweep": spec,
                "defaults": used,
                "cimloc_version": cimloc.__version__,
                "git_revision": git_revision(),
                "created": now,
                "runs": [self._run_record(now)],
                "cells": self._cell_records(cells),
            }
            self._create_manifest(m)
        make_dirs(self.cells_dir)
        return cells

    def _create_manifest(self, m: dict[str, Any]) -> None:
        """Write the manifest whole, failing if one exists already (``link`` is an exclusive create)."""
        make_dirs(self.path)
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{MANIFEST}.", dir=self.path)
            os.chmod(tmp, 0o666 & ~umask())
            with os.fdopen(fd, "w") as fh:
                json.dump(m, fh, indent=2)
                fh.write("\n")
            try:
                os.link(tmp, self.manifest_path)
            finally:
                os.unlink(tmp)
        except FileExistsError:
            raise StudyError(
                "was created by another sweep at the same moment; re-run to resume it", path=self.manifest_path
            ) from None
        except OSError as exc:
            raise write_error(exc, self.manifest_path) from None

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

    def write_cell(self, frame: pd.DataFrame, cell_id: str, cell: Cell | None = None) -> Path:
        """Write one cell's table atomically as ``cells/<cell_id>.parquet`` (with ``cell``'s identity as metadata)."""
        path = self.cell_path(cell_id)
        table = pa.Table.from_pandas(frame, preserve_index=False)
        if cell is not None:
            ident = {"id": cell.id, "kind": cell.kind, "seed": cell.seed, "trial_seed": cell.trial_seed}
            table = table.replace_schema_metadata({**(table.schema.metadata or {}), CELL_META_KEY: json.dumps(ident)})
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
        return path

    def _cell_rows(self, cid: str, seed: int | None, trial_seed: int | None, columns=None) -> pd.DataFrame:
        """The rows of cell file ``cid``, checked: readable, only that cell's rows, that cell's seeds."""
        p = self.cell_path(cid)
        try:
            df = pq.read_table(p, columns=columns).to_pandas()
        except (pa.ArrowException, OSError) as exc:
            raise DamagedCell(f"unreadable cell file ({exc})", path=p) from None
        if "cell_id" not in df.columns or set(df["cell_id"]) != {cid}:
            raise StudyError(
                f"holds rows of cells {sorted(set(df.get('cell_id', [])))}, expected only {cid}",
                path=p,
                field="cell_id",
            )
        for name, want in (("seed", seed), ("trial_seed", trial_seed)):
            if want is not None and name in df.columns and set(df[name].astype("int64")) != {int(want)}:
                raise StudyError(
                    f"holds results computed with {name} {sorted(set(df[name]))}, this sweep's cell has {want} "
                    "(another base seed or settings); use another output folder",
                    path=p,
                    field=name,
                )
        return df

    def verify_finished(self, cells: list[Cell]) -> tuple[set[str], list[Path]]:
        """Ids of the cells whose files read back as theirs, and the damaged files moved to ``damaged/``.

        A file of another sweep (other seeds) raises :class:`StudyError`; an unreadable one is moved
        aside (its cell is then not finished and runs again), with a warning naming it.  Temporary
        files of cells that were being written when a sweep was killed are removed (call with the
        folder's lock held).
        """
        done, moved = set(), []
        if self.cells_dir.is_dir():  # temporary files of cells in flight when a sweep was killed (we hold the lock)
            for tmp in self.cells_dir.glob(".*.parquet.*"):
                tmp.unlink(missing_ok=True)
        present = self.finished_ids()
        for c in cells:
            if c.id not in present:
                continue
            try:
                self._cell_rows(c.id, c.seed, c.trial_seed, columns=["cell_id", "seed", "trial_seed"])
            except DamagedCell as exc:
                moved.append(self._move_aside(c.id, str(exc)))
                continue
            done.add(c.id)
        return done, moved

    def _move_aside(self, cid: str, why: str) -> Path:
        src = self.cell_path(cid)
        dst_dir = make_dirs(self.path / DAMAGED)
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S")
        dst = dst_dir / f"{cid}.{stamp}.parquet"
        try:
            os.replace(src, dst)
        except OSError as exc:
            raise write_error(exc, src) from None
        log.warning("%s; moved to %s, the cell runs again", why, dst)
        return dst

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
        seeds = {c["id"]: (c.get("seed"), c.get("trial_seed")) for c in m["cells"]}
        frames = []
        for cid in order:
            if cid not in done:
                continue
            try:
                frames.append(self._cell_rows(cid, *seeds[cid]))
            except DamagedCell as exc:
                raise StudyError(f"{exc}; re-run the sweep to move it aside and redo the cell") from None
        if not frames:
            return pd.DataFrame(columns=list(CELL_COLUMNS))
        return pd.concat(frames, ignore_index=True)


class DamagedCell(StudyError):
    """A cell file that cannot be read (truncated, overwritten, not Parquet)."""


def read_results(path: str | os.PathLike, require_complete: bool = False) -> tuple[pd.DataFrame, dict]:
    """Read a sweep folder: ``(rows, manifest)``."""
    store = ResultStore(path)
    if not store.exists():
        raise StudyError("not a sweep results folder (no manifest.json)", path=path)
    return store.read(require_complete=require_complete), store.read_manifest()
