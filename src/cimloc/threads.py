"""Thread control for the compiled (numba) kernels: each call site measures both choices.

A numba parallel region returns only when every one of its threads has run its share.
On a machine with more runnable tasks than cores, a worker woken for the region waits in
the run queue until the scheduler gets to it, up to a scheduler tick (4 ms at 250 Hz) or
several, while the same work on the calling thread alone takes about a millisecond. Whether
that happens depends on what else runs (many short-lived processes trigger it; one
spinning process usually does not, since the woken worker preempts it), not on the load
average, so no load threshold can predict it.

:func:`threads_for` therefore decides by measurement: every call site keeps the recent
wall time per unit of work on one thread and on all threads, for each power-of-two size of
work, runs the faster, and now and then runs the other once to notice when the machine
changes (an idle machine becoming busy shows up at once in the chosen path's own times;
the other direction needs the probes). Work below ``min_parallel_work`` always runs on one
thread, where waking a second thread costs more than it saves. The kernels run under it
give the same numbers on any thread count (their reductions are over fixed chunks), so the
choice changes speed only.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections import deque

import numba

#: Samples of each choice before the measured choice starts.
MIN_SAMPLES = 3
#: Samples kept per choice (the median of these decides).
KEEP_SAMPLES = 5
#: Calls between probes of the other choice: starts here, doubles while probes lose.
FIRST_PROBE_INTERVAL = 16
MAX_PROBE_INTERVAL = 1024
#: A probe waits until the chosen path has run this many times the probe's expected cost,
#: so that probing a slow choice costs at most about 1/PROBE_COST_RATIO of the run time.
PROBE_COST_RATIO = 50.0


class ThreadChoice:
    """Recent timings of one call site at one size of work, and the choice they give."""

    __slots__ = ("times", "calls", "next_probe", "interval", "spent_s")

    def __init__(self) -> None:
        self.times: dict[int, deque] = {}
        self.calls = 0
        self.next_probe = FIRST_PROBE_INTERVAL
        self.interval = FIRST_PROBE_INTERVAL
        self.spent_s = 0.0

    def median(self, n: int) -> float:
        """Median seconds per unit of work of ``n`` threads over the kept samples."""
        t = sorted(self.times[n])
        return t[len(t) // 2]

    def best(self, n_max: int) -> int | None:
        """The faster of 1 and ``n_max`` threads so far, or None while either lacks samples."""
        if any(len(self.times.get(n, ())) < MIN_SAMPLES for n in (1, n_max)):
            return None
        return 1 if self.median(1) <= self.median(n_max) else n_max

    def pick(self, n_max: int, work: float) -> int:
        """Threads for the next call: the less sampled choice first, then the faster one, with probes."""
        self.calls += 1
        best = self.best(n_max)
        if best is None:
            return min((1, n_max), key=lambda n: len(self.times.get(n, ())))
        other = n_max if best == 1 else 1
        if self.calls >= self.next_probe and self.spent_s >= PROBE_COST_RATIO * self.median(other) * work:
            self.next_probe = self.calls + self.interval
            self.spent_s = 0.0
            return other
        return best

    def record(self, n: int, seconds: float, work: float, n_max: int) -> None:
        """Keep one timing.

        A probe that beats the chosen path's median restarts the measurement of its choice
        (its older samples are dropped, so the next calls sample it again) and brings the
        probes back to their first interval; a probe that loses doubles the interval.
        """
        per_work = seconds / max(work, 1.0)
        best = self.best(n_max)
        if best is not None:
            if n == best:
                self.spent_s += seconds
            elif per_work < self.median(best):
                self.times[n].clear()
                self.interval = FIRST_PROBE_INTERVAL
            else:
                self.interval = min(2 * self.interval, MAX_PROBE_INTERVAL)
        self.times.setdefault(n, deque(maxlen=KEEP_SAMPLES)).append(per_work)


_choices: dict[tuple, ThreadChoice] = {}
_lock = threading.Lock()
_forced: int | None = None


@contextlib.contextmanager
def forced_threads(n: int):
    """Make every :func:`threads_for` inside use ``n`` threads, unmeasured (benchmarks comparing the two)."""
    global _forced
    old, _forced = _forced, int(n)
    try:
        yield
    finally:
        _forced = old


def choice_for(site: tuple, work: float) -> ThreadChoice:
    """The :class:`ThreadChoice` of a call site at the power-of-two size class of ``work``."""
    key = (site, int(work).bit_length())
    with _lock:
        c = _choices.get(key)
        if c is None:
            c = _choices[key] = ThreadChoice()
        return c


def reset_choices() -> None:
    """Forget every measurement (tests, and benchmarks that change the machine's load)."""
    with _lock:
        _choices.clear()


class _Threads:
    """Context manager of :func:`threads_for`: sets the thread count, times the body, records it."""

    __slots__ = ("choice", "work", "n", "n_max", "old", "t0")

    def __init__(self, choice: ThreadChoice | None, work: float, n: int, n_max: int) -> None:
        self.choice, self.work, self.n, self.n_max = choice, work, n, n_max

    def __enter__(self) -> int:
        self.old = numba.get_num_threads()
        if self.n != self.old:
            numba.set_num_threads(self.n)
        self.t0 = time.perf_counter()
        return self.n

    def __exit__(self, exc_type, exc, tb) -> None:
        dt = time.perf_counter() - self.t0
        if self.n != self.old:
            numba.set_num_threads(self.old)
        if exc_type is None and self.choice is not None:
            self.choice.record(self.n, dt, self.work, self.n_max)


def threads_for(work: float, min_parallel_work: float, *, site: tuple | None = None) -> _Threads:
    """Run the enclosed numba parallel kernel on the thread count measured fastest for this call site.

    ``work`` is in the caller's unit (point-component pairs for the maps, lookups for the
    CIM table, points for transforms); below ``min_parallel_work`` the kernel runs on one
    thread without measurement. The context value is the thread count used. Wrap only the
    kernel call, so that the timing is the kernel's. ``site`` names the call site (default:
    the caller's code and line), for wrappers that call on behalf of several sites.
    """
    n_max = numba.get_num_threads()
    if _forced is not None:
        return _Threads(None, work, min(_forced, numba.config.NUMBA_NUM_THREADS), n_max)
    if n_max <= 1 or work < min_parallel_work:
        return _Threads(None, work, 1, n_max)
    if site is None:
        f = sys._getframe(1)
        site = (f.f_code, f.f_lineno)
    choice = choice_for(site, work)
    return _Threads(choice, work, choice.pick(n_max, work), n_max)
