"""Load the benchmark makes for itself, so that "a busy machine" is the same in every run.

- :func:`spinner`: one process spinning on a core (a compute job beside cimloc);
- :func:`churn`: processes that start, sleep a millisecond and exit at a high rate, several
  at a time (a build, a test suite, a Dask cluster starting and stopping workers): the load
  under which a parallel region's join waits for the scheduler.

Each is a context manager that starts the load, waits until it runs and stops it on exit.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import subprocess
import sys
import time

_CHURN = """
import subprocess, sys, time
end = time.monotonic() + float(sys.argv[1])
procs = []
while time.monotonic() < end:
    procs = [p for p in procs if p.poll() is None]
    while len(procs) < int(sys.argv[2]):
        procs.append(subprocess.Popen([sys.executable, "-S", "-c", "import time; time.sleep(0.001)"]))
    time.sleep(0.0005)
"""


def _spin(stop) -> None:
    x = 0
    while not stop.is_set():
        for _ in range(100_000):
            x += 1


@contextlib.contextmanager
def spinner(n: int = 1):
    """``n`` processes each spinning on a core while the block runs."""
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    procs = [ctx.Process(target=_spin, args=(stop,), daemon=True) for _ in range(n)]
    for p in procs:
        p.start()
    time.sleep(0.5)
    try:
        yield f"{n} spinning process(es)"
    finally:
        stop.set()
        for p in procs:
            p.join(5)
            if p.is_alive():
                p.kill()


@contextlib.contextmanager
def churn(parallel: int = 4, max_s: float = 600.0):
    """Short-lived processes (start, sleep 1 ms, exit), ``parallel`` at a time, while the block runs."""
    proc = subprocess.Popen([sys.executable, "-c", _CHURN, str(max_s), str(parallel)])
    time.sleep(1.0)
    try:
        yield f"process churn ({parallel} short-lived processes at a time)"
    finally:
        proc.terminate()
        proc.wait(10)


@contextlib.contextmanager
def idle():
    """No load of the benchmark's own (whatever else runs on the machine is reported as its load)."""
    yield "no added load"


CONDITIONS = {"idle": idle, "spinner": spinner, "churn": churn}
