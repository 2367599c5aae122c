"""The measured thread choice against both fixed choices, idle and under the benchmark's own load.

Workload: the CIM lookup-table log-likelihood of ``bench_cim`` (100 particles x 3072 pixels,
256 components, scene 03). Under each load of :mod:`benchmarks.load` the kernel is timed on
one thread, on all threads and with :func:`cimloc.threads.threads_for`'s measured choice
(fresh measurements each time, warm-up included in nothing but the kernel's compilation).
``ratio`` is ``best of the two fixed choices / measured choice``; the target is >= 0.9 (the
measured choice within 10 % of the better fixed one), in every load.
"""

from __future__ import annotations

import os
import time

import numba
import numpy as np

from benchmarks.harness import row
from benchmarks.load import CONDITIONS, load_average

CALLS = 200


def _times(fn, calls: int) -> np.ndarray:
    out = np.empty(calls)
    for i in range(calls):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def rows() -> list[dict]:
    from benchmarks.bench_cim import _setup
    from cimloc import threads

    arr, pts = _setup()
    arr.build_tables()

    def call():
        arr.log_likelihood(pts, path="lut")

    n_max = numba.config.NUMBA_NUM_THREADS
    call()
    out = []
    for cond, load in CONDITIONS.items():
        with load() as what:
            med = {}
            for n in (1, n_max):
                with threads.forced_threads(n):
                    call()
                    med[n] = float(np.median(_times(call, CALLS)))
            threads.reset_choices()
            t = _times(call, CALLS)  # the measured choice, exploration and probes included
            chosen = float(np.median(t))
            mean = float(t.mean())
            loadavg = load_average()
        best = min(med.values())
        r = row(
            f"threads_cim_lut_{cond}",
            chosen,
            f"best fixed thread count ({'1' if med[1] <= med[n_max] else n_max} of 1 / {n_max})",
            best,
            load=what,
            one_thread_s=med[1],
            all_threads_s=med[n_max],
            measured_choice_mean_s=mean,
            calls=CALLS,
            particles=pts.shape[0],
            pixels=pts.shape[1],
            load_average_1min=loadavg,
            cpus=os.cpu_count(),
            target="ratio >= 0.9 (measured choice within 10 % of the better fixed choice)",
        )
        out.append(r)
    return out
