"""The measured thread choice of the compiled kernels (cimloc.threads).

The decision logic is tested on :class:`cimloc.threads.ThreadChoice` with seeded per-call
costs (a model of the machine: one thread steady, all threads fast or a scheduler tick
late), against the totals of the two fixed choices over the same calls. The checks that
need numba to have two threads run in a child process with ``NUMBA_NUM_THREADS=2``, which
works on a one-core machine too, so none is skipped.
"""

import contextlib
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

import cimloc
from cimloc import threads


@pytest.fixture(autouse=True)
def _fresh_choices():
    """Fresh measurements and the full thread count, whatever an earlier test left on this thread."""
    before = numba.get_num_threads()
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    threads.reset_choices()
    yield
    threads.reset_choices()
    numba.set_num_threads(before)


# -- the decision, on a model of the machine ----------------------------------------------


def _costs(kind: str, calls: int, rng: np.random.Generator) -> np.ndarray:
    """Seconds per call ``(calls, 2)``: column 0 one thread, column 1 two threads.

    ``tickP``: two threads take 0.9 ms, or a 4 ms scheduler tick more with probability P,
    against one thread's 1.45 ms; ``churn`` / ``shared``: two threads wait for the
    scheduler on every call. 2 % of calls are preempted (4-20 ms more), the same call for
    both choices, as a preemption of the calling thread would be.
    """
    u = rng.random(calls)
    if kind.startswith("tick"):
        ms = np.stack([np.full(calls, 1.45), 0.9 + 4.0 * (u < float(kind[4:]))], axis=1)
    elif kind == "churn":
        ms = np.stack([2.0 + 4.0 * (u < 0.2), rng.uniform(5.0, 11.0, calls)], axis=1)
    elif kind == "shared":
        ms = np.stack([1.5 + 4.0 * (u < 0.3), rng.uniform(15.0, 35.0, calls)], axis=1)
    else:
        raise KeyError(kind)
    ms *= rng.uniform(0.95, 1.05, ms.shape)
    ms += np.where(rng.random(calls) < 0.02, rng.uniform(4.0, 20.0, calls), 0.0)[:, None]
    return ms * 1e-3


def _drive(costs: np.ndarray) -> tuple[float, list[int], threads.ThreadChoice]:
    """Run a fresh ThreadChoice (two threads at most) over the per-call ``costs``: its total and its picks."""
    c = threads.ThreadChoice(2)
    total, used = 0.0, []
    for row in costs:
        n = c.pick()
        total += row[n - 1]
        c.record(n, row[n - 1], 1.0)
        used.append(n)
    return total, used, c


@pytest.mark.parametrize("kind", ["tick0.01", "tick0.05", "tick0.15", "tick0.3", "tick0.5", "churn", "shared"])
def test_the_choice_costs_within_10_percent_of_the_better_fixed_choice(kind):
    """Item 1's bound, on the bimodal costs a loaded machine gives (both choices timed on the same calls)."""
    for seed in range(4):
        costs = _costs(kind, 2000, np.random.default_rng(seed))
        total, _, _ = _drive(costs)
        best = costs.sum(axis=0).min()
        assert total <= best / 0.9, (kind, seed, total / best)


def test_a_change_of_machine_is_followed_both_ways():
    """Idle (two threads faster) for 3000 calls and busy (two threads 15-35 ms) for 500, in turn (trials aside).

    Turning busy shows in the chosen path's own calls and is left within the phase's first
    100 calls; turning idle again shows only in trials, which after a slow one wait for
    PROBE_COST_RATIO times its cost (about 1800 calls here), so the idle phases are
    checked over their last 1000 calls.
    """
    rng = np.random.default_rng(0)
    phases = [(2, 3000, "tick0.01"), (1, 500, "shared")] * 3
    costs = np.concatenate([_costs(kind, calls, rng) for _, calls, kind in phases])
    total, used, _ = _drive(costs)
    assert total <= costs.sum(axis=0).min() / 0.9
    end = 0
    for faster, calls, _ in phases:
        end += calls
        tail = used[end - (1000 if faster == 2 else 400) : end]
        assert tail.count(faster) >= 0.9 * len(tail), (end, faster)


