"""Studies: sweeps over the pipeline's parameters on Dask, resumable results, the HTML report.

- :mod:`cimloc.studies.spec`    :class:`Sweep` and :class:`Cell` (stable ids, per-cell seeds)
- :mod:`cimloc.studies.store`   the results folder: manifest + one Parquet file per cell
- :mod:`cimloc.studies.runner`  :func:`run_sweep` on a LocalCluster or an existing scheduler
- :mod:`cimloc.studies.kinds`   the registry of sweep kinds and their cell functions
- :mod:`cimloc.studies.report`  the self-contained HTML report (figures + paper-vs-ours table)
"""

from __future__ import annotations

import importlib

# Names are imported on first use (PEP 562), so that ``cimloc sweep --help`` and the kinds'
# argument definitions do not start Dask, pandas and pyarrow.
_EXPORTS = {
    "StudyError": "errors",
    "SweepIncomplete": "errors",
    "SweepRun": "runner",
    "execute_cell": "runner",
    "run_sweep": "runner",
    "Cell": "spec",
    "Sweep": "spec",
    "make_cell": "spec",
    "ResultStore": "store",
    "read_results": "store",
}


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_EXPORTS])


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
