"""Thread control for the compiled (numba) kernels.

Waking the other threads of a numba parallel region costs more than small inputs take,
most of all on a busy 2-core machine (joining waits up to a scheduler tick, ~4 ms), so
each caller runs small work on one thread and large work on all of them.  A caller may
give a second, higher threshold that applies while the machine is busy: medium work then
stays on one thread, since the other cores are taken anyway.  "Busy" means a one-minute
load average at least one above the core count, since the caller's own threads alone can
bring it up to the core count.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import numba


def machine_busy() -> bool:
    """Whether the one-minute load average is at least one above the number of cores."""
    try:
        return os.getloadavg()[0] >= (os.cpu_count() or 1) + 1
    except OSError:  # no load average on this platform
        return False


@contextlib.contextmanager
def threads_for(work: float, threshold: float, busy_threshold: float | None = None) -> Iterator[None]:
    """Run the enclosed numba parallel kernels on one thread when ``work < threshold``.

    ``work`` and the thresholds are in the caller's unit of work (point-component pairs
    for the maps, lookups for the CIM table).  At or above the threshold all threads are
    used; with ``busy_threshold`` given, a busy machine (:func:`machine_busy`) uses
    ``busy_threshold`` instead.
    """
    if busy_threshold is not None and work < busy_threshold and machine_busy():
        threshold = busy_threshold
    if work >= threshold:
        yield
        return
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(old)
