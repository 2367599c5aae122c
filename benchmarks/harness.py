"""Timing helpers for the benchmarks: medians of repeats, rows side by side with a baseline.

A benchmark module ``bench_NAME.py`` defines ``rows() -> list[dict]``; each row is made by
:func:`compare`, which times our implementation and the named baseline in the same run
and reports ``ratio = baseline_s / ours_s`` (so a ratio above 1 means we are faster).
Targets are stated in ``params["target"]`` and checked by eye in the results, never
asserted in the unit tests.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np


def median_time(fn: Callable[[], Any], repeats: int = 7, warmup: int = 1) -> float:
    """Median wall-clock seconds of ``fn()`` over ``repeats`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def row(name: str, ours_s: float, baseline: str, baseline_s: float | None, **params: Any) -> dict[str, Any]:
    """One results row; ``ratio`` is ``baseline_s / ours_s`` (None without a baseline)."""
    ratio = None if baseline_s is None or ours_s <= 0 else baseline_s / ours_s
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
    """Time ``ours`` and ``baseline`` in the same run and return a results row."""
    ours_s = median_time(ours, repeats=repeats, warmup=warmup)
    base_s = None
    if baseline is not None:
        base_s = median_time(baseline, repeats=baseline_repeats or repeats, warmup=warmup)
    return row(name, ours_s, baseline_name, base_s, repeats=repeats, **params)
