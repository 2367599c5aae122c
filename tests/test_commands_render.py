"""``cimloc render``: scene 03 and the procedural scene rendered to TUM folders that evo reads, bad input."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cimloc.datasets import open_sequence


class Result:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


@pytest.fixture
def cli(capsys):
    """Run ``cimloc ARGS`` in this process (the subprocess start-up costs seconds here)."""
    from cimloc.cli import main

    def run(*args):
        capsys.readouterr()
        rc = main(list(args))
        out, err = capsys.readouterr()
        return Result(rc, out, err)

    return run


def test_render_cli_scene03_subset_is_read_by_evo(tmp_path, scene03_ply, scene03_pose, cli):
    out = tmp_path / "s03"
    r = cli(
        "render",
        "--scene",
        str(scene03_ply),
        "--trajectory",
        str(scene03_pose),
        "--noise",
        "kinect",
        "--frames",
        "0:30",
        "--scale",
        "0.5",
        "-o",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    assert "wrote 30 depth frames" in r.stdout
    assert len(list((out / "depth").glob("*.png"))) == 30
    seq = open_sequence(out)
    assert len(seq) == 30 and seq.camera.width == 320
    assert (seq[0].depth_m > 0).mean() > 0.6
    evo = Path(sys.executable).with_name("evo_traj")
    e = subprocess.run(
        [str(evo), "tum", str(out / "groundtruth.txt")],
        capture_output=True,
        text=True,
        env=dict(os.environ, HOME=str(tmp_path)),
    )
    assert e.returncode == 0, e.stderr
    assert "30 poses" in e.stdout


def test_render_cli_synthetic(tmp_path, cli):
    out = tmp_path / "syn"
    r = cli("render", "--scene", "synthetic", "--frames", "0:60:20", "--scale", "0.25", "-o", str(out))
    assert r.returncode == 0, r.stderr
    seq = open_sequence(out)
    assert len(seq) == 3 and np.allclose(np.diff(seq.timestamps), 20 / 30)
    assert (seq[1].depth_m > 0).all()


@pytest.mark.parametrize(
    "args, match",
    [
        (["--trajectory", "missing.pose"], "missing.pose.*file not found"),
        (["--frames", "5:2"], "--frames"),
        (["--frames", "a:b"], "--frames"),
        (["--scale", "-1"], "scale factor"),
    ],
)
def test_render_cli_bad_input(tmp_path, args, match, cli):
    out = tmp_path / "o"
    r = cli("render", "--scene", "synthetic", "--scale", "0.1", *args, "-o", str(out))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    import re

    assert re.search(match, r.stderr)
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".o")]


def test_render_cli_malformed_ply_leaves_nothing(tmp_path):
    """As a real process: exit status 2, one line on stderr, no traceback, no output folder."""
    bad = tmp_path / "bad.ply"
    bad.write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nend_header\n0 0 0\n"
    )
    pose = tmp_path / "bad.pose"
    pose.write_text("1 0 0 0 0 0 0\n")
    out = tmp_path / "o"
    r = subprocess.run(
        [sys.executable, "-m", "cimloc", "render", "--scene", str(bad), "--trajectory", str(pose), "-o", str(out)],
        capture_output=True,
        text=True,
        env=dict(os.environ, CIMLOC_NO_PROGRESS="1"),
    )
    assert len(r.stderr.strip().splitlines()) == 1
    assert r.returncode == 2 and "bad.ply" in r.stderr and "line 9" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
