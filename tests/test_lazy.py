"""cimloc.lazy: the packages' re-exports resolve to their defining modules, on first use only."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
import types

import pytest

from cimloc.lazy import lazy_exports

PACKAGES = (
    "cimloc.geometry",
    "cimloc.datasets",
    "cimloc.maps",
    "cimloc.device",
    "cimloc.cim",
    "cimloc.localize",
    "cimloc.studies",
    "cimloc.studies.report",
)


@pytest.mark.parametrize("package", PACKAGES)
def test_every_exported_name_is_its_defining_modules_object(package):
    pkg = importlib.import_module(package)
    assert pkg.__all__ and len(set(pkg.__all__)) == len(pkg.__all__)
    for name in pkg.__all__:
        value = getattr(pkg, name)
        home = importlib.import_module(value.__module__) if hasattr(value, "__module__") else None
        if isinstance(value, (type, types.FunctionType)):
            assert getattr(home, name) is value, (package, name)
        assert name in dir(pkg)
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        pkg.no_such_name  # noqa: B018


def test_a_package_module_imports_without_its_siblings():
    code = (
        "import json, sys\n"
        "import cimloc.localize.config, cimloc.cim.config, cimloc.geometry.errors\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('cimloc'))))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = set(json.loads(r.stdout.strip().splitlines()[-1]))
    assert {"cimloc.localize", "cimloc.localize.config", "cimloc.cim.config"} <= loaded
    assert not loaded & {"cimloc.localize.filter", "cimloc.localize.resampling", "cimloc.cim.array"}
    assert not loaded & {"cimloc.geometry.rotations", "cimloc.geometry.camera"}


def test_first_use_imports_the_module_and_stores_the_value():
    code = (
        "import json, sys\n"
        "import cimloc.geometry as g\n"
        "before = 'cimloc.geometry.camera' in sys.modules\n"
        "cam = g.PinholeCamera\n"
        "print(json.dumps([before, 'cimloc.geometry.camera' in sys.modules, 'PinholeCamera' in vars(g)]))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(r.stdout.strip().splitlines()[-1]) == [False, True, True]


def test_a_name_from_two_modules_is_refused():
    with pytest.raises(ValueError, match="two modules"):
        lazy_exports("cimloc", {"cimloc.errors": ("CimlocError",), "cimloc.fileio": ("CimlocError",)})
