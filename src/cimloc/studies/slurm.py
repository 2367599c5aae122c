"""Sweeps on a SLURM cluster through ``dask-jobqueue`` (the optional extra ``cimloc[cluster]``).

:func:`slurm_cluster` describes jobs that each start ``cores`` single-threaded Dask
worker processes running this Python (so the nodes need the same cimloc install, not this
machine's files: the scenes are shipped), with the sweep's worker environment exported in
the job script.  Nothing is submitted until ``cluster.scale(jobs=N)``; ``job_script()``
shows what would be.
"""

from __future__ import annotations

from cimloc.studies.errors import StudyError


def slurm_cluster(
    *,
    jobs: int = 1,
    cores: int = 4,
    memory: str = "16GB",
    walltime: str = "02:00:00",
    queue: str | None = None,
    account: str | None = None,
):
    """A ``dask_jobqueue.SLURMCluster`` for a sweep (not yet scaled: no job is submitted)."""
    try:
        from dask_jobqueue import SLURMCluster
    except ImportError:
        raise StudyError(
            "--cluster slurm needs dask-jobqueue: pip install 'cimloc[cluster]'", field="--cluster"
        ) from None
    from cimloc.studies.runner import _worker_env

    for name, v in (("--jobs", jobs), ("--job-cores", cores)):
        if int(v) < 1:
            raise StudyError(f"{v}; expected at least 1", field=name)
    env = _worker_env(1)
    try:
        return SLURMCluster(
            cores=int(cores),
            processes=int(cores),
            memory=memory,
            walltime=walltime,
            queue=queue,
            account=account,
            job_name="cimloc-sweep",
            job_script_prologue=[f"export {k}={v}" for k, v in env.items()],
            scheduler_options={"dashboard_address": None},
        )
    except (ValueError, TypeError) as exc:
        raise StudyError(f"bad SLURM job settings ({exc})", field="--cluster") from None
