"""Studies: sweeps over the pipeline's parameters on Dask, resumable results, the HTML report.

- :mod:`cimloc.studies.spec`    :class:`Sweep` and :class:`Cell` (stable ids, per-cell seeds)
- :mod:`cimloc.studies.store`   the results folder: manifest + one Parquet file per cell
- :mod:`cimloc.studies.provenance` which cimloc computed a result (git revision or installed version)
- :mod:`cimloc.studies.runner`  :func:`run_sweep` on a LocalCluster or an existing scheduler
- :mod:`cimloc.studies.kinds`   the registry of sweep kinds and their cell functions
- :mod:`cimloc.studies.report`  the self-contained HTML report (figures + paper-vs-ours table)
"""

from cimloc.lazy import lazy_exports

# Names are imported on first use, so that ``cimloc sweep --help`` and the kinds' argument
# definitions do not start Dask, pandas and pyarrow.
__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "cimloc.studies.errors": ("StudyError", "SweepIncomplete"),
        "cimloc.studies.spec": ("Sweep", "Cell", "make_cell"),
        "cimloc.studies.store": ("ResultStore", "read_results"),
        "cimloc.studies.runner": ("run_sweep", "execute_cell", "SweepRun"),
    },
)
