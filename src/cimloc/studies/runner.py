"""Running a sweep on Dask distributed, resumably.

Every cell is one Dask task (``execute_cell``) with its own seed.  By default the sweep
runs on an in-process ``LocalCluster`` (one single-threaded worker process per core);
``scheduler="tcp://HOST:PORT"`` (or a scheduler file, or ``DASK_SCHEDULER_ADDRESS``)
connects to an existing cluster instead, and ``cluster="slurm"`` submits SLURM jobs
through ``dask-jobqueue``.  Results come back to this process as they finish and each is
written at once, atomically, into the results folder, so a crash, a killed worker or
Ctrl-C loses only the cells in flight.  A re-run lists the finished cell files and submits
only the rest: nothing is lost and nothing is duplicated, because a cell's file name is
its id.

On a real cluster the workers need not share this machine's files or working directory:
the scenes' input files are read here and shipped to the workers
(:mod:`cimloc.studies.shipping`); each worker gets the compute environment (one numba
thread, no progress bars) and must run the same cimloc, NumPy, numba and Python as this
process (:func:`check_workers`).  A cluster left without workers for ``worker_timeout``
seconds ends the sweep with :class:`~cimloc.studies.errors.NoWorkers` (exit status 4);
failed cells end it with :class:`~cimloc.studies.errors.SweepIncomplete` (exit status 3).
"""

from __future__ import annotations

import functools
import logging
import os
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cimloc.progress import progress
from cimloc.studies.errors import NoWorkers, StudyError, SweepIncomplete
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


#: Seconds a sweep waits with no worker in its cluster before it gives up (``--worker-timeout``).
WORKER_TIMEOUT_S = 300.0


def execute_cell(
    cell: Cell, threads: int = 1, shipped: dict | None = None, expect: dict | None = None
) -> list[dict[str, Any]]:
    """Run one cell on a worker: check its versions against ``expect`` (the client's), set the compute
    environment, install shipped inputs, call its kind's function."""
    if expect is not None:
        mine = worker_versions()
        diff = [f"{k} {mine.get(k)!r} (the sweep runs {v!r})" for k, v in expect.items() if mine.get(k) != v]
        if diff:
            raise StudyError(f"this worker runs {', '.join(diff)}; install the same versions on every worker")
    import numba

    saved_env = {k: os.environ.get(k) for k in ("CIMLOC_NO_PROGRESS", "TQDM_DISABLE")}
    saved_threads = numba.get_num_threads()
    apply_worker_env(threads)
    try:
        if shipped:
            from cimloc.studies.shipping import install

            install(shipped)
        rows = get_kind(cell.kind).cell(cell)
    finally:
        # a cell run in the caller's own thread (no cluster) leaves its thread count and environment as they were
        numba.set_num_threads(saved_threads)
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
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
        "TQDM_DISABLE": "1",
    }


def apply_worker_env(threads: int) -> None:
    """On a worker (any worker, also one started by hand): no progress bars, ``threads`` numba threads here."""
    os.environ["CIMLOC_NO_PROGRESS"] = "1"
    os.environ["TQDM_DISABLE"] = "1"
    import numba

    numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))  # this thread's count


@functools.lru_cache(maxsize=1)
def worker_versions() -> dict[str, str]:
    """What must agree between the client and its workers for a cell to give the same numbers anywhere."""
    import platform

    import numba
    import numpy as np

    import cimloc
    from cimloc.studies.provenance import git_revision

    return {
        "cimloc": cimloc.__version__,
        "revision": git_revision(),
        "python": ".".join(platform.python_version_tuple()[:2]),
        "numpy": np.__version__,
        "numba": numba.__version__,
    }


def check_workers(client) -> int:
    """Refuse a cluster whose workers run another cimloc, revision, Python, NumPy or numba; returns the worker count."""
    mine = worker_versions()
    try:
        theirs = client.run(worker_versions)
    except Exception as exc:  # noqa: BLE001 (a worker without cimloc raises ModuleNotFoundError there)
        raise StudyError(f"a worker cannot run cimloc ({type(exc).__name__}: {exc})", field="--scheduler") from None
    for addr, v in sorted(theirs.items()):
        diff = [f"{k} {v.get(k)!r} (here {mine[k]!r})" for k in mine if v.get(k) != mine[k]]
        if diff:
            raise StudyError(
                f"worker {addr} runs {', '.join(diff)}; install the same versions on every worker",
                field="--scheduler",
            )
    return len(theirs)


