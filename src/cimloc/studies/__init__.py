"""Studies: sweeps over the pipeline's parameters on Dask, resumable results, the HTML report.

- :mod:`cimloc.studies.spec`    :class:`Sweep` and :class:`Cell` (stable ids, per-cell seeds)
- :mod:`cimloc.studies.store`   the results folder: manifest + one Parquet file per cell
- :mod:`cimloc.studies.runner`  :func:`run_sweep` on a LocalCluster or an existing scheduler
- :mod:`cimloc.studies.kinds`   the registry of sweep kinds and their cell functions
- :mod:`cimloc.studies.report`  the self-contained HTML report (figures + paper-vs-ours table)
"""

from cimloc.studies.errors import StudyError, SweepIncomplete
from cimloc.studies.runner import SweepRun, execute_cell, run_sweep
from cimloc.studies.spec import Cell, Sweep, make_cell
from cimloc.studies.store import ResultStore, read_results

__all__ = [
    "StudyError",
    "SweepIncomplete",
    "Sweep",
    "Cell",
    "make_cell",
    "ResultStore",
    "read_results",
    "run_sweep",
    "execute_cell",
    "SweepRun",
]
