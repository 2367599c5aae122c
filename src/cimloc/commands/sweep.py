"""``cimloc sweep KIND ...``: run a parameter sweep on Dask, resumably, into a results folder.

Examples::

    cimloc sweep precision --param dac --bits 2,4,6,8,12,16,fp
    cimloc sweep variability --vth-sigma-mv 0,10,20,30,40,50 --trials 100
    cimloc sweep kmeans-check --k 1,2,4,8 --scheduler tcp://127.0.0.1:8786

Re-running the same command with the same ``-o`` skips the finished cells.  One sweep
writes a results folder at a time (a second one is refused, naming the first).

Clusters: ``--scheduler tcp://HOST:PORT``, ``--scheduler-file FILE`` (as written by
``dask scheduler --scheduler-file``) or ``$DASK_SCHEDULER_ADDRESS`` join a running Dask
cluster, whose workers need cimloc but not this machine's files (the scenes' files are
shipped to them); ``--cluster slurm`` submits ``--jobs`` SLURM jobs of workers through
dask-jobqueue (``pip install cimloc[cluster]``), and ``--print-job-script`` shows the job
script without submitting anything.

Exit status: 0 done, 2 bad input, 3 some cells failed (the rest is saved; re-run to
retry), 4 no workers for ``--worker-timeout`` seconds, 130/143 interrupted.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cimloc.paths import outputs_dir

#: Seconds without workers before a sweep stops (the runner's default, repeated to keep imports lazy).
WORKER_TIMEOUT_S = 300.0

#: Metrics printed in the summary when a kind returns them (all are in the Parquet files).
KEY_METRICS = ("ate_rmse_m", "model_score", "power_uW", "energy_per_frame_J", "distortion_m2", "centre_error_m")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a parameter sweep (Fig. 10, 11, 4c, banks) on Dask",
        description=__doc__,
    )
    p.set_defaults(func=_no_kind)
    p.defer(lambda: _add_kinds(p))  # the kinds import NumPy: only once `sweep` is chosen


def _add_kinds(p: argparse.ArgumentParser) -> None:
    from cimloc.runconfig import ConfigSpec, add_config_option
    from cimloc.studies.kinds import all_kinds

    kinds = p.add_subparsers(dest="kind", metavar="KIND", parser_class=type(p))
    for kind in all_kinds().values():
        kp = kinds.add_parser(kind.name, help=kind.summary, description=kind.summary)
        kind.add_arguments(kp)
        _common(kp, kind)
        spec = ConfigSpec("sweep", kind=kind.name, output=lambda a: _out(a) / "config.toml", resolve={"out": _out})
        add_config_option(kp, run, spec)


def _out(args) -> Path:
    """The results folder: ``-o`` or ``outputs/sweeps/KIND``."""
    return args.out or outputs_dir() / "sweeps" / args.kind


def _common(p: argparse.ArgumentParser, kind) -> None:
    g = p.add_argument_group("sweep")
    g.add_argument(
        "--scenes",
        default=",".join(kind.default_scenes),
        help="comma-separated scenes: synthetic (the procedural default), scene03 "
        "(../shared/data), or dataset paths (default: %(default)s)",
    )
    g.add_argument("--modes", default="local", help="local, global or local,global (default: %(default)s)")
    g.add_argument("--trials", type=int, default=kind.default_trials, help="trials per grid point")
    g.add_argument("--seed", type=int, default=0, help="base seed of the sweep (default: %(default)s)")
    g.add_argument(
        "-o",
        "--out",
        type=Path,
        default=None,
        help="results folder (default: outputs/sweeps/KIND); re-running resumes it",
    )
    g.add_argument(
        "--scheduler",
        default=None,
        help="tcp://HOST:PORT of an existing Dask scheduler (default: an in-process LocalCluster)",
    )
    g.add_argument(
        "--scheduler-file",
        default=None,
        help="Dask scheduler file (JSON with the address) of an existing cluster; $DASK_SCHEDULER_ADDRESS also works",
    )
    g.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes of the LocalCluster, at least 1 (default: one per core)",
    )
    g.add_argument(
        "--worker-timeout",
        type=float,
        default=WORKER_TIMEOUT_S,
        help="seconds without any worker before the sweep stops with exit status 4 (default: %(default)s)",
    )
    g.add_argument("--dashboard", default=None, metavar="ADDR", help="serve the Dask dashboard at ADDR (e.g. :8787)")
    j = p.add_argument_group("SLURM (through dask-jobqueue)")
    j.add_argument("--cluster", choices=["local", "slurm"], default="local", help="where workers run")
    j.add_argument("--jobs", type=int, default=1, help="SLURM jobs to submit (default: %(default)s)")
    j.add_argument("--job-cores", type=int, default=4, help="cores (= worker processes) per job")
    j.add_argument("--job-memory", default="16GB", help="memory per job (default: %(default)s)")
    j.add_argument("--job-walltime", default="02:00:00", help="wall time per job (default: %(default)s)")
    j.add_argument("--job-queue", default=None, help="SLURM partition")
    j.add_argument("--job-account", default=None, help="SLURM account")
    j.add_argument("--print-job-script", action="store_true", help="print the SLURM job script and exit")


def _check_memory(sweep, kind, n_workers: int | None) -> None:
    """Refuse a LocalCluster sweep whose workers' cells together exceed this machine's memory."""
    import os

    from cimloc.resources import check_memory, sweep_cell_bytes

    need = sweep_cell_bytes(sweep.settings, sweep.modes, kind.defaults)
    n = max(1, int(n_workers or os.cpu_count() or 1))
    if need:
        field = "--particles" if "particles" in {**kind.defaults, **sweep.settings} else "--points"
        check_memory(n * need, f"{n} workers, each a cell of {need / 1e6:.0f} MB,", field=field)


def _no_kind(args) -> int:
    from cimloc.studies.errors import StudyError
    from cimloc.studies.kinds import all_kinds

    raise StudyError(f"choose a sweep kind: {sorted(all_kinds())}", field="KIND")


def run(args) -> int:
    from cimloc.studies import Sweep, read_results, run_sweep
    from cimloc.studies.errors import StudyError
    from cimloc.studies.kinds import get_kind, parse_list
    from cimloc.studies.summary import summarize

    kind = get_kind(args.kind)
    grid, settings = kind.build(args)
    sweep = Sweep(
        kind=kind.name,
        grid=grid,
        trials=args.trials,
        scenes=parse_list(args.scenes, field="--scenes"),
        modes=parse_list(args.modes, field="--modes"),
        settings=settings,
        base_seed=args.seed,
    )
    from cimloc.studies.runner import resolve_scheduler

    out = _out(args)
    cluster = None
    if args.cluster == "slurm":
        from cimloc.studies.slurm import slurm_cluster

        if args.scheduler or args.scheduler_file:
            raise StudyError("--cluster slurm starts its own scheduler; drop --scheduler", field="--cluster")
        cluster = slurm_cluster(
            jobs=args.jobs,
            cores=args.job_cores,
            memory=args.job_memory,
            walltime=args.job_walltime,
            queue=args.job_queue,
            account=args.job_account,
        )
        if args.print_job_script:
            with cluster:
                print(cluster.job_script())
            raise SystemExit(0)  # like --help: shown, nothing written (no results folder, no config.toml)
        cluster.scale(jobs=args.jobs)
    elif args.print_job_script:
        raise StudyError("--print-job-script needs --cluster slurm", field="--print-job-script")
    scheduler = None if cluster is not None else resolve_scheduler(args.scheduler, args.scheduler_file)
    if cluster is None and scheduler is None:
        _check_memory(sweep, kind, args.workers)
    result = run_sweep(
        sweep,
        out,
        scheduler=scheduler,
        n_workers=args.workers,
        worker_timeout=args.worker_timeout,
        dashboard=args.dashboard,
        cluster=cluster,
    )
    df, _ = read_results(out)
    table = summarize(df, list(grid), extra_keys=("model",))
    key = [c for c in table.columns if c.split("_std")[0] in KEY_METRICS]
    if key:  # the headline metrics only; the folder holds every column
        table = table[[c for c in table.columns if c in ("scene", "mode", "model", *grid, "n")] + key]
    print(
        f"sweep {kind.name}: {result.n_cells} cells, {result.n_skipped} already done, {result.n_run} run now -> {out}"
    )
    if not table.empty:
        print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    return 0
