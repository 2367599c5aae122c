"""A second numba build of a kernel under a name of its own (a serial build beside a threaded one).

numba's on-disk cache names an entry by the Python function's qualified name and first line
and keys it by the signature alone, not by the compile options: two builds of the same
function (``parallel=True`` and not) would load each other's machine code.  :func:`build_as`
compiles a copy of the function renamed, so each build has its own cache entry.
"""

from __future__ import annotations

import types

from numba import njit


def build_as(dispatcher_or_func, name: str, **options):
    """``njit(cache=True, **options)`` of a copy of the kernel's Python function renamed ``name``."""
    f = getattr(dispatcher_or_func, "py_func", dispatcher_or_func)
    g = types.FunctionType(f.__code__, f.__globals__, name, f.__defaults__, f.__closure__)
    g.__qualname__ = name
    g.__doc__ = f.__doc__
    g.__module__ = f.__module__
    return njit(cache=True, **options)(g)
