"""``cimloc sweep KIND ...``: run a parameter sweep on Dask, resumably, into a results folder.

Examples::

    cimloc sweep precision --param dac --bits 2,4,6,8,12,16,fp
    cimloc sweep variability --vth-sigma-mv 0,10,20,30,40,50 --trials 100
    cimloc sweep kmeans-check --k 1,2,4,8 --scheduler tcp://127.0.0.1:8786

Re-running the same command with the same ``-o`` skips the finished cells.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cimloc.paths import outputs_dir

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
        "--workers", type=int, default=None, help="worker processes of the LocalCluster (default: one per core)"
    )


def _no_kind(args) -> int:
    from cimloc.studies.errors import StudyError
    from cimloc.studies.kinds import all_kinds

    raise StudyError(f"choose a sweep kind: {sorted(all_kinds())}", field="KIND")


def run(args) -> int:
    from cimloc.studies import Sweep, read_results, run_sweep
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
    out = _out(args)
    result = run_sweep(sweep, out, scheduler=args.scheduler, n_workers=args.workers)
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
