"""Matplotlib for the figures cimloc draws: the non-interactive Agg backend, imported on first use."""

from __future__ import annotations


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (figures are written to files, never shown)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
