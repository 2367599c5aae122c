"""Thread control for the compiled (numba) kernels: each call site measures both choices.

A numba parallel region returns only when every one of its threads has run its share.
On a machine with more runnable tasks than cores, a worker woken for the region waits in
the run queue until the scheduler gets to it, up to a scheduler tick (4 ms at 250 Hz) or
several, while the same work on the calling thread alone takes about a millisecond. Whether
that happens depends on what else runs (many short-lived processes trigger it; one
spinning process sometimes does), not on the load average, so no load threshold can
predict it.

:func:`threads_for` therefore decides by measurement: every call site keeps, for each
power-of-two size of work, the recent wall times per unit of work of one thread and of all
threads, and runs the choice with the lower expected cost. Under load both choices' times
are bimodal (a call waits a tick or it does not), so a decision rests on the mean of many
samples (the cost a run pays, where a median jumps between the two modes), each sample
beyond :data:`OUTLIER_FACTOR` times its window's upper decile counted at that bound (a
preemption of the calling thread, which hits either choice), and a choice is left only for
one cheaper by :data:`HYSTERESIS`, so that noise does not flip it. The choice in use is
timed on every call; the other is re-checked by a *trial*: calls alternating between the
two, so that both are timed under the same load.

- A trial comes when the chosen path has run :data:`PROBE_COST_RATIO` times what the last
  trial cost (re-checking a slower choice costs about 2 % of the run time), or sooner, at
  :data:`SUSPECT_COST_RATIO`, once the chosen path's own last calls show it dearer than the
  other's estimate (the machine may have changed: an idle machine turning busy shows at once).
- It ends early when one sample of the other costs more than :data:`OUTLIER_FACTOR` times the
  chosen path's recent mean (a call that waited for the scheduler: beside a spinning process
  one two-thread call of a 1 ms kernel took 30 ms, and a fresh start's first trial cost
  two of them), when even the other's best two samples cost more than that mean (a slow
  choice that stays slow costs two calls) or, from :data:`MIN_SAMPLES`
  samples on, when the other's mean costs more than 1 / :data:`CLEAR_WIN` times it, or when
  even its slowest sample costs under :data:`CLEAR_WIN` of it (a switch), or, for calls of at
  least :data:`LARGE_CALL_S`, by the two means with the hysteresis; otherwise after
  :data:`TRIAL_SAMPLES`, with a switch if the other's mean is the lower by the hysteresis.

The first calls of a site are a trial (one thread is the choice in use until it ends).
Turning busy is left within a few calls; turning idle again is seen at the next trial,
which after a slow one waits for :data:`PROBE_COST_RATIO` times its cost.
Work below ``min_parallel_work`` always runs on one thread, where waking a second thread
costs more than it saves. How long the idle workers spin between calls is
:mod:`cimloc.openmp`'s. The kernels run under it give the same numbers on any thread
count (their reductions are over fixed chunks), so the choice changes speed only.
"""

from __future__ import annotations

import bisect
import contextlib
import sys
import threading
import time
from collections import deque

import numba

#: Samples kept per choice (seconds per unit of work); the estimates are over these.
WINDOW = 64
#: Samples of the other choice a full trial takes, alternating with the chosen path.
TRIAL_SAMPLES = 16
#: Samples of the other choice before a trial may end early in a switch (and of the chosen
#: path before its latest calls are compared with the other's estimate between trials).
MIN_SAMPLES = 4
#: The chosen path's latest samples, which stand for its cost now (in trials and between them).
RECENT = 16
#: A sample above this many times its window's upper decile counts as that bound in the mean
#: (a decile, not the median: a machine turning busy fills the window's top first).
OUTLIER_FACTOR = 8.0
#: A choice is left only for one whose estimate is lower by this fraction.
HYSTERESIS = 0.05
#: A trial ends early in a switch once even the other's slowest sample is below this fraction
#: of the chosen path's recent mean, and without one once the other's mean is above its inverse.
CLEAR_WIN = 0.5
#: A trial of calls at least this long (seconds, on the chosen path) ends after MIN_SAMPLES of
#: the other, by the means: a scheduler delay (a 4 ms tick at 250 Hz, 10 ms at 100 Hz) is a
#: small part of such a call, and the first frames of global localization (100-400 ms each,
#: a new size class every frame as the set shrinks) would otherwise spend 2 x TRIAL_SAMPLES
#: calls half on one thread.
LARGE_CALL_S = 0.04
#: Calls between trials: starts here after a switch, doubles while trials are lost outright.
FIRST_PROBE_INTERVAL = 16
MAX_PROBE_INTERVAL = 1024
#: A trial waits until the chosen path has run this many times the previous trial's cost
#: on the other choice, so that re-checking costs at most about 1/PROBE_COST_RATIO of the run...
PROBE_COST_RATIO = 50.0
#: ...or this many times, without waiting for the interval, once the chosen path's estimate
#: exceeds the other's by the hysteresis (the machine may have changed).
SUSPECT_COST_RATIO = 5.0