def test_equal_choices_under_noise_do_not_flip():
    """Two choices of the same bimodal cost: the hysteresis and the long window keep the choice for long."""
    for seed in range(3):
        rng = np.random.default_rng(seed)
        ms = 1.0 + 4.0 * (rng.random((4000, 2)) < 0.2)
        _, _, c = _drive(ms * 1e-3)
        assert c.switches <= 25, seed  # one per 160 calls at most; a median of 5 samples flips every few calls


def test_rechecking_a_slow_choice_costs_about_two_percent():
    """The slow mode (two threads 20x one thread): trials stop at the other's first call and wait for their budget."""
    ms = np.tile([1.0, 20.0], (20_000, 1))
    total, used, c = _drive(ms * 1e-3)
    on_other = used.count(2) * 20.0
    assert on_other <= total * 1e3 / threads.PROBE_COST_RATIO + 2 * 20.0 * 2
    assert c.current == 1 and used.count(2) == c.trials  # one call of the other per trial
    assert c.trials <= total / (threads.PROBE_COST_RATIO * 20e-3) + 2
    assert c.picks == {1: used.count(1), 2: used.count(2)}


def test_robust_mean_counts_outliers_at_the_bound():
    # 1..10 and 1000: the upper decile of the 11 is the 10th smallest, 10; bound 8 x 10 = 80
    samples = [1000.0, *range(10, 0, -1)]
    assert threads.robust_mean(samples) == pytest.approx((55 + threads.OUTLIER_FACTOR * 10) / 11)
    assert threads.robust_mean([1.0, 2.0, 3.0, 4.0]) == pytest.approx(2.5)  # nothing above the bound
    assert threads.robust_mean([5.0]) == 5.0


def test_small_work_runs_on_one_thread_unmeasured_and_the_count_is_restored():
    before = numba.get_num_threads()
    with threads.threads_for(5, 10) as n:
        assert n == 1 and numba.get_num_threads() == 1
    assert numba.get_num_threads() == before
    assert threads._choices == {}


def test_size_classes_sites_and_thread_counts_are_measured_apart():
    a = threads.choice_for(("site", 1), 1000, 2)
    assert threads.choice_for(("site", 1), 1023, 2) is a  # same power-of-two class
    assert threads.choice_for(("site", 1), 4096, 2) is not a
    assert threads.choice_for(("other", 1), 1000, 2) is not a
    assert threads.choice_for(("site", 1), 1000, 4) is not a


def test_pick_counts_sum_the_calls_of_every_site_per_thread_count():
    a = threads.choice_for(("site", 1), 1000, 2)
    b = threads.choice_for(("other", 1), 1000, 2)
    for choice, picks in ((a, (1, 2, 2)), (b, (1,))):
        for n in picks:
            choice.picks[n] += 1
    assert threads.pick_counts() == {1: 2, 2: 2}
    threads.reset_choices()
    assert threads.pick_counts() == {}


# -- threads_for itself, with two numba threads (in a child process) -----------------------


@contextlib.contextmanager
def _fake_clock():
    """Replace the timer of the measurements by one the kernel body advances (exact timings)."""
    t = [0.0]
    old, threads.clock = threads.clock, lambda: t[0]
    try:
        yield t
    finally:
        threads.clock = old


def _calls(t, work, slow_threads, n_calls, slow_s=4e-3, fast_s=1e-3, min_work=10):
    """threads_for n_calls times from one site; the body takes slow_s on slow_threads, fast_s otherwise."""
    used = []
    for _ in range(n_calls):
        with threads.threads_for(work, min_work) as n:
            assert numba.get_num_threads() == n
            t[0] += slow_s if n == slow_threads else fast_s
        used.append(n)
    return used


def check_the_faster_choice_wins_after_both_are_timed():
    assert numba.get_num_threads() == 2
    with _fake_clock() as t:
        used = _calls(t, 1000, slow_threads=2, n_calls=60)
        # the first trial: two threads first, alternating; two slow samples end it
        assert used[:3] == [2, 1, 2]
        assert used[3:].count(1) >= len(used[3:]) - 2
        threads.reset_choices()
        used = _calls(t, 1000, slow_threads=1, n_calls=60)
        tail = used[2 * threads.TRIAL_SAMPLES :]
        assert tail.count(2) >= len(tail) - 2


