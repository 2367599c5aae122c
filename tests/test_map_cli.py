"""``cimloc map`` and ``cimloc localize`` end to end on a small TUM-layout sequence, and their bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from cimloc.cli import main
from cimloc.datasets import procedural_scene, write_tum_sequence
from cimloc.geometry import PinholeCamera


@pytest.fixture(scope="module")
def tum_folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("seq") / "tum"
    scene = procedural_scene(3, n_frames=24, n_points=4000, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.1))
    write_tum_sequence(root, scene.sequence())
    return root


@pytest.fixture(scope="module")
def map_file(tum_folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("map") / "map.npz"
    rc = main(
        [
            "map",
            "--dataset",
            str(tum_folder),
            "--format",
            "tum",
            "-o",
            str(out),
            "--components",
            "48",
            "--voxel-m",
            "0.05",
            "--stride",
            "2",
            "--max-iter",
            "15",
        ]
    )
    assert rc == 0
    return out


def test_map_writes_an_hmgm_fitted_on_the_fused_frames(map_file, tum_folder, tmp_path, capsys):
    from cimloc.maps import GMM, HMGM

    m = HMGM.load(map_file)
    assert m.n_components == 48 and m.width_mode == "device"  # the banked mode is the default
    assert m.likelihood_rtol == 1e-6  # the likelihood tolerance of maps for localization
    # the map sits where the room is: the fused cloud of a 4-6 m room
    ext = m.bounds_[1] - m.bounds_[0]
    assert np.all(ext > 2.0) and np.all(ext < 7.0)
    out = tmp_path / "gmm.npz"
    assert (
        main(
            [
                "map",
                "--dataset",
                str(tum_folder),
                "-o",
                str(out),
                "--model",
                "gmm",
                "--components",
                "16",
                "--voxel-m",
                "0.05",
                "--max-iter",
                "5",
            ]
        )
        == 0
    )
    assert GMM.load(out).n_components == 16
    assert "map: gmm" in capsys.readouterr().out


def test_localize_writes_every_output(map_file, tum_folder, tmp_path):
    out = tmp_path / "run"
    rc = main(
        [
            "localize",
            "--dataset",
            str(tum_folder),
            "--format",
            "tum",
            "--map",
            str(map_file),
            "--backend",
            "hmgm",
            "--mode",
            "local",
            "--particles",
            "40",
            "--pixels",
            "64",
            "--frames",
            "12",
            "--odometry",
            "--seed",
            "2",
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    for name in ("trajectory.tum", "groundtruth.tum", "metrics.json", "bounds.csv", "error.png", "trajectory.png"):
        assert (out / name).is_file(), name
    m = json.loads((out / "metrics.json").read_text())
    assert m["frames"] == 12 and m["backend"] == "hmgm" and m["mode"] == "local"
    for key in (
        "ate_rmse_m",
        "mean_position_error_m",
        "max_position_error_m",
        "mean_rotation_error_deg",
        "converged_frame",
        "ms_per_frame",
    ):
        assert key in m
    assert np.isfinite(m["ate_rmse_m"]) and m["ate_rmse_m"] < 0.5
    tum = np.loadtxt(out / "trajectory.tum")
    assert tum.shape == (12, 8)
    lines = (out / "bounds.csv").read_text().splitlines()
    assert lines[0].startswith("frame,timestamp,x_m,x_lo_m,x_hi_m") and len(lines) == 13


def test_localize_cim_reports_the_chip(map_file, tum_folder, tmp_path):
    out = tmp_path / "cim"
    rc = main(
        [
            "localize",
            "--dataset",
            str(tum_folder),
            "--map",
            str(map_file),
            "--backend",
            "cim",
            "--vth-sigma-mv",
            "20",
            "--particles",
            "20",
            "--pixels",
            "32",
            "--frames",
            "4",
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["cim_mode"] == "banked" and m["vth_sigma_mV"] == 20  # the default mode of cimloc map
    chip = m["chip"]
    assert chip["frame_time_ms_mean"] > 0 and chip["power_uW"] > 0 and chip["energy_uJ_per_frame_mean"] > 0


@pytest.mark.parametrize(
    "argv, field",
    [
        (["--particles", "0"], "--particles"),
        (["--pixels", "-3"], "--pixels"),
        (["--backend", "gmm"], "backend"),
        (["--robust", "1.5"], "--robust"),
    ],
)
def test_bad_localize_input_exits_2_with_one_line(map_file, tum_folder, tmp_path, capsys, argv, field):
    out = tmp_path / "never"
    rc = main(
        ["localize", "--dataset", str(tum_folder), "--map", str(map_file), "--frames", "3", "-o", str(out)] + argv
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and field in err[0]
    assert not out.exists()


def test_bad_files_exit_2_and_write_nothing(tum_folder, tmp_path, capsys):
    bad_map = tmp_path / "bad.npz"
    bad_map.write_bytes(b"not a zip")
    cases = [
        ["localize", "--dataset", str(tum_folder), "--map", str(tmp_path / "missing.npz"), "-o", str(tmp_path / "o2")],
        ["localize", "--dataset", str(tmp_path / "nowhere"), "--map", str(bad_map), "-o", str(tmp_path / "o3")],
        ["map", "--dataset", str(tmp_path / "nowhere"), "-o", str(tmp_path / "m.npz")],
        ["map", "--dataset", str(tum_folder), "-o", str(tmp_path / "m.npz"), "--components", "0"],
        ["map", "--dataset", str(tum_folder), "-o", str(tmp_path / "m.npz"), "--likelihood-rtol", "0.5"],
        ["map", "--dataset", str(tum_folder), "-o", str(tmp_path / "m.npz"), "--likelihood-rtol", "nan"],
    ]
    for argv in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "error" in err[0], err
    # the real process: a corrupt map file is one line on stderr and status 2, no traceback
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "cimloc",
            "localize",
            "--dataset",
            str(tum_folder),
            "--map",
            str(bad_map),
            "-o",
            str(tmp_path / "o1"),
        ],
        capture_output=True,
        text=True,
        env={"CIMLOC_NO_PROGRESS": "1", "PATH": "/usr/bin:/bin"},
    )
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "bad.npz" in r.stderr
    assert not any(p.name.startswith("o") or p.name == "m.npz" for p in tmp_path.iterdir())


def test_the_voxel_default_is_the_fused_map_clouds():
    """``--voxel-m`` states its default as a literal (the parser is built without importing the
    fusion module, for a fast ``--help``); it must be the one of :mod:`cimloc.datasets.fusion`."""
    from cimloc.cli import build_parser
    from cimloc.datasets.fusion import MAP_VOXEL_M

    args = build_parser().parse_args(["map", "--dataset", "x", "-o", "m.npz"])
    assert args.voxel_m == MAP_VOXEL_M
