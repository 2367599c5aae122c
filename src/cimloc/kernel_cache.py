"""numba's disk cache, invalidated by any change to the package that holds the kernel.

numba stamps a cached kernel with its own source file only.  A kernel that calls a
compiled function from another module keeps its cached machine code after that module
changes (numba issue 1833, documented in numba's "Cache invalidation" notes): after an
upgrade in place, or a ``git pull`` in a development checkout, the old code would run
silently, or fail to load when the called module has moved.  :func:`stamp_by_package`
adds the digest of every ``.py`` file under a package's root to the stamp of each kernel
defined there, so that any change to the package recompiles its kernels once.

The stamp is installed by a cache locator placed first in numba's list; it finds the
cache folder exactly as numba would (``NUMBA_CACHE_DIR``, the ``__pycache__`` beside the
module, or the user-wide cache) and applies only to files under the registered roots,
so other code's kernels keep numba's behaviour.  Importing this module does not import
numba: the locator is installed when numba's caching module loads (or at once when it
already has).
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import os
import sys
from functools import cache
from pathlib import Path

_CACHING = "numba.core.caching"
_ROOTS: set[str] = set()


@cache
def package_digest(root: str) -> str:
    """SHA-256 hex digest of the relative path and bytes of every ``.py`` file under ``root``."""
    base = Path(root)
    h = hashlib.sha256()
    for path in sorted(base.rglob("*.py")):
        h.update(path.relative_to(base).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _root_of(py_file: str) -> str | None:
    path = os.path.realpath(py_file)
    for root in _ROOTS:
        if path.startswith(root + os.sep):
            return root
    return None


def _impl_class(caching):
    return getattr(caching, "CacheImpl", None) or caching._CacheImpl  # public name since numba 0.6x


def _install(caching) -> None:
    """Put the package-stamped locator first in numba's list of cache locators (once)."""
    impl = _impl_class(caching)
    if any(getattr(c, "_cimloc_package_stamped", False) for c in impl._locator_classes):
        return
    base = caching._CacheLocator
    numbas_own = list(impl._locator_classes)

    class PackageStampedLocator(base):
        """numba's own locator for the file, with the package's digest added to its source stamp."""

        _cimloc_package_stamped = True

        def __init__(self, inner, root: str):
            self._inner = inner
            self._root = root
            self._py_file = inner._py_file

        def ensure_cache_path(self):
            return self._inner.ensure_cache_path()

        def get_cache_path(self):
            return self._inner.get_cache_path()

        def get_source_stamp(self):
            return (self._inner.get_source_stamp(), package_digest(self._root))

        def get_disambiguator(self):
            return self._inner.get_disambiguator()

        @classmethod
        def from_function(cls, py_func, py_file):
            root = _root_of(py_file)
            if root is None:
                return None
            for other in numbas_own:
                inner = other.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner, root) if hasattr(inner, "_py_file") else inner
            return None

    impl._locator_classes.insert(0, PackageStampedLocator)


class _AfterCachingLoads(importlib.abc.MetaPathFinder):
    """Installs the locator right after numba's caching module is executed."""

    def find_spec(self, name, path, target=None):
        if name != _CACHING:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_install(module):
            exec_module(module)
            _install(module)

        spec.loader.exec_module = exec_then_install
        return spec


def stamp_by_package(root: str | os.PathLike) -> None:
    """Stamp every cached kernel defined under ``root`` with the digest of the whole package there."""
    _ROOTS.add(os.path.realpath(os.fspath(root)))
    if _CACHING in sys.modules:
        _install(sys.modules[_CACHING])
    elif not any(isinstance(f, _AfterCachingLoads) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterCachingLoads())
