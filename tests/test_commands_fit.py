"""``cimloc fit`` end to end: scene 03, a fused sequence, device-card widths, bad input."""

import numpy as np

from cimloc.cli import main
from cimloc.maps import GMM, HMGM


def _trace_rows(path):
    lines = path.read_text().splitlines()
    assert lines[0] == "iteration,model_score"
    return np.array([[float(v) for v in line.split(",")] for line in lines[1:]])


def test_fit_scene03_writes_map_and_trace(scene03_ply, tmp_path, capsys):
    out, trace = tmp_path / "map.npz", tmp_path / "trace.csv"
    rc = main(
        [
            "fit",
            str(scene03_ply),
            "--model",
            "hmgm",
            "--components",
            "32",
            "--sigma",
            "0.0125",
            "--alpha",
            "0.05",
            "--max-iter",
            "8",
            "--seed",
            "1",
            "-o",
            str(out),
            "--trace",
            str(trace),
        ]
    )
    assert rc == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith("fit hmgm: 32 components on 20510 points, model score") and "iterations" in line
    model = HMGM.load(out)
    rows = _trace_rows(trace)
    assert rows.shape == (model.n_iter_ + 1, 2)
    assert rows[-1, 1] == np.float64(f"{model.trace_[-1]:.10g}")
    assert model.means_.shape == (32, 3) and model.width_mode == "metres"
    assert model.likelihood_rtol == 1e-6  # as cimloc map's maps

    rc = main(
        [
            "fit",
            str(scene03_ply),
            "--model",
            "gmm",
            "-m",
            "16",
            "--covariance",
            "diag",
            "--max-iter",
            "5",
            "-o",
            str(tmp_path / "gmm.npz"),
        ]
    )
    assert rc == 0 and GMM.load(tmp_path / "gmm.npz").covariance_type == "diag"


def test_fit_device_card_widths(scene03_ply, tmp_path):
    out = tmp_path / "dev.npz"
    assert (
        main(
            [
                "fit",
                str(scene03_ply),
                "--device-card",
                "nom",
                "--dac-range",
                "0",
                "1",
                "-m",
                "8",
                "--max-iter",
                "2",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    model = HMGM.load(out)
    assert model.width_mode == "device"
    scale = np.array(model.device_["scale_V_per_m"])
    np.testing.assert_allclose(model.sigma_, model.device_["sigma_V"] / scale)
    np.testing.assert_allclose(scale * (model.bounds_[1] - model.bounds_[0]), 1.0)


def test_fit_fuses_a_sequence(tmp_path):
    from cimloc.datasets import MemorySequence, write_tum_sequence
    from cimloc.geometry import PinholeCamera

    cam = PinholeCamera(60.0, 60.0, 31.5, 23.5, 64, 48, 5000.0)
    poses = np.repeat(np.eye(4)[None], 3, axis=0)
    poses[:, 0, 3] = [0.0, 0.2, 0.4]
    seq = MemorySequence(cam, np.arange(3) / 30.0, poses, np.full((3, 48, 64), 2.0, np.float32))
    root = write_tum_sequence(tmp_path / "seq", seq)
    out = tmp_path / "seq_map.npz"
    assert (
        main(["fit", str(root), "--model", "gmm", "-m", "4", "--max-iter", "3", "--voxel", "0.05", "-o", str(out)]) == 0
    )
    model = GMM.load(out)
    # fitted in the scene's own frame, like cimloc map: gravity from the camera's down axis
    # (one wall, no horizontal plane), stored with the world-to-map transform
    np.testing.assert_allclose(model.gravity_world_, [0.0, 1.0, 0.0], atol=1e-9)
    R, t = model.T_map_world_[:3, :3], model.T_map_world_[:3, 3]
    np.testing.assert_allclose(R @ model.gravity_world_, [0.0, 0.0, -1.0], atol=1e-9)  # the map's z is up
    world = (model.means_ - t) @ R
    assert abs(world[:, 2] - 2.0).max() < 0.05  # the fused wall at z = 2 m


def test_fit_cloud_gets_a_frame_only_from_gravity(scene03_ply, tmp_path):
    from cimloc.datasets import read_point_cloud
    from cimloc.datasets.scene_frame import estimate_scene_frame

    args = ["fit", str(scene03_ply), "--model", "gmm", "-m", "8", "--max-iter", "2", "--seed", "0"]
    plain, framed = tmp_path / "plain.npz", tmp_path / "framed.npz"
    assert main([*args, "-o", str(plain)]) == 0
    assert main([*args, "--gravity", "0,-2,0", "-o", str(framed)]) == 0
    a, b = GMM.load(plain), GMM.load(framed)
    assert a.gravity_world_ is None and np.array_equal(a.T_map_world_, np.eye(4))
    np.testing.assert_allclose(b.gravity_world_, [0.0, -1.0, 0.0])
    # the frame is the planes' frame about the given gravity, and the map is fitted in it
    cloud = read_point_cloud(scene03_ply).points
    frame = estimate_scene_frame(cloud, gravity=[0.0, -1.0, 0.0])
    np.testing.assert_allclose(b.T_map_world_, frame.T_map_world, atol=1e-12)
    R, t = b.T_map_world_[:3, :3], b.T_map_world_[:3, 3]
    world = (b.means_ - t) @ R
    assert np.all(world >= cloud.min(axis=0) - 1e-6) and np.all(world <= cloud.max(axis=0) + 1e-6)
    assert not np.all((b.means_ >= cloud.min(axis=0)) & (b.means_ <= cloud.max(axis=0)))  # not the world's


def test_fit_bad_input_exits_2_without_output(tmp_path, scene03_ply, capsys):
    out = tmp_path / "never.npz"
    cases = [
        [str(tmp_path / "missing.ply"), "--sigma", "0.01", "--alpha", "0.05"],
        [str(scene03_ply), "--model", "hmgm"],  # no widths
        [str(scene03_ply), "--model", "gmm", "--sigma", "0.01"],  # HMGM option
        [str(scene03_ply), "--sigma", "0.01", "--alpha", "0.05", "--device-card", "nom"],
        [str(scene03_ply), "--sigma", "-0.01", "--alpha", "0.05"],
        [str(scene03_ply), "--sigma", "0.01", "--alpha", "0.05", "-m", "30000"],  # > points
        [str(scene03_ply), "--sigma", "0.01", "--alpha", "0.05", "--gravity", "0,0"],  # not a direction
        [str(scene03_ply), "--sigma", "0.01", "--alpha", "0.05", "--likelihood-rtol=-1e-6"],
    ]
    for extra in cases:
        capsys.readouterr()
        assert main(["fit", *extra, "-o", str(out)]) == 2, extra
        err = capsys.readouterr().err.strip()
        assert err.startswith("cimloc fit: error:") and "\n" not in err
    assert not out.exists()
