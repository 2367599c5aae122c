"""The registry of sweep kinds and the parser of the kinds' CLI lists.

A kind is a :class:`SweepKind`: a name, a one-line summary, the cell function (a
module-level function ``cell(cell: Cell) -> list[dict]`` so that Dask workers import it
by name), and the two CLI hooks ``add_arguments(parser)`` / ``build(args) -> (grid,
settings)``.  Kind modules import this module and register their kinds on import
(:func:`register_kind`); :func:`cimloc.studies.kinds.get_kind` looks one up.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from cimloc.studies.errors import StudyError
from cimloc.studies.spec import Cell

CellFn = Callable[[Cell], list[dict[str, Any]]]


@dataclass(frozen=True)
class SweepKind:
    """One kind of sweep (see the module docstring)."""

    name: str
    summary: str
    cell: CellFn
    add_arguments: Callable[[argparse.ArgumentParser], None]
    build: Callable[[argparse.Namespace], tuple[dict[str, tuple], dict[str, Any]]]
    default_scenes: tuple[str, ...] = ("synthetic",)
    default_trials: int = 1
    #: The values its cells read when the settings lack them (checked against a resumed folder's manifest).
    defaults: Mapping[str, Any] = field(default_factory=dict)


KINDS: dict[str, SweepKind] = {}


def register_kind(kind: SweepKind) -> SweepKind:
    """Add ``kind`` to :data:`KINDS` (once per name) and return it."""
    if kind.name in KINDS and KINDS[kind.name] is not kind:
        raise ValueError(f"sweep kind {kind.name!r} registered twice")
    KINDS[kind.name] = kind
    return kind


def parse_list(text: str, *, field: str, convert: Callable[[str], Any] = str, allowed: tuple[str, ...] = ()) -> tuple:
    """Parse a comma-separated CLI list (``"2,4,8,fp"``); words in ``allowed`` stay strings."""
    items = [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise StudyError(f"empty list {text!r}", field=field)
    out = []
    for t in items:
        if t in allowed:
            out.append(t)
            continue
        try:
            out.append(convert(t))
        except ValueError:
            extra = f" or one of {list(allowed)}" if allowed else ""
            raise StudyError(f"{t!r} in {text!r} is not a valid {convert.__name__}{extra}", field=field) from None
    if len(set(out)) != len(out):
        raise StudyError(f"repeated values in {text!r}", field=field)
    return tuple(out)
