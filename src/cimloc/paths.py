"""Where cimloc finds the shared test data and writes its outputs."""

from __future__ import annotations

import os
from pathlib import Path

from cimloc.errors import InputError

REPO_ROOT = Path(__file__).resolve().parents[2]


def shared_data_dir() -> Path:
    """The shared data folder: ``$CIMLOC_SHARED_DATA`` or ``../shared/data`` beside the repo.

    Raises :class:`InputError` saying where it looked when the folder is missing.
    """
    env = os.environ.get("CIMLOC_SHARED_DATA")
    candidates = [Path(env)] if env else []
    candidates += [REPO_ROOT.parent / "shared" / "data", Path.cwd().parent / "shared" / "data"]
    for c in candidates:
        if c.is_dir():
            return c
    raise InputError(
        "shared data folder not found; looked in "
        + ", ".join(str(c) for c in candidates)
        + " (set CIMLOC_SHARED_DATA to point at it)"
    )


def outputs_dir() -> Path:
    """Default folder for outputs (``outputs/`` in the current directory)."""
    return Path.cwd() / "outputs"