def robust_mean(samples) -> float:
    """Mean of ``samples``, each one above :data:`OUTLIER_FACTOR` x their upper decile counted at that bound."""
    s = sorted(samples)
    cap = OUTLIER_FACTOR * s[(9 * (len(s) - 1)) // 10]
    i = bisect.bisect_right(s, cap)
    return (sum(s[:i]) + cap * (len(s) - i)) / len(s)


class ThreadChoice:
    """Recent timings of one call site at one size of work, and the choice they give.

    ``current`` is the thread count in use (1 until the first trial ends), ``other`` the
    alternative; ``trial_left > 0`` while a trial runs. ``chosen_s`` is the time on the
    chosen path since the last trial, ``trial_s`` the time that trial spent on the other,
    ``other_cost`` the other's estimate after it;
    ``switches``, ``trials`` and ``picks`` (calls per thread count) count what it did.
    """

    __slots__ = ("times", "current", "other", "trial_left", "other_turn", "calls", "next_probe", "interval")
    __slots__ += ("chosen_s", "trial_s", "other_cost", "switches", "trials", "picks")

    def __init__(self, n_max: int) -> None:
        self.times: dict[int, deque] = {1: deque(maxlen=WINDOW), n_max: deque(maxlen=WINDOW)}
        self.current, self.other = 1, n_max
        self.calls = 0
        self.interval = FIRST_PROBE_INTERVAL
        self.next_probe = 0
        self.chosen_s = 0.0
        self.trial_s = 0.0
        self.other_cost = float("inf")
        self.switches = 0
        self.trials = 0
        self.picks = {1: 0, n_max: 0}
        self.trial_left = 0
        self.other_turn = False
        self._start_trial()

    def estimate(self, n: int, last: int = WINDOW) -> float:
        """Expected seconds per unit of work of ``n`` threads: :func:`robust_mean` of its last ``last`` (or inf)."""
        t = self.times[n]
        if not t:
            return float("inf")
        return robust_mean(list(t)[-last:] if last < len(t) else t)

    def _trial_due(self) -> bool:
        spent = self.chosen_s / self.trial_s if self.trial_s > 0 else float("inf")
        if spent >= PROBE_COST_RATIO and self.calls >= self.next_probe:
            return True
        if spent < SUSPECT_COST_RATIO or self.calls % MIN_SAMPLES or len(self.times[self.current]) < MIN_SAMPLES:
            return False  # the chosen path's cost is looked at every MIN_SAMPLES calls
        return self.estimate(self.current, RECENT) > (1.0 + HYSTERESIS) * self.other_cost

    def _start_trial(self) -> None:
        self.times[self.other].clear()
        self.trial_left = TRIAL_SAMPLES
        self.other_turn = True
        self.trial_s = 0.0
        self.trials += 1

    def _end_trial(self, switch: bool, outright: bool = False) -> None:
        self.trial_left = 0
        self.chosen_s = 0.0
        if switch:
            self.current, self.other = self.other, self.current
            self.interval = FIRST_PROBE_INTERVAL
            self.switches += 1
        elif outright:
            self.interval = min(2 * self.interval, MAX_PROBE_INTERVAL)
        self.next_probe = self.calls + self.interval
        self.other_cost = self.estimate(self.other)  # its window changes in trials only

    def pick(self) -> int:
        """Threads for the next call: the chosen path, or in a trial the two in turn."""
        self.calls += 1
        if not self.trial_left and self._trial_due():
            self._start_trial()
        n = self.other if self.trial_left and self.other_turn else self.current
        self.picks[n] += 1
        return n

    def record(self, n: int, seconds: float, work: float) -> None:
        """Keep one timing of ``n`` threads and update the choice (see the module's description)."""
        if n not in self.times:
            return
        self.times[n].append(seconds / max(work, 1.0))
        if not self.trial_left:
            self.chosen_s += seconds
            return
        self.other_turn = n != self.other
        if n == self.other:
            self.trial_s += seconds
            self.trial_left -= 1
        # the two over the same stretch of time: the other's trial against the chosen path's latest calls
        theirs = self.times[self.other]
        ours = self.estimate(self.current, RECENT)
        if theirs and min(theirs) > OUTLIER_FACTOR * ours:
            self._end_trial(switch=False, outright=True)  # one call of the other cost a scheduler wait
        elif len(theirs) >= 2 and min(theirs) > ours:
            self._end_trial(switch=False, outright=True)  # even the other's best sample costs more
        elif len(theirs) >= MIN_SAMPLES and CLEAR_WIN * robust_mean(theirs) > ours:
            self._end_trial(switch=False)  # the other's mean costs twice as much
        elif len(theirs) >= MIN_SAMPLES and max(theirs) < CLEAR_WIN * ours:
            self._end_trial(switch=True)  # even the other's worst sample costs far less
        elif len(theirs) >= MIN_SAMPLES and ours * work >= LARGE_CALL_S:
            # calls this long dwarf a scheduler delay: a few samples of each give the means
            self._end_trial(switch=robust_mean(theirs) < (1.0 - HYSTERESIS) * ours)
        elif not self.trial_left:
            self._end_trial(switch=robust_mean(theirs) < (1.0 - HYSTERESIS) * self.estimate(self.current))


#: The timer of the measurements (tests replace it with a fake one).
clock = time.perf_counter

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


def choice_for(site: tuple, work: float, n_max: int) -> ThreadChoice:
    """The :class:`ThreadChoice` of a call site at the power-of-two size class of ``work``, for ``n_max`` threads."""
    key = (site, int(work).bit_length(), n_max)
    with _lock:
        c = _choices.get(key)
        if c is None:
            c = _choices[key] = ThreadChoice(n_max)
        return c


def pick_counts() -> dict[int, int]:
    """Calls so far per thread count, summed over every call site (benchmarks: which way timed runs went)."""
    out: dict[int, int] = {}
    with _lock:
        for c in _choices.values():
            for n, k in c.picks.items():
                out[n] = out.get(n, 0) + k
    return out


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
        self.t0 = clock()
        return self.n

    def __exit__(self, exc_type, exc, tb) -> None:
        dt = clock() - self.t0
        if self.n != self.old:
            numba.set_num_threads(self.old)
        if exc_type is None and self.choice is not None:
            self.choice.record(self.n, dt, self.work)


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
    choice = choice_for(site, work, n_max)
    return _Threads(choice, work, choice.pick(), n_max)
