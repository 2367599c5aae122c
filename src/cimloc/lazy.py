"""Lazy re-exports for the package ``__init__`` files (PEP 562).

A package lists the public names of its modules in one table, ``{module: (names...)}``, or
:data:`OWN_ALL` for a module whose own ``__all__`` lists them (read from its source, so
that the names have one list); :func:`lazy_exports` turns the table into the package's
``__getattr__``, ``__dir__`` and ``__all__``.  A name's module is imported the first time the name is asked for, so that
importing one module of a package (``cimloc.localize.config``) runs a light ``__init__``
and not every sibling module with its numba kernels, and ``from cimloc.cim import
program_array`` still works.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import re
from collections.abc import Callable, Mapping

#: A table value: re-export the names of the module's own ``__all__``.
OWN_ALL = "__all__"
_ALL_LIST = re.compile(r"^__all__\s*=\s*(\[[^\]]*\]|\([^)]*\))", re.MULTILINE)


def module_all(module: str) -> tuple[str, ...]:
    """The names of ``module``'s literal ``__all__``, read from its source without importing it."""
    spec = importlib.util.find_spec(module)
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        raise ImportError(f"no source file for {module!r} to read its __all__ from")
    with open(spec.origin, encoding="utf-8") as fh:
        found = _ALL_LIST.search(fh.read())
    if found is None:
        raise ValueError(f"{module}: no literal __all__ list at the start of a line")
    return tuple(ast.literal_eval(found.group(1)))


def lazy_exports(
    package: str, table: Mapping[str, tuple[str, ...] | str]
) -> tuple[Callable[[str], object], Callable[[], list[str]], list[str]]:
    """``(__getattr__, __dir__, __all__)`` of ``package`` re-exporting ``table``'s names.

    ``table`` maps a full module name (``"cimloc.cim.array"``) to the names taken from it,
    or to :data:`OWN_ALL` for the names of the module's ``__all__`` (:func:`module_all`).
    ``__getattr__`` imports the module, stores the value in the package's namespace (so it is
    looked up once) and returns it; a name not in the table raises :class:`AttributeError`,
    as a plain module does.
    """
    table = {module: module_all(module) if names == OWN_ALL else tuple(names) for module, names in table.items()}
    where = {name: module for module, names in table.items() for name in names}
    if len(where) != sum(len(names) for names in table.values()):
        raise ValueError(f"{package}: a name re-exported from two modules")
    namespace = importlib.import_module(package).__dict__

    def __getattr__(name: str):
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *where})

    return __getattr__, __dir__, list(where)
