"""The OpenMP workers' spin: set by ``import cimloc`` unless the user chose one, and read by libgomp."""

from __future__ import annotations

import os
import subprocess
import sys

from cimloc.openmp import SPINCOUNT, limit_spinning


def test_set_only_when_the_user_chose_nothing():
    env = {}
    assert limit_spinning(env) and env == {"GOMP_SPINCOUNT": str(SPINCOUNT)}
    for mine in ({"GOMP_SPINCOUNT": "5"}, {"OMP_WAIT_POLICY": "active"}):
        env = dict(mine)
        assert not limit_spinning(env) and env == mine


def _child(code: str, **env) -> str:
    base = {k: v for k, v in os.environ.items() if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}
    r = subprocess.run([sys.executable, "-c", code], env={**base, **env}, capture_output=True, text=True, check=True)
    return r.stdout.strip()


def test_import_cimloc_sets_it_before_the_workers_start():
    # the parallel kernel runs after the import, so libgomp, loaded by numba's first parallel
    # call, finds the setting in the process environment (libgomp's own getenv reads it)
    code = (
        "import ctypes, numpy as np, cimloc\n"
        "from numba import njit, prange\n"
        "@njit(parallel=True)\n"
        "def f(a):\n"
        "    s = 0.0\n"
        "    for i in prange(a.size):\n"
        "        s += a[i]\n"
        "    return s\n"
        "f(np.ones(100))\n"
        "getenv = ctypes.CDLL(None).getenv\n"
        "getenv.restype = ctypes.c_char_p\n"
        "print(getenv(b'GOMP_SPINCOUNT').decode())\n"
    )
    assert _child(code) == str(SPINCOUNT)
    assert _child(code, GOMP_SPINCOUNT="123") == "123"
    assert _child("import os, cimloc; print(os.environ.get('GOMP_SPINCOUNT'))", OMP_WAIT_POLICY="passive") == "None"
