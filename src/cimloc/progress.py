"""Progress bars for long work (tqdm on stderr, silenced with ``CIMLOC_NO_PROGRESS=1``)."""

from __future__ import annotations

import os
from collections.abc import Iterable
from typing import TypeVar

from tqdm.auto import tqdm

T = TypeVar("T")


def progress(
    iterable: Iterable[T] | None = None, *, desc: str = "", total: int | None = None, disable: bool | None = None, **kw
) -> tqdm[T]:
    """Wrap ``iterable`` in a progress bar; disabled when ``CIMLOC_NO_PROGRESS`` is set."""
    if disable is None:
        disable = bool(os.environ.get("CIMLOC_NO_PROGRESS"))
    return tqdm(iterable, desc=desc, total=total, disable=disable, leave=False, dynamic_ncols=True, **kw)
