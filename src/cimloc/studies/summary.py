"""Summaries of sweep results: metrics per grid point (mean, spread over trials)."""

from __future__ import annotations

import pandas as pd

from cimloc.studies.store import CELL_COLUMNS


def metric_columns(df: pd.DataFrame, grid_names: list[str]) -> list[str]:
    """Numeric result columns that are not cell identifiers or grid parameters."""
    skip = set(CELL_COLUMNS) | set(grid_names)
    return [
        c
        for c in df.columns
        if c not in skip and pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c])
    ]


def summarize(df: pd.DataFrame, grid_names: list[str], extra_keys: tuple[str, ...] = ()) -> pd.DataFrame:
    """Mean, standard deviation and count of every metric per scene, mode and grid point.

    ``extra_keys`` are result columns that also split the rows (for example ``model`` in a
    components sweep whose cells return one row per model).
    """
    keys = ["scene", "mode", *grid_names, *[k for k in extra_keys if k in df.columns]]
    metrics = metric_columns(df, grid_names + list(extra_keys))
    if df.empty or not metrics:
        return pd.DataFrame(columns=keys)
    g = df.groupby(keys, sort=False, dropna=False)[metrics]
    out = g.mean()
    out.columns = [f"{c}" for c in out.columns]
    std = g.std(ddof=1).add_suffix("_std")
    n = g.size().rename("n")
    return pd.concat([out, std, n], axis=1).reset_index()
