"""The measured thread choice of the compiled kernels (cimloc.threads)."""

import numba
import numpy as np
import pytest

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


class _Clock:
    """A fake perf_counter that the kernel body advances, so the timings are exact."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


@pytest.fixture
def clock(monkeypatch):
    c = _Clock()
    monkeypatch.setattr(threads.time, "perf_counter", c)
    return c


def _run(clock, work, slow_threads, n_calls, slow_s=4e-3, fast_s=1e-3, min_work=10):
    """Call threads_for n_calls times from one site; the body takes slow_s on slow_threads, fast_s otherwise."""
    used = []
    for _ in range(n_calls):
        with threads.threads_for(work, min_work) as n:
            assert numba.get_num_threads() == n
            clock.t += slow_s if n == slow_threads else fast_s
        used.append(n)
    return used


needs_two = pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs a machine with 2+ cores")


def test_small_work_runs_on_one_thread_unmeasured_and_the_count_is_restored():
    before = numba.get_num_threads()
    with threads.threads_for(5, 10) as n:
        assert n == 1 and numba.get_num_threads() == 1
    assert numba.get_num_threads() == before
    assert threads._choices == {}


@needs_two
def test_the_faster_choice_wins_after_both_are_sampled(clock):
    n_max = numba.get_num_threads()
    used = _run(clock, 1000, slow_threads=n_max, n_calls=40)
    # exploration: MIN_SAMPLES of each, alternating; afterwards one thread except for rare probes
    assert used[: 2 * threads.MIN_SAMPLES].count(1) == threads.MIN_SAMPLES
    tail = used[2 * threads.MIN_SAMPLES :]
    assert tail.count(1) >= len(tail) - 2
    threads.reset_choices()
    used = _run(clock, 1000, slow_threads=1, n_calls=40)
    tail = used[2 * threads.MIN_SAMPLES :]
    assert tail.count(n_max) >= len(tail) - 2


@needs_two
def test_a_change_of_machine_is_followed(clock):
    n_max = numba.get_num_threads()
    _run(clock, 1000, slow_threads=n_max, n_calls=30)  # a busy machine: one thread is faster
    # the machine turns idle (all threads now faster): probes notice it and the choice follows
    used = _run(clock, 1000, slow_threads=1, n_calls=200, slow_s=2e-3, fast_s=2e-4)
    assert used[-20:].count(n_max) >= 19


def test_probes_are_rare_when_they_keep_losing():
    c = threads.ThreadChoice()
    for _ in range(threads.MIN_SAMPLES):
        c.record(1, 1e-3, 1.0, 2)
        c.record(2, 20e-3, 1.0, 2)  # the slow mode: two threads wait a scheduler tick or more
    picks = []
    for _ in range(5000):
        n = c.pick(2, 1.0)
        c.record(n, 1e-3 if n == 1 else 20e-3, 1.0, 2)
        picks.append(n)
    probes = picks.count(2)
    # each probe waits for PROBE_COST_RATIO times its cost on the fast path: <= ~1/50 of the time
    assert 0 < probes <= 5000 * 1e-3 / (threads.PROBE_COST_RATIO * 20e-3) + 1
    assert c.interval == threads.MAX_PROBE_INTERVAL or probes < 10


def test_size_classes_and_sites_are_measured_apart():
    a = threads.choice_for(("site", 1), 1000)
    assert threads.choice_for(("site", 1), 1023) is a  # same power-of-two class
    assert threads.choice_for(("site", 1), 4096) is not a
    assert threads.choice_for(("other", 1), 1000) is not a


def test_an_exception_in_the_body_restores_the_count_and_records_nothing():
    before = numba.get_num_threads()
    with pytest.raises(RuntimeError), threads.threads_for(1000, 10, site=("s", 0)):
        raise RuntimeError("kernel failed")
    assert numba.get_num_threads() == before
    assert all(len(v) == 0 for c in threads._choices.values() for v in c.times.values())


@needs_two
def test_fits_and_kernels_give_the_same_numbers_on_any_thread_count():
    """Seeds in, same numbers out, whatever thread count the measured choice takes."""
    from cimloc.geometry import transform_points
    from cimloc.maps import GMM, HMGM

    rng = np.random.default_rng(0)
    X = rng.normal(size=(40_000, 3)) * [2.0, 1.0, 0.5]
    T = np.tile(np.eye(4), (50, 1, 1))
    T[:, :3, 3] = rng.normal(size=(50, 3))
    P = rng.normal(size=(400, 3))
    out = {}
    for n in (1, numba.get_num_threads()):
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
