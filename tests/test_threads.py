"""The thread-count rule of the compiled kernels (cimloc.threads)."""

import numba

from cimloc import threads


def _threads_inside(monkeypatch, load, work, threshold, busy_threshold=None):
    monkeypatch.setattr(threads.os, "getloadavg", lambda: (load, load, load))
    monkeypatch.setattr(threads.os, "cpu_count", lambda: 2)
    with threads.threads_for(work, threshold, busy_threshold):
        return numba.get_num_threads()


def test_small_work_runs_on_one_thread_and_the_count_is_restored(monkeypatch):
    before = numba.get_num_threads()
    assert _threads_inside(monkeypatch, 0.1, 10, 100) == 1
    assert numba.get_num_threads() == before


def test_large_work_keeps_all_threads(monkeypatch):
    assert _threads_inside(monkeypatch, 0.1, 1000, 100) == numba.get_num_threads()


def test_busy_machine_raises_the_threshold_to_the_busy_one(monkeypatch):
    all_threads = numba.get_num_threads()
    # idle: above the threshold -> all threads; busy (load >= cores + 1): below the busy threshold -> one;
    # the caller's own two threads (load 2 on 2 cores) do not count as busy
    assert _threads_inside(monkeypatch, 0.3, 1000, 100, 10_000) == all_threads
    assert _threads_inside(monkeypatch, 2.0, 1000, 100, 10_000) == all_threads
    assert _threads_inside(monkeypatch, 3.0, 1000, 100, 10_000) == 1
    assert _threads_inside(monkeypatch, 3.0, 20_000, 100, 10_000) == all_threads
    assert threads.machine_busy() is True


def test_no_load_average_counts_as_idle(monkeypatch):
    def boom():
        raise OSError("no load average")

    monkeypatch.setattr(threads.os, "getloadavg", boom)
    assert threads.machine_busy() is False
