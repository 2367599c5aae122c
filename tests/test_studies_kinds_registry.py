"""cimloc.studies.kinds.registry and the kinds' lookup: registering once per name, finding kinds by name."""

from __future__ import annotations

import pytest

from cimloc.studies.errors import StudyError
from cimloc.studies.kinds import all_kinds, get_kind
from cimloc.studies.kinds.registry import KINDS, SweepKind, parse_list, register_kind


def _kind(name: str) -> SweepKind:
    return SweepKind(name, "a test kind", cell=lambda cell: [], add_arguments=lambda p: None, build=lambda a: ({}, {}))


def test_a_name_registers_once():
    k = _kind("test-registry-kind")
    try:
        assert register_kind(k) is k and KINDS["test-registry-kind"] is k
        assert register_kind(k) is k  # the same kind again (a module imported twice) is no error
        with pytest.raises(ValueError, match="registered twice"):
            register_kind(_kind("test-registry-kind"))
        assert get_kind("test-registry-kind") is k
    finally:
        KINDS.pop("test-registry-kind", None)


def test_the_shipped_kinds_register_on_lookup():
    kinds = all_kinds()
    assert {"kmeans-check", "precision", "variability", "components", "banks"} <= set(kinds)
    assert all(name == kind.name for name, kind in kinds.items())
    with pytest.raises(StudyError, match="unknown sweep kind 'nope'; known: ") as e:
        get_kind("nope")
    assert e.value.field == "kind" and "precision" in str(e.value)


def test_parse_list_keeps_words_and_converts_the_rest():
    assert parse_list(" 0.5, whole ,1", field="--tile-m", convert=float, allowed=("whole",)) == (0.5, "whole", 1.0)
    for bad, message in ((" , ", "empty list"), ("1,x", "not a valid float"), ("1,1.0", "repeated values")):
        with pytest.raises(StudyError, match=message) as e:
            parse_list(bad, field="--tile-m", convert=float)
        assert e.value.field == "--tile-m"


def test_unknown_kind_lists_the_known_ones():
    with pytest.raises(StudyError, match="kmeans-check"):
        get_kind("no-such-kind")
