"""The sweep kinds: what each cell computes and how its grid is given on the CLI.

:mod:`~cimloc.studies.kinds.registry` holds :class:`SweepKind` and the registry; the kind
modules (:mod:`~cimloc.studies.kinds.kmeans_check`, :mod:`~cimloc.studies.kinds.precision`,
:mod:`~cimloc.studies.kinds.variability`, :mod:`~cimloc.studies.kinds.components`,
:mod:`~cimloc.studies.kinds.banks`, :mod:`~cimloc.studies.kinds.weighting`; the localization kinds'
shared parts are :mod:`~cimloc.studies.kinds.cells` and :mod:`~cimloc.studies.kinds.options`)
register their kinds when imported; :func:`all_kinds` and :func:`get_kind` import them and
look kinds up.
"""

from __future__ import annotations

from cimloc.studies.errors import StudyError
from cimloc.studies.kinds.registry import KINDS, CellFn, SweepKind, parse_list, register_kind


def _load_all() -> None:
    # Importing the modules registers their kinds, in this order (the order ``cimloc sweep --help`` lists them).
    from cimloc.studies.kinds import kmeans_check  # noqa: F401

    try:
        from cimloc.studies.kinds import precision, variability, components, banks, weighting  # noqa: F401  # isort: skip
    except ImportError as exc:  # a dependency layer missing from this install
        _load_errors["localization"] = str(exc)


_load_errors: dict[str, str] = {}


def all_kinds() -> dict[str, SweepKind]:
    """Every registered kind, by name."""
    _load_all()
    return dict(KINDS)


def get_kind(name: str) -> SweepKind:
    """The kind called ``name``; :class:`StudyError` listing the known kinds otherwise."""
    kinds = all_kinds()
    if name not in kinds:
        extra = f" (not loaded: {_load_errors})" if _load_errors else ""
        raise StudyError(f"unknown sweep kind {name!r}; known: {sorted(kinds)}{extra}", field="kind")
    return kinds[name]


__all__ = ["SweepKind", "CellFn", "KINDS", "register_kind", "parse_list", "all_kinds", "get_kind"]
