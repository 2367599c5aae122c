"""The package's exception hierarchy.

Every error that a user can cause by bad input derives from :class:`CimlocError`; the
CLI turns it into one line on stderr and exit status 2.  Each module defines its own
subclass (``DatasetError`` in :mod:`cimloc.datasets`, ``SpiceError`` in
:mod:`cimloc.device.spice`, ...), and messages carry the values that failed: the file,
the line or field, what was found and what was expected.
"""

from __future__ import annotations

import os


class CimlocError(Exception):
    """Base class of every error raised on purpose by cimloc."""


class InputError(CimlocError, ValueError):
    """Bad input: a file, a field or an argument that does not hold what is expected.

    ``InputError(message, path=..., field=...)`` prefixes the message with the file and
    the field so that every such message names where the problem is.
    """

    def __init__(
        self, message: str, *, path: str | os.PathLike | None = None, field: str | None = None, line: int | None = None
    ):
        self.path = None if path is None else os.fspath(path)
        self.field = field
        self.line = line
        where = []
        if self.path is not None:
            where.append(self.path)
        if line is not None:
            where.append(f"line {line}")
        if field is not None:
            where.append(f"field '{field}'")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class FormatError(InputError):
    """A saved cimloc file (``.npz`` map, JSON card, results) is corrupt or of another kind/version."""


class WriteError(CimlocError):
    """An output could not be written: the path and the operating system's reason (no space, not a folder, ...)."""

    def __init__(self, path: str | os.PathLike | None, reason: str):
        self.path = None if path is None else os.fspath(path)
        self.reason = reason
        super().__init__(f"{self.path}: cannot write ({reason})" if self.path else f"cannot write ({reason})")
