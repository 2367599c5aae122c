"""The error every geometry function raises on bad input."""

from __future__ import annotations

from cimloc.errors import InputError


class GeometryError(InputError):
    """Invalid geometric input (non-finite values, a zero quaternion, a malformed pose).

    ``index`` is the flat index of the first offending element along the leading axes when
    the input is a batch (``None`` otherwise), so file readers can name the line.
    """

    def __init__(self, message: str, *, index: int | None = None, **kw):
        self.index = index
        super().__init__(message, **kw)
