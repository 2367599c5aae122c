"""cimloc.compiled.build_as: a second build of a kernel with a cache entry of its own, in real processes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

KERNELS = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from numba import njit, prange
    from cimloc.compiled import build_as

    @njit(cache=True, parallel=True)
    def total(x):
        s = 0.0
        for i in prange(x.shape[0]):
            s += x[i]
        return s

    total_serial = build_as(total, "total_serial")

    x = np.arange(1000.0)
    out = [float(total(x)), float(total_serial(x))]
    hits = [sum(f.stats.cache_hits.values()) for f in (total, total_serial)]
    print(json.dumps({"sums": out, "hits": hits, "name": total_serial.py_func.__qualname__,
                      "parallel": [f.targetoptions.get("parallel", False) for f in (total, total_serial)]}))
    """
)


def _run(folder: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(folder), *sys.path]))
    env.pop("NUMBA_CACHE_DIR", None)  # the cache beside the module, in this test's folder
    r = subprocess.run(
        [sys.executable, "-c", "import kernels"], cwd=folder, env=env, capture_output=True, text=True, check=True
    )
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_the_two_builds_have_their_own_cache_entries_and_load_them(tmp_path):
    (tmp_path / "kernels.py").write_text(KERNELS)
    first = _run(tmp_path)
    assert first["sums"] == [499500.0, 499500.0]  # sum(range(1000))
    assert first["name"] == "total_serial" and first["parallel"] == [True, False]
    assert first["hits"] == [0, 0]  # compiled, not loaded
    index = sorted(p.name.split("-")[0] for p in (tmp_path / "__pycache__").glob("*.nbi"))
    assert index == ["kernels.total", "kernels.total_serial"]  # one entry per build, not one shared
    again = _run(tmp_path)  # a fresh process loads each build from its own entry
    assert again["sums"] == first["sums"] and again["hits"] == [1, 1]
