"""The measured thread choice against both fixed choices, idle and under the benchmark's own load.

Workload: the CIM lookup-table log-likelihood of ``bench_cim`` (100 particles x 3072 pixels,
256 components, scene 03). Under each load of :mod:`benchmarks.load` three ways of calling
it are timed *interleaved*: one thread, all threads (both forced) and
:func:`cimloc.threads.threads_for`'s measured choice (fresh measurements at the start of
each load, its first trial included). They take turns call by call, in a seeded random
order per round of three calls, for :data:`ROUNDS` rounds, so that all three see the same
machine: on a shared machine the load drifts within seconds, and timing the three one
after the other compares different machines.

Under load the two fixed choices' times are bimodal (a call waits a scheduler tick or it
does not), so their medians say little about what a run costs: ``ratio`` is ``best of
the two fixed choices' mean / measured choice's mean`` (time per call over the whole run,
what a filter's frame rate sees); the target is >= 0.9 (the measured choice within 10 %
of the better fixed one) in every load. ``ratio_ci90`` is its 90 % interval with the
rounds resampled in runs of :data:`GROUP` (a block bootstrap, as the load drifts): on a
shared machine the same code path timed twice differs by several per cent. The medians
and their ratio are given beside it, and how many of its calls the measured choice ran
on all threads.
"""

from __future__ import annotations

import contextlib
import os
import time

import numba
import numpy as np

from benchmarks.harness import load_average, row
from benchmarks.load import CONDITIONS

#: Rounds (one call of each way) per load.  400 gave a 90 % interval of 0.79-0.97 beside a
#: spinner (session 7): a few preemptions of a few milliseconds, landing on one way's calls by
#: chance, moved the means by 10 %; 2000 (about 10 s per load) narrow it about twofold, and a
#: filter run makes thousands of such calls, so the fresh start's first trial is still in it.
ROUNDS = 2000
#: Consecutive rounds resampled together, and resamples, for the ratio's interval.
GROUP = 25
BOOTSTRAP = 2000


def rows() -> list[dict]:
    from benchmarks.bench_cim import _setup
    from cimloc import threads

    arr, pts = _setup()
    arr.build_tables()

    def call():
        arr.log_likelihood(pts, path="lut")

    n_max = numba.config.NUMBA_NUM_THREADS
    ways = {
        "one": lambda: threads.forced_threads(1),
        "all": lambda: threads.forced_threads(n_max),
        "measured": contextlib.nullcontext,
    }
    for ctx in ways.values():
        with ctx():
            call()
    out = []
    for cond, load in CONDITIONS.items():
        rng = np.random.default_rng(0)
        with load() as what:
            load_before = load_average()
            threads.reset_choices()
            times = {w: np.empty(ROUNDS) for w in ways}
            for i in range(ROUNDS):
                for w in rng.permutation(list(ways)):
                    with ways[w]():
                        t0 = time.perf_counter()
                        call()
                        times[w][i] = time.perf_counter() - t0
            load_after = load_average()
            choices = list(threads._choices.values())
        mean = {w: float(np.mean(t)) for w, t in times.items()}
        med = {w: float(np.median(t)) for w, t in times.items()}
        best_way = "one" if mean["one"] <= mean["all"] else "all"
        best = mean[best_way]
        best_med = min(med["one"], med["all"])
        # the ratio's spread: runs of GROUP rounds resampled with replacement, best fixed choice kept
        per_group = {w: t.reshape(-1, GROUP).sum(axis=1) for w, t in times.items()}
        pick = rng.integers(0, ROUNDS // GROUP, (BOOTSTRAP, ROUNDS // GROUP))
        boot = per_group[best_way][pick].sum(axis=1) / per_group["measured"][pick].sum(axis=1)
        r = row(
            f"threads_cim_lut_{cond}",
            mean["measured"],
            f"better fixed thread count, mean ({'1' if best_way == 'one' else n_max} of 1 / {n_max})",
            best,
            load=what,
            one_thread_s=mean["one"],
            all_threads_s=mean["all"],
            one_thread_median_s=med["one"],
            all_threads_median_s=med["all"],
            measured_choice_median_s=med["measured"],
            ratio_ci90=[float(q) for q in np.quantile(boot, [0.05, 0.95])],
            median_ratio=best_med / med["measured"],
            measured_choice_switches=sum(c.switches for c in choices),
            measured_choice_trials=sum(c.trials for c in choices),
            measured_choice_on_all_threads=sum(c.picks[n_max] for c in choices) / max(1, sum(c.calls for c in choices)),
            calls_each=ROUNDS,
            particles=pts.shape[0],
            pixels=pts.shape[1],
            load_average_1min=load_after,
            load_average_start=load_before,
            cpus=os.cpu_count(),
            target="ratio >= 0.9 (measured choice's mean within 10 % of the better fixed choice's)",
        )
        out.append(r)
    return out
