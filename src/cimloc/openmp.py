"""How long numba's OpenMP workers spin after a parallel region before they sleep.

numba's threading layer here is OpenMP (GNU libgomp). After each parallel region its worker
threads busy-wait for the next one, by default for ``GOMP_SPINCOUNT`` = 300,000 iterations
(not timed here; milliseconds, judging by the thread rows below), before sleeping. On an
idle machine that spin is free; beside other work it takes a core from the caller's own
thread and from everything else, for milliseconds after every call. In ``make bench``'s
thread rows beside a spinning process (three runs, interleaved, load 2.4-5.8), 10,000
iterations instead made the one-thread calls 30-45 % faster (the workers left over from the
other way's calls no longer spin against them), the two-thread calls 1.8-2.7x faster, and the
measured thread choice 0.95-1.00x the better fixed choice where the default gave 0.78-1.04x.
A region that follows within the shorter spin still finds its workers awake.

:func:`limit_spinning` sets it when the user has chosen neither ``GOMP_SPINCOUNT`` nor
``OMP_WAIT_POLICY``; ``import cimloc`` calls it, before any kernel starts the workers
(libgomp reads its environment once, when it is loaded: a library that loaded it earlier
in the process keeps its own setting).
"""

from __future__ import annotations

import os

__all__ = ["SPINCOUNT", "limit_spinning"]

#: Spin iterations of an idle OpenMP worker before it sleeps (libgomp's default: 300,000).
SPINCOUNT = 10_000


def limit_spinning(environ=None) -> bool:
    """Set ``GOMP_SPINCOUNT`` to :data:`SPINCOUNT` unless the user set it or ``OMP_WAIT_POLICY``; whether it did."""
    env = os.environ if environ is None else environ
    if "GOMP_SPINCOUNT" in env or "OMP_WAIT_POLICY" in env:
        return False
    env["GOMP_SPINCOUNT"] = str(SPINCOUNT)
    return True
