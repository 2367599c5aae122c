"""Timing helpers for the benchmarks: medians of repeats, rows side by side with a baseline.

A benchmark module ``bench_NAME.py`` defines ``rows() -> list[dict]``; each row is made by
:func:`compare` (which times our implementation and the named baseline in the same run)
or by :func:`row` (times measured by the module itself), and reports
``ratio = baseline_s / ours_s`` (so a ratio above 1 means we are faster).

Every row carries, in ``params``:

- ``target``: what the row should reach, stated by the module (checked by eye in the
  results, never asserted in the unit tests; :func:`missing` lists rows without one);
- ``load_average_1min``: the one-minute load average when the row was made, and, for
  :func:`compare`, ``load_average_start`` before its timings: on a shared machine the
  medians move with the load;
- for :func:`compare`: ``ours_min_s`` (the fastest repeat, which moves much less with the
  load than the median) and ``ours_cpu_s`` (CPU seconds per call, all threads).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def load_average() -> float:
    """The one-minute load average (NaN where the system has none)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def timings(fn: Callable[[], Any], repeats: int = 7, warmup: int = 1) -> tuple[np.ndarray, float]:
    """Wall-clock seconds of ``repeats`` calls of ``fn()`` after ``warmup`` calls, and CPU seconds per call."""
    for _ in range(warmup):
        fn()
    times = np.empty(repeats)
    c0 = time.process_time()
    for i in range(repeats):
        t0 = time.perf_counter()
        fn()
        times[i] = time.perf_counter() - t0
    return times, (time.process_time() - c0) / max(repeats, 1)


def median_time(fn: Callable[[], Any], repeats: int = 7, warmup: int = 1) -> float:
    """Median wall-clock seconds of ``fn()`` over ``repeats`` calls after ``warmup`` calls."""
    return float(np.median(timings(fn, repeats, warmup)[0]))


def row(name: str, ours_s: float, baseline: str, baseline_s: float | None, **params: Any) -> dict[str, Any]:
    """One results row; ``ratio`` is ``baseline_s / ours_s`` (None without a baseline).

    ``params`` should hold ``target``; the load average is added unless given.
    """
    ratio = None if baseline_s is None or ours_s <= 0 else baseline_s / ours_s
    params.setdefault("load_average_1min", load_average())
    return {
        "name": name,
        "ours_s": ours_s,
        "baseline": baseline,
        "baseline_s": baseline_s,
        "ratio": ratio,
        "params": params,
    }


def compare(
    name: str,
    ours: Callable[[], Any],
    baseline_name: str,
    baseline: Callable[[], Any] | None,
    repeats: int = 7,
    baseline_repeats: int | None = None,
    warmup: int = 1,
    **params: Any,
) -> dict[str, Any]:
    """Time ``ours`` and ``baseline`` in the same run and return a results row (median of the repeats)."""
    start = load_average()
    t, cpu = timings(ours, repeats=repeats, warmup=warmup)
    base_s = None
    if baseline is not None:
        base_s = median_time(baseline, repeats=baseline_repeats or repeats, warmup=warmup)
    extra = {"ours_min_s": float(t.min()), "ours_cpu_s": cpu, "load_average_start": start}
    return row(name, float(np.median(t)), baseline_name, base_s, repeats=repeats, **{**extra, **params})


def missing(r: dict[str, Any]) -> list[str]:
    """What a results row lacks of a baseline time, a ratio, a load average and a target."""
    out = [k for k in ("baseline_s", "ratio") if r.get(k) is None]
    return out + [k for k in ("load_average_1min", "target") if r["params"].get(k) is None]
