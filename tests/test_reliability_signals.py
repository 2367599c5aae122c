"""Real signals sent to a real ``python -m cimloc`` process: one line, exit 130/143, nothing half-written."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

SRC = str(Path(__file__).resolve().parents[1] / "src")


def start(*args, cwd=None):
    env = {**os.environ, "PYTHONPATH": SRC, "CIMLOC_NO_PROGRESS": "1", "NUMBA_NUM_THREADS": "2"}
    return subprocess.Popen(
        [sys.executable, "-m", "cimloc", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=cwd,
    )


def _caught(pid: int) -> int:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("SigCgt:"):
                return int(line.split()[1], 16)
    return 0


def wait_until(proc, cond, timeout=240.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"ended before the signal (rc {proc.returncode}): {err[-2000:]}")
        if cond():
            return
        time.sleep(0.05)
    proc.kill()
    pytest.fail("the process never reached the state to signal")


def in_main(proc) -> bool:
    """cimloc's handler for SIGTERM is installed (Python alone catches only SIGINT)."""
    return bool(_caught(proc.pid) & (1 << (signal.SIGTERM - 1)))


@pytest.fixture(scope="module")
def cloud(tmp_path_factory):
    from cimloc.datasets import write_ply
    from cimloc.datasets.pointcloud import PointCloud

    p = tmp_path_factory.mktemp("cloud") / "cloud.ply"
    write_ply(p, PointCloud(np.random.default_rng(0).normal(size=(20000, 3))))
    return p


_IN_EM = r"""
import os, sys
import cimloc.maps.kernels as kernels
real = kernels.gmm_em_pass  # the compiled EM pass itself runs; the first call leaves a flag file
def em_pass(*a):
    if not os.path.exists(sys.argv[1]):
        open(sys.argv[1], "w").close()
    return real(*a)
kernels.gmm_em_pass = em_pass
from cimloc.cli import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.parametrize("sig, rc, word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")])
def test_signal_during_numba_em_is_one_line_and_leaves_nothing(tmp_path, cloud, sig, rc, word):
    out = tmp_path / "out" / "m.npz"
    flag = tmp_path / "in-em"
    args = ["fit", cloud, "--model", "gmm", "-m", "64", "--max-iter", "100000", "--tol", "0", "-o", out]
    proc = subprocess.Popen(
        [sys.executable, "-c", _IN_EM, flag, *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": SRC, "CIMLOC_NO_PROGRESS": "1", "NUMBA_NUM_THREADS": "2"},
    )
    wait_until(proc, flag.exists)
    time.sleep(1.0)  # well inside EM's compiled passes
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == rc, err
    assert "Traceback" not in err and "SystemError" not in err
    assert err.strip().splitlines() == [f"cimloc fit: {word} ({signal.Signals(sig).name})"]
    assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []


@pytest.mark.parametrize("delay", [0.0, 1.5, 3.0])
def test_sigint_at_any_moment_of_the_start_is_one_line(tmp_path, delay):
    proc = start("localize", "--dataset", "synthetic", "--frames", "3", "--particles", "20", "-o", tmp_path / "o")
    wait_until(proc, lambda: in_main(proc))
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:  # finished before the signal: then its output is complete
        assert (tmp_path / "o" / "metrics.json").is_file()
        return
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["cimloc localize: interrupted (SIGINT)"], err
    assert not (tmp_path / "o").exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".o")]


def test_a_killed_render_leaves_a_hidden_partial_that_the_next_run_removes(tmp_path):
    out = tmp_path / "seq"
    proc = start("render", "--scene", "synthetic", "--scale", "0.1", "-o", out)
    wait_until(
        proc,
        lambda: any((p / "depth").is_dir() and any((p / "depth").iterdir()) for p in tmp_path.glob(".seq.partial-*")),
    )
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert not out.exists() and list(tmp_path.glob(".seq.partial-*"))  # killed: nothing at -o, the partial hidden
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "cimloc",
            "render",
            "--scene",
            "synthetic",
            "--scale",
            "0.05",
            "--frames",
            "2",
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": SRC, "CIMLOC_NO_PROGRESS": "1"},
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]
    assert len(list((out / "depth").glob("*.png"))) == 2


def test_sigint_of_a_sweep_stops_its_cluster_and_keeps_finished_cells(tmp_path):
    out = tmp_path / "sw"
    proc = start("sweep", "kmeans-check", "--k", "1,2,3,4,5,6,7,8", "--trials", "40", "--workers", "1", "-o", out)
    wait_until(proc, lambda: len(list((out / "cells").glob("*.parquet"))) >= 2 if (out / "cells").is_dir() else False)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == "cimloc sweep: interrupted (SIGINT)"
    assert not list((out / "cells").glob(".*"))  # no temporary cell file left
