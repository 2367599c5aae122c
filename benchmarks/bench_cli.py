"""Start-up of the command line: ``cimloc --help`` and each subcommand's ``--help``, as a user runs them.

Each row runs a fresh ``python -m cimloc ... --help`` process, against the named baseline
``python -c pass`` (the interpreter's own start-up) in the same run; ``ratio`` is
baseline / ours, and ``ours_s`` the absolute time.  Target: every row under 0.3 s.
"""

from __future__ import annotations

import subprocess
import sys

from benchmarks.harness import compare

HELPS = (
    (),
    ("characterize",),
    ("demo",),
    ("energy",),
    ("fit",),
    ("localize",),
    ("map",),
    ("render",),
    ("report",),
    ("sweep",),
    ("sweep", "precision"),
)


def _run(args: list[str]) -> None:
    subprocess.run([sys.executable, *args], check=True, stdout=subprocess.DEVNULL)


def rows() -> list[dict]:
    out = []
    for words in HELPS:
        argv = ["-m", "cimloc", *words, "--help"]
        out.append(
            compare(
                "cimloc " + " ".join((*words, "--help")),
                lambda argv=argv: _run(argv),
                "python -c pass",
                lambda: _run(["-c", "pass"]),
                repeats=7,
                warmup=1,
                target="ours_s < 0.3 s",
            )
        )
    return out
