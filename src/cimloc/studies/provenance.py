"""Which cimloc computed a result: the git revision of a source checkout or what the installed distribution records.

The sweep manifest (:mod:`cimloc.studies.store`), the workers' version check
(:mod:`cimloc.studies.runner`) and the report (:mod:`cimloc.studies.report.build`) record it.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

from cimloc.paths import REPO_ROOT


def git_revision(repo: str | os.PathLike = REPO_ROOT) -> str:
    """The revision of this cimloc: ``git rev-parse HEAD`` of a source checkout (``+dirty`` with changes),
    else what the installed distribution records (:func:`installed_revision`), else ``"unknown"``."""
    if not (Path(repo) / ".git").exists():
        return installed_revision()
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return "unknown"
        dirty = (
            subprocess.run(
                ["git", "diff", "--quiet", "HEAD", "--", "src"], cwd=repo, capture_output=True, timeout=10
            ).returncode
            != 0
        )
        return rev.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return installed_revision()


def installed_revision() -> str:
    """Revision of an installed cimloc from ``importlib.metadata``: the VCS commit of its ``direct_url.json``
    (``pip install git+...`` or a local checkout), else ``cimloc==VERSION``; ``"unknown"`` if not installed."""
    from importlib import metadata

    try:
        dist = metadata.distribution("cimloc")
    except metadata.PackageNotFoundError:
        return "unknown"
    try:
        url = json.loads(dist.read_text("direct_url.json") or "{}")
    except ValueError:
        url = {}
    commit = (url.get("vcs_info") or {}).get("commit_id")
    return commit or f"cimloc=={dist.version}"
