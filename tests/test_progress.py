"""Progress bars (tqdm decides, TQDM_* honoured) and the CLI's logging (-v / -q, warnings via logging)."""

from __future__ import annotations

import io
import logging
import subprocess
import sys

import pytest

from cimloc.cli import configure_logging
from cimloc.progress import bar_options, progress


@pytest.fixture(autouse=True)
def _restore_loggers():
    """configure_logging changes process-wide loggers: put them back for the other tests."""
    saved = {n: (logging.getLogger(n).level, list(logging.getLogger(n).handlers)) for n in ("cimloc", "py.warnings")}
    yield
    logging.captureWarnings(False)
    for n, (level, handlers) in saved.items():
        lg = logging.getLogger(n)
        lg.setLevel(level)
        lg.handlers[:] = handlers


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def clean_env(monkeypatch):
    """No progress or tqdm variables (conftest turns bars off for the suite)."""
    import os

    for k in [k for k in os.environ if k.startswith("TQDM_") or k == "CIMLOC_NO_PROGRESS"]:
        monkeypatch.delenv(k)
    return monkeypatch


def test_options_leave_the_decision_to_tqdm(clean_env):
    assert bar_options() == {"disable": None, "leave": False, "dynamic_ncols": True}
    assert bar_options(disable=True)["disable"] is True
    clean_env.setenv("CIMLOC_NO_PROGRESS", "1")
    assert bar_options()["disable"] is True
    assert bar_options(disable=False)["disable"] is False  # the caller's choice wins


def test_tqdm_variables_are_not_overridden(clean_env):
    clean_env.setenv("TQDM_DISABLE", "1")
    clean_env.setenv("TQDM_LEAVE", "1")
    opts = bar_options()
    assert "disable" not in opts and "leave" not in opts and opts["dynamic_ncols"] is True
    clean_env.setenv("TQDM_NCOLS", "80")
    assert "dynamic_ncols" not in bar_options()


def test_bar_off_when_not_a_terminal_and_on_for_one(clean_env):
    log = io.StringIO()
    bar = progress(range(50), desc="x", file=log)
    assert bar.disable is True
    assert sum(1 for _ in bar) == 50
    assert log.getvalue() == ""
    tty = _Tty()
    bar = progress(range(50), desc="x", file=tty, mininterval=0)
    assert not bar.disable  # None: tqdm found a terminal
    list(bar)
    bar.close()
    assert "\r" in tty.getvalue() and "50/50" in tty.getvalue()


def _bar_in_subprocess(env: dict) -> dict:
    """disable, mininterval, ncols and output of a bar drawn to a terminal-like file, in a fresh process
    (tqdm reads its TQDM_* variables when it is imported)."""
    import json
    import os

    code = (
        "import io, json\n"
        "from cimloc.progress import progress\n"
        "class Tty(io.StringIO):\n"
        "    def isatty(self): return True\n"
        "f = Tty()\n"
        "bar = progress(range(5), desc='x', file=f)\n"
        "off = bool(bar.disable)\n"
        "for _ in bar: pass\n"
        "bar.close()\n"
        "print(json.dumps({'disable': off, 'mininterval': getattr(bar, 'mininterval', None),"
        " 'ncols': getattr(bar, 'ncols', None),"
        " 'out': f.getvalue()}))\n"
    )
    base = {k: v for k, v in os.environ.items() if not k.startswith("TQDM_") and k != "CIMLOC_NO_PROGRESS"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env={**base, **env})
    return json.loads(r.stdout)


def test_tqdm_disable_variable_silences_a_terminal():
    assert _bar_in_subprocess({})["disable"] is False
    got = _bar_in_subprocess({"TQDM_DISABLE": "1"})
    assert got["disable"] is True and got["out"] == ""


def test_other_tqdm_variables_reach_tqdm():
    got = _bar_in_subprocess({"TQDM_MININTERVAL": "7.5", "TQDM_NCOLS": "42"})
    assert got["mininterval"] == 7.5 and got["ncols"] == 42
    drawn = [seg for seg in got["out"].split("\r") if seg]
    assert drawn and all(len(seg) == 42 for seg in drawn)  # the fixed width
    assert "0/5" in got["out"] and "3/5" not in got["out"]  # no redraw within 7.5 s


def test_batch_job_stderr_has_no_bar(clean_env):
    """A process whose stderr is a file (a batch job's log) writes no carriage-return bars."""
    code = "from cimloc.progress import progress\nfor _ in progress(range(2000), desc='work'): pass\n"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "\r" not in r.stderr and "work" not in r.stderr


@pytest.mark.parametrize(
    ("verbose", "quiet", "level"),
    [
        (0, 0, logging.WARNING),
        (1, 0, logging.INFO),
        (2, 0, logging.DEBUG),
        (5, 0, logging.DEBUG),
        (0, 1, logging.ERROR),
    ],
)
def test_verbosity_sets_the_level(clean_env, verbose, quiet, level):
    assert configure_logging(verbose, quiet) == level
    assert logging.getLogger("cimloc").level == level
    assert logging.getLogger("cimloc.maps").getEffectiveLevel() == level
    assert len([h for h in logging.getLogger("cimloc").handlers if h.get_name() == "cimloc-cli"]) == 1


def test_quiet_turns_progress_off(clean_env):
    configure_logging(0, 1)
    assert bar_options()["disable"] is True


def _run_warning_script(*flags: str) -> str:
    code = (
        "import logging, sys, warnings\n"
        "from cimloc.cli import main\n"
        "import cimloc.commands.report as rep\n"
        "def run(args):\n"
        "    warnings.warn('the map is coarse', UserWarning)\n"
        "    logging.getLogger('cimloc.maps').info('fitted 3 components')\n"
        "    logging.getLogger('cimloc.maps').debug('EM step 1')\n"
        "    return 0\n"
        "rep.run = run\n"
        f"sys.exit(main([*{list(flags)!r}, 'report', '.']))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r.stderr


def test_warnings_and_records_go_through_logging():
    err = _run_warning_script()
    lines = [ln for ln in err.splitlines() if ln.startswith("cimloc: ")]
    assert len(lines) == 1 and lines[0].startswith("cimloc: WARNING: ") and "UserWarning: the map is coarse" in lines[0]
    assert "fitted 3 components" not in err


def test_v_shows_info_vv_debug_q_hides_warnings():
    assert "cimloc: INFO: fitted 3 components" in _run_warning_script("-v")
    assert "EM step 1" not in _run_warning_script("-v")
    err = _run_warning_script("-vv")
    assert "cimloc: DEBUG: EM step 1" in err and "cimloc: DEBUG: cimloc report:" in err
    assert _run_warning_script("-q") == ""