def _check_worker_memory(client, sweep: Sweep, kind) -> None:
    """Refuse a sweep whose cells need more memory than a connected worker's ``memory_limit`` (before any file)."""
    from cimloc.resources import check_worker_memory, sweep_cell_bytes

    need = sweep_cell_bytes(sweep.settings, sweep.modes, kind.defaults)
    if need:
        check_worker_memory(need, client.scheduler_info(n_workers=-1).get("workers", {}), field="--scheduler")


def check_scheduler_address(scheduler: str) -> None:
    """Refuse an address that is not ``tcp://HOST:PORT`` (or another Dask protocol)."""
    if not str(scheduler).startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise StudyError(f"{scheduler!r} is not a scheduler address (expected tcp://HOST:PORT)", field="--scheduler")


def resolve_scheduler(scheduler: str | None = None, scheduler_file: str | os.PathLike | None = None) -> str | None:
    """The scheduler address from ``scheduler``, a Dask scheduler file, or ``$DASK_SCHEDULER_ADDRESS`` (None: local)."""
    import json

    if scheduler and scheduler_file:
        raise StudyError("give either --scheduler or --scheduler-file, not both", field="--scheduler-file")
    if scheduler_file:
        p = Path(scheduler_file)
        try:
            address = json.loads(p.read_text())["address"]
        except FileNotFoundError:
            raise StudyError("scheduler file not found", path=p, field="--scheduler-file") from None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise StudyError(
                f"not a Dask scheduler file ({type(exc).__name__}: {exc})", path=p, field="address"
            ) from None
        check_scheduler_address(address)
        return address
    scheduler = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    if scheduler:
        check_scheduler_address(scheduler)
    return scheduler


def open_client(
    stack: ExitStack,
    *,
    scheduler: str | None = None,
    n_workers: int | None = None,
    threads_per_worker: int = 1,
    dashboard: str | None = None,
    cluster=None,
):
    """A Dask client: connected to ``scheduler``, to ``cluster`` (a dask-jobqueue cluster) or a new LocalCluster.

    The LocalCluster serves no dashboard unless ``dashboard`` (an address such as ``:8787``)
    is given; Dask's own health endpoint listens on a free port of 127.0.0.1.
    """
    from distributed import Client, LocalCluster

    if scheduler:
        check_scheduler_address(scheduler)
        try:
            return stack.enter_context(Client(scheduler, timeout="10s"))
        except (OSError, TimeoutError) as exc:
            raise StudyError(f"cannot connect to the scheduler at {scheduler} ({exc})", field="--scheduler") from None
    if cluster is not None:
        return stack.enter_context(Client(stack.enter_context(cluster)))
    n = check_workers_arg(n_workers)
    local = stack.enter_context(
        LocalCluster(
            n_workers=n,
            threads_per_worker=threads_per_worker,
            processes=True,
            dashboard_address=dashboard,
            scheduler_kwargs=None if dashboard else {"dashboard": False, "dashboard_address": "127.0.0.1:0"},
            env=_worker_env(threads_per_worker),
            silence_logs=logging.CRITICAL,  # a failed cell is reported once, by the sweep, not as a worker traceback
        )
    )
    return stack.enter_context(Client(local))


