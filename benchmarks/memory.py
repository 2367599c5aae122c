"""This machine's memory speed, measured by simple numba kernels, for the lookup's physical limit.

- :func:`stream_GBps`: read bandwidth, summing an array as 32-bit integers (an integer sum
  vectorizes; a float one waits on each addition);
- :func:`chase_ns`: load-to-use latency of a random pointer chase through a table (each load
  waits for the previous one);
- :func:`gather_ns`: seconds per independent gather of one byte at given offsets of a table
  (the loads overlap as far as the core's outstanding misses allow) -- with the lookup's
  own offsets this is the cost of the table reads alone, without the quantization.

Each timed run is kept well under a scheduler time slice (a few ms at most) and the best of
51 runs is taken, so that on a shared machine a run is rarely cut by another task.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

from benchmarks.harness import timings


@njit(cache=True, parallel=True)
def _stream(a, n_chunks):  # pragma: no cover - compiled
    part = np.zeros(n_chunks, dtype=np.int64)
    m = a.shape[0]
    for c in prange(n_chunks):
        s = np.int64(0)
        for i in range(c * m // n_chunks, (c + 1) * m // n_chunks):
            s += a[i]
        part[c] = s
    return part.sum()


@njit(cache=True)
def _chase(nxt, steps):  # pragma: no cover - compiled
    j = 0
    for _ in range(steps):
        j = nxt[j]
    return j


@njit(cache=True, parallel=True)
def _gather(table, idx, n_chunks):  # pragma: no cover - compiled
    part = np.zeros(n_chunks, dtype=np.int64)
    m = idx.shape[0]
    for c in prange(n_chunks):
        s = 0
        for i in range(c * m // n_chunks, (c + 1) * m // n_chunks):
            s += table[idx[i]]
        part[c] = s
    return part.sum()


def _best(fn, repeats: int = 51) -> float:
    return float(timings(fn, repeats)[0].min())


def stream_GBps(n_bytes: int, threads: int = 1) -> float:
    """Read bandwidth (GB/s) of an integer sum over ``n_bytes`` on ``threads`` threads (best of 51)."""
    a = np.ones(max(1, n_bytes // 4), dtype=np.uint32)
    old = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        return a.nbytes / _best(lambda: _stream(a, 4 * threads)) / 1e9
    finally:
        numba.set_num_threads(old)


def chase_ns(n_bytes: int, steps: int = 1 << 13, seed: int = 0) -> float:
    """Nanoseconds per dependent load of a random cyclic chase over ``n_bytes`` of int64 (best of 51)."""
    n = max(2, n_bytes // 8)
    perm = np.random.default_rng(seed).permutation(n)
    nxt = np.empty(n, dtype=np.int64)
    nxt[perm] = np.roll(perm, -1)  # one cycle through every slot
    return _best(lambda: _chase(nxt, steps)) / steps * 1e9


def gather_ns(table: np.ndarray, idx: np.ndarray, threads: int = 1) -> float:
    """Nanoseconds per independent one-byte gather ``table[idx]`` on ``threads`` threads (best of 51)."""
    old = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        return _best(lambda: _gather(table, idx, 4 * threads)) / idx.size * 1e9
    finally:
        numba.set_num_threads(old)
