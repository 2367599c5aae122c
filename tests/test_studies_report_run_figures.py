"""Report Fig. 4(a), 7 and 8(a) drawn from a run's rerun recording, and the report's vector figure files."""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from cimloc.cli import main
from cimloc.errors import InputError
from cimloc.localize.rerun_log import read_recording
from cimloc.studies.report import build_report
from cimloc.studies.report.inputs import RunInput, discover
from cimloc.studies.report.model import vector_figures
from cimloc.studies.report.run_figures import recording_of, run_figure_sections, snapshot_frames

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("recorded")
    argv = ["localize", "--dataset", "synthetic", "--frames", "8", "--particles", "40", "--components", "32"]
    argv += ["--pixels", "64", "--odometry", "-o", str(root / "run"), "--rerun", str(root / "run.rrd")]
    assert main(argv) == 0
    return root


def test_snapshot_frames_spread_over_the_run():
    assert snapshot_frames(30).tolist() == [0, 6, 12, 17, 23, 29]  # round(29 k / 5)
    assert snapshot_frames(3).tolist() == [0, 1, 2]
    assert snapshot_frames(1).tolist() == [0]


def test_recording_found_beside_then_inside_the_run(tmp_path):
    run = RunInput(tmp_path / "run", {})
    run.path.mkdir()
    assert recording_of(run) is None
    (run.path / "b.rrd").write_bytes(b"")
    assert recording_of(run) == run.path / "b.rrd"
    (tmp_path / "run.rrd").write_bytes(b"")
    assert recording_of(run) == tmp_path / "run.rrd"


def test_sections_from_the_recording(recorded_run):
    secs = run_figure_sections(discover([recorded_run / "run"]))
    assert [s.key for s in secs] == ["fig4a", "fig7", "fig8a"]
    for s in secs:
        assert s.missing == [] and len(s.figures) == 1 and s.figures[0].png.startswith(PNG)
    rec = read_recording(recorded_run / "run.rrd")
    assert len(rec.frames) == 8 and [len(p) for p in rec.particles] == [40] * 8
    # the recording's estimate is the run's trajectory
    from cimloc.datasets import read_tum_trajectory

    _, T = read_tum_trajectory(recorded_run / "run" / "trajectory.tum")
    np.testing.assert_allclose(rec.estimate, T[:, :3, 3], atol=2e-6)
    assert f"of frame {int(rec.frames[-1])}" in secs[2].figures[0].caption


def test_sections_say_what_is_missing_without_a_recording(tmp_path, recorded_run):
    shutil.copytree(recorded_run / "run", tmp_path / "bare")
    secs = run_figure_sections(discover([tmp_path / "bare"]))
    assert all(not s.figures and "no run with a rerun recording" in s.missing[0] for s in secs)
    (tmp_path / "bare.rrd").write_bytes(b"not a recording")
    secs = run_figure_sections(discover([tmp_path / "bare"]))
    assert all(not s.figures and "cannot read the recording" in s.missing[0] for s in secs)


@pytest.mark.parametrize("fmt, magic", [("svg", None), ("pdf", b"%PDF")])
def test_report_writes_vector_figures(recorded_run, tmp_path, fmt, magic):
    out = tmp_path / "rep" / "report.html"
    rep = build_report([recorded_run / "run"], out, figure_format=fmt)
    files = sorted((tmp_path / "rep" / "report_figures").glob(f"*.{fmt}"))
    names = {f.name for f in files}
    assert {f"fig4a-1.{fmt}", f"fig7-1.{fmt}", f"fig8a-1.{fmt}"} <= names
    # every figure the report drew itself, and none of the runs' own PNG files
    drawn = [s for s in rep.sections for f in s.figures if f.png.startswith(PNG)]
    assert len(files) <= len(drawn)
    for f in files:
        data = f.read_bytes()
        if magic is None:
            assert ET.fromstring(data).tag.endswith("svg")
        else:
            assert data.startswith(magic)
    assert 'src="data:image/png;base64,' in out.read_text()


def test_figure_format_checked(tmp_path, capsys):
    with pytest.raises(InputError, match="--figure-format"):
        with vector_figures("eps"):
            pass
    with pytest.raises(SystemExit) as info:  # argparse's own one-line refusal
        main(["report", str(tmp_path), "-o", str(tmp_path / "r.html"), "--figure-format", "eps"])
    assert info.value.code == 2 and "--figure-format" in capsys.readouterr().err
