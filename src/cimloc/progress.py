"""Progress bars for long work: tqdm on stderr, on only where someone watches.

tqdm decides by itself: a bar is drawn when stderr is a terminal and left out otherwise
(``disable=None``), so the log files of batch jobs hold no ``\\r`` bars.  tqdm's own
environment variables (``TQDM_DISABLE=1``, ``TQDM_MININTERVAL``, ``TQDM_NCOLS``, ...)
override cimloc's choices here, because an argument is only passed to tqdm when no
``TQDM_<NAME>`` variable gives it.  ``CIMLOC_NO_PROGRESS=1`` (set on Dask workers and by
``cimloc -q``) turns every bar off.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from typing import Any, TypeVar

T = TypeVar("T")

#: cimloc's choices for tqdm's arguments; each one yields to a ``TQDM_<NAME>`` variable.
DEFAULTS: dict[str, Any] = {"disable": None, "leave": False, "dynamic_ncols": True}
#: Other variables an argument yields to (a fixed ``TQDM_NCOLS`` width is no dynamic width).
_ALSO_YIELDS_TO = {"dynamic_ncols": ("TQDM_NCOLS",)}


def bar_options(disable: bool | None = None, environ=None, **kw) -> dict[str, Any]:
    """The keyword arguments :func:`progress` gives tqdm (without the iterable, ``desc`` and ``total``).

    ``disable`` given by the caller wins; otherwise ``CIMLOC_NO_PROGRESS`` turns the bar off,
    and an argument named by a ``TQDM_<NAME>`` variable is left to tqdm (which reads it).
    """
    env = os.environ if environ is None else environ
    opts = {
        k: v
        for k, v in DEFAULTS.items()
        if not any(n in env for n in (f"TQDM_{k.upper()}", *_ALSO_YIELDS_TO.get(k, ())))
    }
    if disable is not None:
        opts["disable"] = disable
    elif env.get("CIMLOC_NO_PROGRESS"):
        opts["disable"] = True
    opts.update(kw)
    return opts


def progress(
    iterable: Iterable[T] | None = None, *, desc: str = "", total: int | None = None, disable: bool | None = None, **kw
):
    """Wrap ``iterable`` in a tqdm bar on stderr (see the module docstring for when it shows)."""
    from tqdm.auto import tqdm

    return tqdm(iterable, desc=desc, total=total, **bar_options(disable, **kw))
