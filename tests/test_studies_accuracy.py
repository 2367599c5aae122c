"""The scene 03 accuracy study: its sequence is scene 03's trajectory and camera, its map points come
from the chosen source, a three-frame run with a 16-component map gives seeded, recorded metrics, the
gravity points down the first camera's image, and bad arguments are refused.  (The program itself fits
on a mapping pass over all 861 frames, minutes per run, so it is exercised through its functions.)"""

import json

import numpy as np
import pytest

from cimloc.cim.modes import fit_map
from cimloc.datasets import read_scene_pair
from cimloc.geometry import PinholeCamera
from cimloc.studies.accuracy import LOCAL_KEYS, main, scene03_gravity, scene03_run, scene03_sequence
from cimloc.studies.errors import StudyError

FRAMES = 3


@pytest.fixture(scope="module")
def scene(scene03_ply):
    folder = scene03_ply.parent
    cloud, poses = read_scene_pair(scene03_ply)
    seq, points = scene03_sequence(folder, scale=0.1, frames=FRAMES)
    return folder, cloud, poses, seq, points


def test_the_sequence_is_scene03s_trajectory_seen_by_the_scaled_kinect(scene):
    _, cloud, poses, seq, points = scene
    assert len(seq) == FRAMES
    np.testing.assert_array_equal(np.asarray(seq.poses), poses[:FRAMES])
    cam = PinholeCamera.rgbd_scenes_v2().scaled(0.1)
    depth = np.asarray(seq[0].depth_m)
    assert depth.shape == (cam.height, cam.width)
    assert np.isfinite(depth).mean() > 0.5 and np.nanmax(depth) < 10.0  # metres of a room
    # the fused mapping pass lies on the cloud: its points are near cloud points (2 cm voxels, sensor noise)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(np.asarray(cloud.points)).query(points[:: max(1, len(points) // 2000)])
    assert points.shape[1] == 3 and np.median(d) < 0.03


def test_the_cloud_map_source_is_the_cloud_itself_and_an_unknown_one_names_the_field(scene):
    folder, cloud, *_ = scene
    _, pts = scene03_sequence(folder, scale=0.1, frames=1, map_source="cloud")
    np.testing.assert_array_equal(pts, np.asarray(cloud.points, dtype=np.float64))
    with pytest.raises(StudyError) as e:
        scene03_sequence(folder, scale=0.1, frames=1, map_source="mesh")
    assert e.value.field == "map_source" and "'mesh'" in str(e.value)


def test_gravity_is_a_unit_vector_down_the_first_cameras_image(scene):
    folder, _, poses, *_ = scene
    g = np.asarray(scene03_gravity(folder))
    assert np.linalg.norm(g) == pytest.approx(1.0, abs=1e-12)
    image_down = poses[0][:3, 1]  # the camera's +y axis (image rows grow downward) in the world
    assert np.degrees(np.arccos(g @ image_down)) < 45.0


def test_a_three_frame_run_is_seeded_and_records_its_scene_and_map_source(scene, tmp_path):
    *_, seq, points = scene
    model = fit_map(points, "hmgm", n_components=16, cim_mode="paper", seed=0)
    kw = dict(sequence=seq, frames=FRAMES, n_particles=20, n_pixels=64, map_source="fused-frames")
    m = scene03_run(model, "hmgm", **kw)
    assert m["frames"] == FRAMES and m["backend"] == "hmgm" and m["mode"] == "local"
    assert m["scene"] == "rgbd-scenes-v2/03" and m["map_source"] == "fused-frames" and m["cim_mode"] is None
    assert m["particles_first"] == 20 and m["pixels_mean"] == 64.0
    assert m["settings"]["gravity_world"] == pytest.approx(list(scene03_gravity()), abs=1e-12)
    assert 0 <= m["ate_rmse_m"] < 0.5  # started at the true pose: it stays near it over three frames
    again = scene03_run(model, "hmgm", **kw)
    same = [k for k in LOCAL_KEYS if k != "ms_per_frame"]
    assert {k: again.get(k) for k in same} == {k: m.get(k) for k in same}  # seeds in, same numbers out
    written = scene03_run(model, "hmgm", out_dir=tmp_path / "run", **kw)
    on_disk = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert on_disk["ate_rmse_m"] == written["ate_rmse_m"] == m["ate_rmse_m"]
    assert on_disk["map_source"] == "fused-frames"


def test_bad_arguments_exit_2_naming_the_argument(tmp_path, capsys):
    for argv, needle in (
        (["sideways", str(tmp_path)], "study"),
        (["local", str(tmp_path), "--map-source", "mesh"], "--map-source"),
        (["local", str(tmp_path), "--seeds", "x"], "--seeds"),
    ):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2 and needle in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_map_made_as_cimloc_map_makes_it_is_in_the_scenes_frame_and_the_run_uses_it_and_icp(scene):
    from cimloc.cim.modes import DEFAULT_COMPONENTS, cim_mode_of, default_components, fit_map_cloud
    from cimloc.datasets.fusion import map_cloud
    from cimloc.maps.init import surface_components

    *_, seq, points = scene
    cloud = map_cloud(points, seq.poses, voxel_m=None)  # voxelized already: only moved
    assert len(cloud) == len(points)
    np.testing.assert_allclose(
        np.linalg.norm(cloud.points - cloud.points[0], axis=1), np.linalg.norm(points - points[0], axis=1), atol=1e-9
    )  # a rigid move
    R = cloud.frame.T_map_world[:3, :3]
    np.testing.assert_allclose(R @ np.asarray(cloud.frame.gravity_world), [0.0, 0.0, -1.0], atol=1e-9)  # z up
    assert default_components("hmgm", len(cloud), 0.02) == surface_components(len(cloud), 0.02)
    assert default_components("gmm", len(cloud), 0.02) == DEFAULT_COMPONENTS
    model = fit_map_cloud(cloud, "hmgm", voxel_m=0.02, n_components=16, seed=0)
    assert cim_mode_of(model) == "banked" and model.n_components == 16  # cimloc map's default mode
    np.testing.assert_array_equal(model.T_map_world_, cloud.frame.T_map_world)
    m = scene03_run(model, "hmgm", sequence=seq, frames=FRAMES, n_particles=20, n_pixels=64)
    assert m["odometry_source"] == "icp"  # cimloc localize's default, never the ground truth
    assert m["settings"]["gravity_world"] == pytest.approx(list(cloud.frame.gravity_world), abs=1e-12)
    assert 0 <= m["ate_rmse_m"] < 0.5  # localized in the map's frame, reported in the world's
