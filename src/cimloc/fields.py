"""Checks of one configuration field each, raising the caller's error class with the field's name.

The array's configuration (:mod:`cimloc.cim.config`, :class:`~cimloc.cim.errors.CimError`)
and the filter's (:mod:`cimloc.localize.config`, ``FilterError``) check their fields here,
so a bad value gives the same message in both.  Every check takes the error class (an
:class:`~cimloc.errors.InputError` subclass), the field's section (``""`` for a top-level
field) and name, and the value; the error's ``field`` is ``"section.name"``.
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np

from cimloc.errors import InputError

__all__ = ["field_name", "check_int", "check_number", "check_flag", "check_choice"]


def field_name(section: str, name: str) -> str:
    """``"section.name"``, or ``name`` for a top-level field (``section == ""``)."""
    return f"{section}.{name}" if section else name


def check_int(error: type[InputError], section: str, name: str, value, lo: int, hi: int | None = None) -> None:
    """An integer (not a bool) in ``[lo, hi]``; ``hi = None`` has no upper limit."""
    top = "inf" if hi is None else hi
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise error(f"expected an integer in [{lo}, {top}], got {value!r}", field=field_name(section, name))
    if int(value) < lo or (hi is not None and int(value) > hi):
        raise error(f"expected an integer in [{lo}, {top}], got {value}", field=field_name(section, name))


def check_number(
    error: type[InputError],
    section: str,
    name: str,
    value,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
) -> None:
    """A finite real number (not a bool), at least ``lo`` (above it if ``lo_open``) and at most ``hi``."""
    where = field_name(section, name)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise error(f"expected a number, got {value!r}", field=where)
    v = float(value)
    if not np.isfinite(v):
        raise error(f"expected a finite number, got {v}", field=where)
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise error(f"expected a value {'>' if lo_open else '>='} {lo}, got {v}", field=where)
    if hi is not None and v > hi:
        raise error(f"expected a value <= {hi}, got {v}", field=where)


def check_flag(error: type[InputError], section: str, name: str, value) -> None:
    """``True`` or ``False`` (Python's or NumPy's)."""
    if not isinstance(value, (bool, np.bool_)):
        raise error(f"expected true or false, got {value!r}", field=field_name(section, name))


def check_choice(error: type[InputError], section: str, name: str, value, choices: Collection[str]) -> None:
    """One of ``choices``."""
    if value not in choices:
        raise error(f"expected one of {sorted(choices)}, got {value!r}", field=field_name(section, name))
