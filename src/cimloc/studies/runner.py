"""Running a sweep on Dask distributed, resumably.

Every cell is one Dask task (``execute_cell``) with its own seed.  By default the sweep
runs on an in-process ``LocalCluster`` (one single-threaded worker process per core);
``scheduler="tcp://HOST:PORT"`` connects to an existing cluster instead.  Results come
back to this process as they finish (``distributed.as_completed``) and each is written at
once, atomically, into the results folder, so a crash, a killed worker or Ctrl-C loses
only the cells in flight.  A re-run lists the finished cell files and submits only the
rest: nothing is lost and nothing is duplicated, because a cell's file name is its id.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cimloc.progress import progress
from cimloc.studies.errors import StudyError, SweepIncomplete
from cimloc.studies.kinds import get_kind
from cimloc.studies.spec import Cell, Sweep
from cimloc.studies.store import ResultStore, cell_frame


@dataclass
class SweepRun:
    """What one call of :func:`run_sweep` did."""

    path: Path
    n_cells: int
    n_skipped: int
    n_run: int = 0
    failed: dict[str, str] = field(default_factory=dict)
    scheduler: str = ""

    @property
    def complete(self) -> bool:
        return self.n_skipped + self.n_run == self.n_cells


def execute_cell(cell: Cell) -> list[dict[str, Any]]:
    """Run one cell on a worker: look up its kind's cell function and call it."""
    rows = get_kind(cell.kind).cell(cell)
    if isinstance(rows, dict):
        rows = [rows]
    return [dict(r) for r in rows]


def _worker_env(threads: int) -> dict[str, str]:
    # One compute thread per worker process unless asked otherwise: the processes are the
    # parallelism, and numba/BLAS threads on top would oversubscribe the cores.
    t = str(threads)
    return {
        "NUMBA_NUM_THREADS": t,
        "OMP_NUM_THREADS": t,
        "OPENBLAS_NUM_THREADS": t,
        "MKL_NUM_THREADS": t,
        "CIMLOC_NO_PROGRESS": "1",
    }


def check_scheduler_address(scheduler: str) -> None:
    """Refuse an address that is not ``tcp://HOST:PORT`` (or another Dask protocol)."""
    if not str(scheduler).startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise StudyError(f"{scheduler!r} is not a scheduler address (expected tcp://HOST:PORT)", field="--scheduler")


def open_client(
    stack: ExitStack, *, scheduler: str | None = None, n_workers: int | None = None, threads_per_worker: int = 1
):
    """A Dask client: connected to ``scheduler`` or to a new in-process ``LocalCluster``."""
    from distributed import Client, LocalCluster

    if scheduler:
        check_scheduler_address(scheduler)
        try:
            return stack.enter_context(Client(scheduler, timeout="10s"))
        except (OSError, TimeoutError) as exc:
            raise StudyError(f"cannot connect to the scheduler at {scheduler} ({exc})", field="--scheduler") from None
    n = int(n_workers or os.cpu_count() or 1)
    if n < 1:
        raise StudyError(f"{n} workers requested, need at least 1", field="--workers")
    cluster = stack.enter_context(
        LocalCluster(
            n_workers=n,
            threads_per_worker=threads_per_worker,
            processes=True,
            dashboard_address=None,
            env=_worker_env(threads_per_worker),
        )
    )
    return stack.enter_context(Client(cluster))


def run_sweep(
    sweep: Sweep,
    out_dir: str | os.PathLike,
    *,
    client=None,
    scheduler: str | None = None,
    n_workers: int | None = None,
    retries: int = 1,
    on_cell_done: Callable[[Cell, SweepRun], None] | None = None,
    raise_on_failure: bool = True,
) -> SweepRun:
    """Run the cells of ``sweep`` that are not yet in ``out_dir``.

    Parameters
    ----------
    sweep : Sweep
        The specification; its kind must be registered.
    out_dir : path
        The results folder (created; a folder of another sweep is refused).
    client : distributed.Client, optional
        Use this client; otherwise connect to ``scheduler`` or start a ``LocalCluster``
        with ``n_workers`` single-threaded worker processes (default: one per core).
    retries : int
        How many times Dask retries a cell whose task raised.
    on_cell_done : callable, optional
        Called as ``on_cell_done(cell, run)`` after each cell's file is written.
    raise_on_failure : bool
        Raise :class:`SweepIncomplete` at the end if some cells failed (their message is
        kept in ``run.failed``); the finished cells are on disk either way.
    """
    from distributed import as_completed

    kind = get_kind(sweep.kind)  # fail early, before any cluster starts or file is written
    if scheduler and client is None:
        check_scheduler_address(scheduler)
    store = ResultStore(out_dir)
    cells = store.open(sweep)
    done = store.finished_ids()
    todo = [c for c in cells if c.id not in done]
    run = SweepRun(path=Path(out_dir), n_cells=len(cells), n_skipped=len(cells) - len(todo))
    if not todo:
        return run
    with ExitStack() as stack:
        if client is None:
            client = open_client(stack, scheduler=scheduler, n_workers=n_workers)
        run.scheduler = str(client.scheduler.address)
        by_key = {}
        futures = []
        for c in todo:
            fut = client.submit(execute_cell, c, key=f"cimloc-{kind.name}-{c.id}", pure=False, retries=retries)
            by_key[fut.key] = c
            futures.append(fut)
        bar = progress(total=len(todo), desc=f"sweep {kind.name}")
        try:
            for fut in as_completed(futures):
                c = by_key[fut.key]
                if fut.status != "finished":
                    try:
                        exc = fut.exception()
                    except Exception as e:  # noqa: BLE001 (cancelled / lost futures)
                        exc = e
                    run.failed[c.id] = f"{type(exc).__name__}: {exc}"
                    bar.update(1)
                    continue
                rows = fut.result()
                store.write_cell(cell_frame(sweep, c, rows), c.id)
                run.n_run += 1
                bar.update(1)
                fut.release()
                if on_cell_done is not None:
                    on_cell_done(c, run)
        finally:
            bar.close()
            for fut in futures:
                if not fut.done():
                    fut.cancel()
    if run.failed and raise_on_failure:
        first_id, first_msg = next(iter(run.failed.items()))
        raise SweepIncomplete(
            f"{len(run.failed)} of {len(todo)} cells failed (first, cell {first_id}: "
            f"{first_msg}); {run.n_run} finished cells are saved and a re-run "
            "retries the rest",
            path=out_dir,
        )
    return run