def check_workers_arg(n_workers: int | None) -> int:
    """The LocalCluster's worker count: ``None`` means one per core; 0 or fewer is refused."""
    if n_workers is None:
        return int(os.cpu_count() or 1)
    if int(n_workers) < 1:
        raise StudyError(
            f"{n_workers} workers requested, need at least 1 (leave it out for one per core)", field="--workers"
        )
    return int(n_workers)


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
    worker_timeout: float = WORKER_TIMEOUT_S,
    dashboard: str | None = None,
    cluster=None,
    ship: bool | None = None,
) -> SweepRun:
    """Run the cells of ``sweep`` that are not yet in ``out_dir``.

    Parameters
    ----------
    sweep : Sweep
        The specification; its kind must be registered.
    out_dir : path
        The results folder (created; a folder of another sweep, or of other files, is
        refused; locked against a second sweep for the life of this one).
    client : distributed.Client, optional
        Use this client; otherwise connect to ``scheduler``, start ``cluster`` (a
        dask-jobqueue cluster object) or a ``LocalCluster`` with ``n_workers``
        single-threaded worker processes (default: one per core).
    retries : int
        How many times Dask retries a cell whose task raised.
    on_cell_done : callable, optional
        Called as ``on_cell_done(cell, run)`` after each cell's file is written.
    raise_on_failure : bool
        Raise :class:`SweepIncomplete` at the end if some cells failed (their message is
        kept in ``run.failed``); the finished cells are on disk either way.
    worker_timeout : float
        Seconds without any worker after which the sweep stops with :class:`NoWorkers`.
    dashboard : str, optional
        Address of the LocalCluster's dashboard (none by default).
    ship : bool, optional
        Ship the scenes' input files to the workers (default: when not on a LocalCluster
        of this machine).
    """
    from distributed import wait

    kind = get_kind(sweep.kind)  # fail early, before any cluster starts or file is written
    if scheduler and client is None:
        check_scheduler_address(scheduler)
    if client is None and scheduler is None and cluster is None:
        check_workers_arg(n_workers)
    if not worker_timeout > 0:
        raise StudyError(f"{worker_timeout}; expected a positive number of seconds", field="--worker-timeout")
    store = ResultStore(out_dir)
    store.check_writable()  # before connecting: a bad location is refused at once
    with ExitStack() as stack:
        remote = client is not None or scheduler is not None or cluster is not None
        if client is None and (scheduler or cluster is not None):
            client = open_client(stack, scheduler=scheduler, cluster=cluster)  # unreachable: no folder is created
        if remote:
            check_workers(client)  # another cimloc on a worker: refused before the folder is touched
            _check_worker_memory(client, sweep, kind)
        stack.enter_context(store.lock())
        cells = store.open(sweep, defaults=kind.defaults)
        done, _ = store.verify_finished(cells)
        todo = [c for c in cells if c.id not in done]
        run = SweepRun(path=Path(out_dir), n_cells=len(cells), n_skipped=len(cells) - len(todo))
        if not todo:
            return run
        if client is None:
            client = open_client(stack, n_workers=n_workers, dashboard=dashboard)
        run.scheduler = str(client.scheduler.address)
        shipped = None
        if ship if ship is not None else remote:
            from cimloc.studies.shipping import pack_scenes

            packed = pack_scenes(sweep.scenes)
            if packed and not client.nthreads():  # scatter would wait for a worker for ever
                try:
                    client.wait_for_workers(1, timeout=worker_timeout)
                except TimeoutError:
                    raise NoWorkers(
                        f"no Dask workers for {worker_timeout:g} s at {run.scheduler} to ship the scenes to",
                        path=out_dir,
                    ) from None
            # one future per scene (a list, so that Dask does not split the scene's dict into futures)
            shipped = {k: client.scatter([v], broadcast=True, hash=False)[0] for k, v in packed.items()} or None
        expect = dict(worker_versions()) if remote else None  # also checked on workers that join later
        by_key = {}
        futures = []
        for c in todo:
            fut = client.submit(
                execute_cell, c, 1, shipped, expect, key=f"cimloc-{kind.name}-{c.id}", pure=False, retries=retries
            )
            by_key[fut.key] = c
            futures.append(fut)
        bar = progress(total=len(todo), desc=f"sweep {kind.name}")
        pending = set(futures)
        alone_since = None
        try:
            while pending:
                try:
                    finished, pending = wait(pending, timeout=1.0, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    finished = set()
                for fut in finished:
                    _collect(fut, by_key[fut.key], sweep, store, run, on_cell_done)
                    bar.update(1)
                if finished:
                    alone_since = None
                elif not client.nthreads():
                    alone_since = alone_since or time.monotonic()
                    if time.monotonic() - alone_since > worker_timeout:
                        raise NoWorkers(
                            f"no Dask workers for {worker_timeout:g} s at {run.scheduler}; {run.n_run} cells "
                            f"finished now are saved and a re-run resumes ({len(pending)} left)",
                            path=out_dir,
                        )
                else:
                    alone_since = None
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


def _collect(fut, c: Cell, sweep: Sweep, store: ResultStore, run: SweepRun, on_cell_done) -> None:
    """Write a finished cell's file, or record why it failed."""
    if fut.status != "finished":
        try:
            exc = fut.exception()
        except Exception as e:  # noqa: BLE001 (cancelled / lost futures)
            exc = e
        run.failed[c.id] = f"{type(exc).__name__}: {exc}"
        return
    rows = fut.result()
    store.write_cell(cell_frame(sweep, c, rows), c.id, c)
    run.n_run += 1
    fut.release()
    if on_cell_done is not None:
        on_cell_done(c, run)