def check_a_machine_turning_busy_is_left_within_a_few_calls():
    with _fake_clock() as t:
        _calls(t, 1000, slow_threads=1, n_calls=200, slow_s=1.4e-3, fast_s=0.8e-3)  # idle: two threads
        used = _calls(t, 1000, slow_threads=2, n_calls=100, slow_s=25e-3, fast_s=1.5e-3)  # busy
        first_one = used.index(1)
        assert first_one <= 6 and used[first_one + 12 :].count(1) >= len(used[first_one + 12 :]) - 2


def check_an_exception_in_the_body_restores_the_count_and_records_nothing():
    before = numba.get_num_threads()
    with pytest.raises(RuntimeError), threads.threads_for(1000, 10, site=("s", 0)):
        raise RuntimeError("kernel failed")
    assert numba.get_num_threads() == before
    (c,) = threads._choices.values()
    assert all(len(v) == 0 for v in c.times.values())


def check_fits_and_kernels_give_the_same_numbers_on_any_thread_count():
    """Seeds in, same numbers out, whatever thread count the measured choice takes."""
    from cimloc.geometry import transform_points
    from cimloc.maps import GMM, HMGM

    rng = np.random.default_rng(0)
    X = rng.normal(size=(40_000, 3)) * [2.0, 1.0, 0.5]
    T = np.tile(np.eye(4), (50, 1, 1))
    T[:, :3, 3] = rng.normal(size=(50, 3))
    P = rng.normal(size=(400, 3))
    out = {}
    for n in (1, 2):
        with threads.forced_threads(n):
            hm = HMGM(32, 0.1, 0.3, max_iter=4, random_state=0).fit(X)
            gm = GMM(32, max_iter=4, random_state=0).fit(X)
            out[n] = (
                hm.means_,
                hm.weights_,
                gm.means_,
                gm.covariances_,
                hm.score_samples(X),
                gm.score_samples(X),
                transform_points(T, P),
            )
    for a, b in zip(*out.values()):
        np.testing.assert_array_equal(a, b)


def _with_two_threads(check: str) -> None:
    """Run ``check`` of this module in a child process whose numba has two threads."""
    here = Path(__file__).resolve().parent
    src = str(Path(cimloc.__file__).resolve().parents[1])
    env = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (src, env.get("PYTHONPATH")) if p)
    code = (
        f"import sys; sys.path.insert(0, {str(here)!r}); import numba, test_threads as t; "
        f"numba.set_num_threads(2); t.threads.reset_choices(); t.{check}()"
    )
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize(
    "check",
    [
        "check_the_faster_choice_wins_after_both_are_timed",
        "check_a_machine_turning_busy_is_left_within_a_few_calls",
        "check_an_exception_in_the_body_restores_the_count_and_records_nothing",
        "check_fits_and_kernels_give_the_same_numbers_on_any_thread_count",
    ],
)
def test_with_two_numba_threads(check):
    _with_two_threads(check)


def test_a_fresh_start_beside_a_spinner_pays_one_slow_call():
    """Two threads 30x one thread (a worker waiting for a spinning process's core): the first
    trial ends at the other's first call, so 400 calls from a fresh start stay within 10 %."""
    ms = np.tile([1.0, 30.0], (400, 1)) * np.random.default_rng(3).uniform(0.97, 1.03, (400, 2))
    total, used, c = _drive(ms * 1e-3)
    assert used[:3] == [2, 1, 1] and used.count(2) == 1 and c.current == 1
    assert total <= ms.sum(axis=0).min() * 1e-3 / 0.9


def test_long_calls_end_the_first_trial_after_a_few_samples():
    """Global mode's first frames: 200 ms on one thread, 110 ms (or a 4 ms tick more) on two."""
    rng = np.random.default_rng(0)
    ms = np.stack([np.full(40, 200.0), 110.0 + 4.0 * (rng.random(40) < 0.3)], axis=1) * rng.uniform(0.97, 1.03, (40, 2))
    total, used, c = _drive(ms * 1e-3)
    m = threads.MIN_SAMPLES
    assert used[: 2 * m - 1] == [2, 1] * (m - 1) + [2]  # the first trial: the other's turn first, in turn
    assert used[2 * m - 1 :].count(1) == 0 and c.current == 2  # then two threads on every call
    assert total <= ms.sum(axis=0).min() * 1e-3 / 0.9
    # the same long calls where two threads are the slower (a shared core): one thread kept
    _, used, c = _drive(ms[:, ::-1] * 1e-3)
    assert c.current == 1 and used[2 * threads.MIN_SAMPLES :].count(2) == 0
