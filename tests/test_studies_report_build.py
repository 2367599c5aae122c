"""The HTML report: sections, the paper-vs-ours table, and opening it in headless Chromium.

cimloc.studies.report.build puts together the sections of cimloc.studies.report.sweep_figures
and cimloc.studies.report.pipeline (and the others the report tests name).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys

import pytest

from cimloc.studies import ResultStore, StudyError, Sweep, analysis, execute_cell
from cimloc.studies.report import build_report
from cimloc.studies.store import cell_frame

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--no-first-run",
    "--disable-component-update",
    "--disable-sync",
    "--enable-logging=stderr",
    "--v=0",
]


def chromium():
    exe = shutil.which("chromium")
    if exe is None:
        pytest.fail("Debian's chromium is required for the report test (make sysdeps installs it)")
    return exe


def open_in_chromium(html_path, tmp_path, *extra):
    """Load a page headless; returns (DOM after load, console lines)."""
    r = subprocess.run(
        [
            chromium(),
            *CHROMIUM_FLAGS,
            f"--user-data-dir={tmp_path / 'profile'}",
            *extra,
            "--dump-dom",
            html_path.resolve().as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    console = [ln for ln in r.stderr.splitlines() if ":CONSOLE" in ln]
    return r.stdout, console


def real_sweep_folder(path, kind="kmeans-check", grid=None, trials=2):
    """A finished sweep folder whose cells are computed for real (in this process)."""
    sweep = Sweep(
        kind=kind,
        grid=grid or {"k": (1, 2, 4, 8)},
        trials=trials,
        scenes=("none",),
        settings={"n_points": 3000, "true_k": 4, "rounds": 1},
    )
    store = ResultStore(path)
    for cell in store.open(sweep):
        store.write_cell(cell_frame(sweep, cell, execute_cell(cell)), cell.id)
    return path


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("rep")
    real_sweep_folder(d / "inputs" / "kmeans")
    rep = build_report([d / "inputs"], d / "report.html")
    return rep, d


def test_report_has_every_section_and_the_claims_table(report):
    rep, d = report
    page = (d / "report.html").read_text()
    for key in ("fig3", "fig4b", "fig4c", "fig8", "fig10", "fig11", "fig12", "banks", "claims"):
        assert f'id="{key}"' in page
    assert 'id="paper-vs-ours"' in page
    for paper_number in ("0.08 m", "0.1125 m", "17 uW", "1.33 ms", "74% / 19% / 7%", "25x", "2-bit", "8-bit", "20 mV"):
        assert paper_number in page
    # self-contained: nothing fetched from outside the file
    assert not re.search(r'(src|href)="(https?:)?//', page)
    assert rep.n_figures >= 1 and page.count("data:image/png;base64,") == rep.n_figures
    # every section without its data says so
    for what in rep.missing.values():
        assert what and all(w for w in what)
    assert page.count('class="missing"') == sum(len(v) for v in rep.missing.values())


def test_report_opens_in_headless_chromium_with_figures_and_no_console_errors(report, tmp_path):
    rep, d = report
    dom, console = open_in_chromium(d / "report.html", tmp_path)
    assert console == []
    m = re.search(r'data-figures="(\d+)" data-figures-rendered="(\d+)"', dom)
    assert m, "the page's load handler did not run"
    assert int(m.group(1)) == rep.n_figures == int(m.group(2)) > 0
    assert dom.count("<tr") >= len(rep.claims) + 1
    shot = tmp_path / "report.png"
    subprocess.run(
        [
            chromium(),
            *CHROMIUM_FLAGS,
            f"--user-data-dir={tmp_path / 'p2'}",
            "--window-size=1200,2000",
            f"--screenshot={shot}",
            (d / "report.html").as_uri(),
        ],
        capture_output=True,
        timeout=120,
        check=True,
    )
    assert shot.stat().st_size > 10_000


def test_the_console_check_catches_errors(tmp_path):
    # the check above would see a broken page: a script error is reported on the console
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><html><body><script>no_such_function();</script></body></html>")
    _, console = open_in_chromium(bad, tmp_path)
    assert any("no_such_function" in ln for ln in console)


def test_analysis_reads_the_paper_claims():
    assert analysis.competitive_bits(["2", "4", "8", "fp"], [0.5, 0.11, 0.09, 0.1]) == 4
    # a lucky dip at 2 bits does not count when 4 bits fail
    assert analysis.competitive_bits(["2", "4", "6", "8", "fp"], [0.1, 0.5, 0.11, 0.09, 0.1]) == 6
    assert analysis.competitive_bits(["2", "4"], [0.1, 0.1]) is None
    assert analysis.competitive_bits(["2", "fp"], [0.2, 0.1]) is None
    assert analysis.tolerable_sigma([0, 10, 20, 30], [0.1, 0.11, 0.14, 0.2]) == 10
    assert analysis.tolerable_sigma([0, 10, 20], [0.1, 0.1, 0.1]) == 20
    assert analysis.tolerable_sigma([10, 20], [0.1, 0.1]) is None


def test_analysis_keeps_the_two_cim_modes_apart():
    import pandas as pd

    rows = [
        {"param": "dac", "scene": "s", "mode": "local", "cim_mode": cim, "bits": b, "ate_rmse_m": r}
        for cim, rs in (("paper", (0.5, 0.1, 0.1)), ("banked", (0.11, 0.1, 0.1)))
        for b, r in zip(("2", "8", "fp"), rs)
    ]
    comp = analysis.competitive_summary(pd.DataFrame(rows))
    got = {(r["scene"], r["cim_mode"]): r["competitive_bits"] for _, r in comp.iterrows()}
    assert got == {("s", "paper"): 8, ("s", "banked"): 2, ("all", "paper"): 8, ("all", "banked"): 2}
    # sweeps that predate the option are the paper's mode
    old = pd.DataFrame(rows[:3]).drop(columns="cim_mode")
    assert set(analysis.competitive_summary(old)["cim_mode"]) == {"paper"}
    var = pd.DataFrame(
        [
            {"scene": "s", "mode": "local", "vth_sigma_mV": v, "ate_rmse_m": 0.1, "trial": t}
            for v in (0.0, 20.0)
            for t in range(3)
        ]
    )
    s = analysis.variability_summary(var)
    assert list(s["trials"]) == [3, 3] and list(s["tolerable_sigma_mV"]) == [20.0, 20.0]


def test_report_cli_bad_input_exits_2_and_writes_nothing(tmp_path):
    out = tmp_path / "r.html"
    r = subprocess.run(
        [sys.executable, "-m", "cimloc", "report", str(tmp_path / "nope"), "-o", str(out)],
        capture_output=True,
        text=True,
        env=dict(os.environ, CIMLOC_NO_PROGRESS="1"),
        timeout=120,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "nope" in r.stderr
    assert not out.exists()
    not_a_folder = tmp_path / "x.txt"
    not_a_folder.write_text("x")
    with pytest.raises(StudyError, match="expected a folder"):
        build_report([not_a_folder], out)
    assert not out.exists()
