"""Finding the report's inputs: sweep results folders, localization runs, device cards.

``cimloc report DIR...`` accepts any mix of folders; each is searched (a few levels
deep) for sweep folders (``manifest.json`` of format ``cimloc.sweep``) and localization
run folders (``metrics.json`` written by ``cimloc localize``).  Several folders of the
same sweep kind are concatenated (for example one per ``--param`` of a precision sweep).
A folder in which nothing is found, or a ``manifest.json`` that cannot be read, is an
error naming the folder or the file (never a silent skip).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from cimloc.studies.errors import StudyError
from cimloc.studies.store import MANIFEST, MANIFEST_FORMAT, read_results

MAX_DEPTH = 4


@dataclass
class SweepInput:
    path: Path
    kind: str
    rows: pd.DataFrame
    manifest: dict[str, Any]

    @property
    def n_cells(self) -> int:
        return len(self.manifest["cells"])

    @property
    def n_done(self) -> int:
        return int(self.rows["cell_id"].nunique()) if len(self.rows) else 0


@dataclass
class RunInput:
    """A ``cimloc localize`` output folder: its metrics and the files beside them."""

    path: Path
    metrics: dict[str, Any]


@dataclass
class Inputs:
    sweeps: list[SweepInput] = field(default_factory=list)
    runs: list[RunInput] = field(default_factory=list)

    def kind(self, name: str) -> pd.DataFrame:
        """All rows of the sweeps of kind ``name`` (an empty table if none)."""
        frames = [s.rows for s in self.sweeps if s.kind == name and len(s.rows)]
        if not frames:
            return pd.DataFrame()
        df = pd.concat(frames, ignore_index=True)
        return (
            df.drop_duplicates("cell_id", keep="last")
            if "model" not in df.columns
            else df.drop_duplicates(["cell_id", "model"], keep="last")
        )

    def kinds(self) -> list[str]:
        return sorted({s.kind for s in self.sweeps})


def _is_sweep(d: Path) -> bool:
    """Whether ``d`` is a sweep folder; a ``manifest.json`` that cannot be read is an error, not a skip."""
    m = d / MANIFEST
    if not m.is_file():
        return False
    try:
        data = json.loads(m.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as exc:
        raise StudyError(f"unreadable sweep manifest ({exc}); restore it or remove the folder", path=m) from None
    return isinstance(data, dict) and data.get("format") == MANIFEST_FORMAT


def discover(paths: list[str | os.PathLike]) -> Inputs:
    """Search ``paths`` for sweep folders and localization runs (see the module docstring)."""
    found = Inputs()
    seen: set[Path] = set()
    for p in paths:
        p = Path(p)
        if not p.exists():
            raise StudyError("input not found", path=p)
        if not p.is_dir():
            raise StudyError("expected a folder (a sweep results folder or a localization run)", path=p)
        before = (len(found.sweeps), len(found.runs))
        _walk(p, 0, found, seen)
        got = [s for s in found.sweeps[before[0] :] if len(s.rows)] + found.runs[before[1] :]
        if not got:
            raise StudyError(
                f"nothing to report: no sweep with finished cells ({MANIFEST}) and no localization run "
                f"(metrics.json) within {MAX_DEPTH} levels",
                path=p,
            )
    return found


def _walk(d: Path, depth: int, found: Inputs, seen: set[Path]) -> None:
    d = d.resolve()
    if d in seen:
        return
    seen.add(d)
    if _is_sweep(d):
        rows, manifest = read_results(d)
        found.sweeps.append(SweepInput(d, manifest["sweep"]["kind"], rows, manifest))
        return
    metrics = d / "metrics.json"
    if metrics.is_file():
        try:
            m = json.loads(metrics.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise StudyError(f"not valid JSON ({exc})", path=metrics) from None
        if isinstance(m, dict):
            found.runs.append(RunInput(d, m))
    if depth >= MAX_DEPTH:
        return
    for sub in sorted(x for x in d.iterdir() if x.is_dir() and not x.name.startswith(".")):
        _walk(sub, depth + 1, found, seen)
