"""cimloc.kernel_cache: a cached kernel recompiles when a module it calls changes, in real processes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import cimloc
from cimloc import kernel_cache
from cimloc.kernel_cache import package_digest

HELPER = "from numba import njit\n\n\n@njit(cache=True)\ndef step():\n    return {value}\n"
KERNEL = textwrap.dedent(
    """
    from numba import njit
    from pkg.helper import step


    @njit(cache=True)
    def advance(x):
        return x + step()
    """
)
SCRIPT = textwrap.dedent(
    """
    import json, sys
    from cimloc.kernel_cache import stamp_by_package
    stamp_by_package(sys.argv[1])
    from pkg.kernel import advance
    value = advance(10)
    print(json.dumps({"value": int(value), "hits": sum(advance.stats.cache_hits.values())}))
    """
)


def _package(tmp_path: Path, value: int) -> Path:
    pkg = tmp_path / "pkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "helper.py").write_text(HELPER.format(value=value))
    (pkg / "kernel.py").write_text(KERNEL)
    return pkg


def _run(tmp_path: Path, pkg: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), *sys.path]))
    env.pop("NUMBA_CACHE_DIR", None)  # the cache beside the modules, in this test's folder
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(pkg)], cwd=tmp_path, env=env, capture_output=True, text=True, check=True
    )
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_a_kernel_recompiles_when_the_module_it_calls_changes(tmp_path):
    pkg = _package(tmp_path, 1)
    assert _run(tmp_path, pkg) == {"value": 11, "hits": 0}  # compiled
    assert _run(tmp_path, pkg) == {"value": 11, "hits": 1}  # unchanged package: loaded from the cache
    (pkg / "helper.py").write_text(HELPER.format(value=5))  # kernel.py itself is untouched
    assert _run(tmp_path, pkg) == {"value": 15, "hits": 0}  # recompiled with the new helper
    assert _run(tmp_path, pkg) == {"value": 15, "hits": 1}
    assert sorted(p.name.split("-")[0] for p in (pkg / "__pycache__").glob("*.nbi")) == [
        "helper.step",
        "kernel.advance",
    ]  # one index per kernel: the stale entry is replaced, not piled up


def test_the_package_digest_follows_every_python_file_and_nothing_else(tmp_path):
    pkg = _package(tmp_path, 1)
    first = package_digest.__wrapped__(str(pkg))
    assert package_digest.__wrapped__(str(pkg)) == first  # deterministic
    (pkg / "notes.txt").write_text("not code")
    assert package_digest.__wrapped__(str(pkg)) == first
    (pkg / "sub").mkdir()
    (pkg / "sub" / "more.py").write_text("x = 1\n")
    assert package_digest.__wrapped__(str(pkg)) != first  # a new module, however deep
    second = package_digest.__wrapped__(str(pkg))
    (pkg / "sub" / "more.py").write_text("x = 2\n")
    assert package_digest.__wrapped__(str(pkg)) != second  # a changed byte


def test_cimlocs_own_kernels_carry_the_package_stamp():
    assert os.path.realpath(os.path.dirname(cimloc.__file__)) in kernel_cache._ROOTS  # importing cimloc registers it
    code = textwrap.dedent(
        """
        import json
        from numba.core.registry import CPUDispatcher
        import cimloc.maps.kernels as k
        from cimloc.kernel_cache import package_digest
        import cimloc, os
        kernels = [v for v in vars(k).values() if isinstance(v, CPUDispatcher)]
        stamps = [d._cache._impl.locator.get_source_stamp() for d in kernels]
        root = os.path.realpath(os.path.dirname(cimloc.__file__))
        print(json.dumps({"n": len(kernels), "ok": all(s[1] == package_digest(root) for s in stamps)}))
        """
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["n"] > 0 and out["ok"]
