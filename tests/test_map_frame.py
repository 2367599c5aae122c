"""The scene's own frame: gravity and a Manhattan frame estimated from the data, kept in the map file,
and mapping plus localization that give the same accuracy whatever rigid frame the dataset's world is in.

The estimators are checked against independent derivations (an SVD of brute-force
neighbourhoods, planes and normal families of known direction, the procedural room whose
axes and gravity are known by construction); the invariance test moves a whole procedural
dataset (mesh, cloud, trajectory) by a random rigid transform with yaw and tilt, renders,
fuses and maps it in both frames and localizes locally and globally in both.
"""

import copy
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cimloc.cim.modes import fit_map
from cimloc.cli import main
from cimloc.datasets import kinect_noise, procedural_scene, write_tum_sequence
from cimloc.datasets.fusion import fuse_map_cloud
from cimloc.datasets.normals import normal_modes, point_normals
from cimloc.datasets.scene_frame import (
    GRAVITY_AGREEMENT_DEG,
    SceneFrameError,
    camera_down_axis,
    estimate_scene_frame,
    parse_gravity,
)
from cimloc.errors import FormatError, InputError
from cimloc.fileio import load_npz, save_npz
from cimloc.geometry import PinholeCamera
from cimloc.localize.filter import FilterConfig
from cimloc.localize.initialization import FreeSpace
from cimloc.localize.metrics import position_errors
from cimloc.localize.pipeline import build_backend
from cimloc.localize.run import RunSettings, localize_sequence
from cimloc.maps import GMM, HMGM
from cimloc.studies.rotated_global import rigidly_moved

DOWN = np.array([0.0, 0.0, -1.0])  # gravity of the procedural room (z up) by construction


def _angle_deg(a, b, axial=False):
    c = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(abs(c) if axial else c, -1, 1))))


def _rigid(seed):
    rng = np.random.default_rng(seed)
    A = np.eye(4)
    # a yaw of the whole world and a tilt of 20-40 degrees: gravity is along no axis
    A[:3, :3] = Rotation.from_euler("zyx", [rng.uniform(-np.pi, np.pi), rng.uniform(0.35, 0.7), -0.4]).as_matrix()
    A[:3, 3] = rng.uniform(-5, 5, 3)
    return A


@pytest.fixture(scope="module")
def room():
    return procedural_scene(1, n_frames=45, n_points=12000, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.15))


# --------------------------------------------------------------------------- estimators


def test_point_normals_are_the_svd_of_the_nearest_neighbours():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-1, 1, (3000, 2))
    P = np.c_[xy, 0.3 * xy[:, 0] - 0.2 * xy[:, 1] + rng.normal(0, 0.002, 3000)]
    idx, n, flatness = point_normals(P, k=12)
    assert idx.size == 3000
    truth = np.array([-0.3, 0.2, 1.0])
    err = [_angle_deg(v, truth, axial=True) for v in n]
    assert np.median(err) < 2.0 and max(err) < 10.0  # 2 mm noise over neighbourhoods of ~7 cm
    assert np.median(flatness) > 0.9
    for i in (0, 17, 2999):  # brute-force neighbours and NumPy's SVD, independently of the KD-tree
        nn = np.argsort(np.linalg.norm(P - P[i], axis=1))[:12]
        q = P[nn] - P[nn].mean(axis=0)
        s = np.linalg.svd(q)[2][-1]
        assert abs(abs(s @ n[i]) - 1.0) < 1e-9
    blob = rng.normal(0, 1, (2000, 3))
    assert np.median(point_normals(blob, k=12)[2]) < 0.5  # no plane in isotropic clutter


def test_normal_modes_find_three_orthogonal_families_and_their_shares():
    rng = np.random.default_rng(1)
    R = Rotation.random(random_state=2).as_matrix()
    counts = (5000, 3000, 2000)
    normals = []
    for axis, m in zip(R.T, counts):  # the columns: three orthogonal directions
        v = axis + rng.normal(0, np.radians(3.0), (m, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        normals.append(v * rng.choice([-1.0, 1.0], (m, 1)))  # PCA normals have no sign
    n = np.concatenate(normals)
    dirs, share = normal_modes(n, np.ones(len(n)))
    assert dirs.shape == (3, 3)
    for d, axis in zip(dirs, R.T):  # largest family first
        assert _angle_deg(d, axis, axial=True) < 0.3
    # a 10-degree cone holds 1 - exp(-(10/3)^2 / 2) = 99.6 % of a 3-degree Gaussian family
    assert np.allclose(share, np.array(counts) / sum(counts) * (1 - np.exp(-((10 / 3) ** 2) / 2)), atol=0.01)


def test_gravity_from_the_planes_agrees_with_the_cameras_and_turns_with_the_world(room):
    A = _rigid(3)
    moved = rigidly_moved(room, A)
    f = estimate_scene_frame(moved.cloud.points, moved.poses)  # PCA normals, not the mesh's
    assert f.gravity_source == "planes" and "agree" in f.note
    assert _angle_deg(f.gravity_world, A[:3, :3] @ DOWN) < 0.5
    # the drone's down axis is tilted by its pitch (0.15 rad): about 8 degrees from gravity
    down, length = camera_down_axis(moved.poses)
    assert 3.0 < _angle_deg(down, f.gravity_world) < GRAVITY_AGREEMENT_DEG and length > 0.9
    # the map frame: z up, x and y along the room's walls (a signed permutation of the room's axes)
    M = f.T_map_world[:3, :3] @ A[:3, :3]
    assert np.allclose(np.abs(M), np.round(np.abs(M)), atol=0.01) and M[2, 2] > 0.9999
    assert np.allclose(f.gravity_map, DOWN, atol=1e-12)
    own = estimate_scene_frame(room.cloud.points, room.poses)
    assert np.abs(f.T_map_world @ A - own.T_map_world).max() < 1e-9  # the same frame of the room


def test_gravity_without_horizontal_planes_is_the_cameras_down_axis_and_says_why(room):
    walls = np.abs(room.cloud.normals[:, 2]) < 0.5  # the walls and furniture sides only
    f = estimate_scene_frame(room.cloud.points[walls], room.poses)
    assert f.gravity_source == "trajectory"
    assert f"within {GRAVITY_AGREEMENT_DEG:g} deg of the camera's mean down axis" in f.note
    assert np.allclose(f.gravity_world, camera_down_axis(room.poses)[0])


def test_a_tumbling_camera_needs_a_given_gravity(room):
    poses = np.repeat(np.eye(4)[None], 200, axis=0)
    poses[:, :3, :3] = Rotation.random(200, random_state=4).as_matrix()
    with pytest.raises(SceneFrameError, match="--gravity"):
        estimate_scene_frame(room.cloud.points, poses)
    g = np.array([0.1, 0.0, -1.0])
    f = estimate_scene_frame(room.cloud.points, poses, gravity=g)
    assert f.gravity_source == "given" and np.allclose(f.gravity_map, DOWN, atol=1e-12)
    assert np.allclose(f.gravity_world, g / np.linalg.norm(g))


def test_scene03_frame_from_its_own_planes_turns_with_the_world(scene03_ply):
    from cimloc.datasets import read_scene_pair

    cloud, poses = read_scene_pair(scene03_ply)
    f = estimate_scene_frame(cloud.points, poses)
    assert f.gravity_source == "planes"
    A = _rigid(5)
    g = estimate_scene_frame(cloud.points @ A[:3, :3].T + A[:3, 3], A @ poses)
    assert np.abs(g.T_map_world @ A - f.T_map_world).max() < 1e-9
    # the table tops are horizontal in the map frame: the points' normals along z
    P = cloud.points @ f.T_map_world[:3, :3].T
    _, n, w = point_normals(P)
    assert np.sum(w * (np.abs(n[:, 2]) > np.cos(np.radians(10)))) / w.sum() > 0.3


@pytest.mark.parametrize("text", ["0,0", "a,b,c", "0,0,0", "1,nan,0", "1,2,3,4"])
def test_bad_gravity_text_names_the_option(text):
    with pytest.raises(InputError, match="--gravity"):
        parse_gravity(text)


def test_gravity_text_is_a_unit_direction():
    assert np.allclose(parse_gravity("0, 2, 0"), [0, 1, 0]) and np.allclose(
        parse_gravity("1,0,-1"), [0.5**0.5, 0, -(0.5**0.5)]
    )


# --------------------------------------------------------------------------- the map file


@pytest.mark.parametrize("cls", [HMGM, GMM])
def test_the_map_file_keeps_the_frame_exactly(tmp_path, cls):
    rng = np.random.default_rng(0)
    X = rng.normal(0, 1, (400, 3))
    kw = dict(sigma=0.2, alpha=0.5) if cls is HMGM else {}
    m = cls(n_components=4, max_iter=3, random_state=0, **kw).fit(X)
    A = _rigid(7)
    m.set_frame(A, [0.0, 2.0, 0.0], "a note")
    m.save(tmp_path / "m.npz")
    back = cls.load(tmp_path / "m.npz")
    assert np.array_equal(back.T_map_world_, A) and np.array_equal(back.gravity_world_, [0.0, 1.0, 0.0])
    assert back.frame_note_ == "a note"
    # a file without the frame (written before maps had one) is in the world frame, gravity unknown
    data, meta = load_npz(tmp_path / "m.npz", kind=cls._kind, version=cls._version)
    del meta["map_frame"]
    save_npz(tmp_path / "old.npz", data, kind=meta.pop("kind"), version=meta.pop("format_version"), meta=meta)
    old = cls.load(tmp_path / "old.npz")
    assert np.array_equal(old.T_map_world_, np.eye(4)) and old.gravity_world_ is None


@pytest.mark.parametrize(
    "frame, field",
    [
        ({"T_map_world": np.diag([1.0, 1.0, -1.0, 1.0]).tolist()}, "map_frame.T_map_world"),  # a reflection
        ({"T_map_world": [[1, 0], [0, 1]]}, "map_frame.T_map_world"),
        ({"gravity_world": [0, 0, 0]}, "map_frame.gravity_world"),
        ("not an object", "map_frame"),
    ],
)
def test_a_bad_frame_in_a_map_file_names_the_file_and_field(tmp_path, frame, field):
    m = HMGM(n_components=2, sigma=0.2, alpha=0.5, max_iter=2, random_state=0).fit(
        np.random.default_rng(0).normal(size=(50, 3))
    )
    m.save(tmp_path / "m.npz")
    data, meta = load_npz(tmp_path / "m.npz", kind=HMGM._kind, version=HMGM._version)
    meta["map_frame"] = frame
    save_npz(tmp_path / "bad.npz", data, kind=meta.pop("kind"), version=meta.pop("format_version"), meta=meta)
    with pytest.raises(FormatError) as e:
        HMGM.load(tmp_path / "bad.npz")
    assert "bad.npz" in str(e.value) and field in str(e.value)


# --------------------------------------------------------------------------- the commands


@pytest.fixture(scope="module")
def tum_folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("seq") / "tum"
    scene = procedural_scene(3, n_frames=24, n_points=4000, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.1))
    write_tum_sequence(root, rigidly_moved(scene, _rigid(9)).sequence())
    return root


def _map(tum_folder, out, *extra):
    return main(
        ["-v", "map", "--dataset", str(tum_folder), "-o", str(out), "--components", "32", "--voxel-m", "0.05"]
        + ["--stride", "2", "--max-iter", "5", *extra]
    )


def test_map_estimates_gravity_stores_the_frame_and_localize_uses_it(tum_folder, tmp_path, caplog):
    assert _map(tum_folder, tmp_path / "m.npz") == 0
    assert any("map frame: gravity" in r.message and "planes" in r.message for r in caplog.records)
    m = HMGM.load(tmp_path / "m.npz")
    assert _angle_deg(m.gravity_world_, _rigid(9)[:3, :3] @ DOWN) < 2.0
    assert np.allclose(m.T_map_world_[:3, :3] @ m.gravity_world_, DOWN, atol=1e-12)
    out = tmp_path / "run"
    argv = ["localize", "--dataset", str(tum_folder), "--map", str(tmp_path / "m.npz"), "--mode", "global"]
    argv += ["--particles", "200", "--pixels", "16", "--frames", "3", "-o", str(out)]
    assert main(argv) == 0
    assert np.allclose(json.loads((out / "metrics.json").read_text())["settings"]["gravity_world"], m.gravity_world_)
    # --gravity overrides the map's, in both commands
    assert _map(tum_folder, tmp_path / "g.npz", "--gravity", "0,0,-2") == 0
    assert np.array_equal(HMGM.load(tmp_path / "g.npz").gravity_world_, DOWN)
    assert main(argv[:-1] + [str(tmp_path / "run2"), "--gravity", "1,0,0"]) == 0
    assert json.loads((tmp_path / "run2" / "metrics.json").read_text())["settings"]["gravity_world"] == [1, 0, 0]


def test_bad_gravity_and_a_map_without_one_exit_2_with_one_line(tum_folder, tmp_path, capsys):
    assert _map(tum_folder, tmp_path / "m.npz", "--gravity", "0,0") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--gravity" in err[0] and not (tmp_path / "m.npz").exists()
    old = tmp_path / "old.npz"  # fitted in the world frame, no gravity
    HMGM(n_components=8, sigma=0.01, alpha=0.05, max_iter=2, random_state=0).fit(
        np.random.default_rng(0).uniform(0, 3, (500, 3))
    ).save(old)
    argv = ["localize", "--dataset", str(tum_folder), "--map", str(old), "--mode", "global", "-o", str(tmp_path / "o")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--gravity" in err[0] and not (tmp_path / "o").exists()


# --------------------------------------------------------------------------- invariance


def _map_of(scene, map_seeds=(0, 1, 2)):
    """Fuse a scene's rendered frames in its own frame and fit one HMGM per EM seed."""
    seq = scene.sequence(noise=kinect_noise)
    mc = fuse_map_cloud(seq, voxel_m=0.03, stride=2)
    fits = [fit_map(mc.points, "hmgm", n_components=300, max_iter=30, seed=s) for s in map_seeds]
    return seq, [hm.set_frame(mc.frame.T_map_world, mc.frame.gravity_world) for hm in fits]


def _run(seq, hm, mode, seed):
    K = 100 if mode == "local" else 3000
    return localize_sequence(
        seq,
        build_backend("hmgm", hm),
        settings=RunSettings(mode=mode, n_particles=K, odometry="simulated", gravity_world=tuple(hm.gravity_world_)),
        config=FilterConfig.local(256) if mode == "local" else FilterConfig.for_global(K, 128),
        seed=seed,
        free_space=FreeSpace(hm.bounds_, hm.means_),
        frames=30 if mode == "local" else 45,
        T_map_world=hm.T_map_world_,
    )


@pytest.fixture(scope="module")
def two_worlds(room):
    A = _rigid(11)
    moved = rigidly_moved(room, A)
    return A, _map_of(room), _map_of(moved), moved.sequence(noise=kinect_noise)


def _ate(run, last=None):
    e = position_errors(run.T_est, run.T_gt)
    return float(np.sqrt(np.mean(e[-last if last else 0 :] ** 2)))


def test_mapping_and_local_tracking_give_the_same_accuracy_in_both_frames(two_worlds):
    """Each world fused and mapped on its own; the accuracy over 3 maps (EM seeds) x 2 filter seeds.

    EM's seeding draws point indices, so a few voxels more or less give another, equally
    good local optimum, and one map's ATE moves by about 1 cm with its EM seed in either
    frame; the mean over maps and filter seeds is what does not depend on the frame.
    """
    A, (seq, own), (seq_moved, moved), _ = two_worlds
    assert np.abs(moved[0].T_map_world_ @ A - own[0].T_map_world_).max() < 1e-3  # the same frame of the room
    assert abs(np.mean([m.trace_[-1] for m in own]) - np.mean([m.trace_[-1] for m in moved])) < 0.02
    ate_own = [_ate(_run(seq, m, "local", s)) for m in own for s in (0, 1)]
    ate_moved = [_ate(_run(seq_moved, m, "local", s)) for m in moved for s in (0, 1)]
    assert max(np.mean(ate_own), np.mean(ate_moved)) < 0.05, (ate_own, ate_moved)
    assert abs(np.mean(ate_own) - np.mean(ate_moved)) < 0.01, (ate_own, ate_moved)


def test_one_map_localizes_the_same_in_both_frames_local_and_global(two_worlds):
    """One map, its frame carried over (``T_map_world A^-1``): the same seeds give the same runs.

    The moved world's depth is ray cast from the moved mesh, so it differs in the last bits
    (and, where that crosses a step of the Kinect's disparity quantization, by a step); the
    particles' pose arithmetic rounds in the last bit too.  A global search that is as good in
    both frames may therefore converge a frame apart (seen: 15 and 14), not at the same frame.
    """
    A, (seq, (hm, *_)), _, seq_moved = two_worlds
    carried = copy.deepcopy(hm).set_frame(hm.T_map_world_ @ np.linalg.inv(A), A[:3, :3] @ hm.gravity_world_)
    for mode, seed in (("local", 0), ("global", 0), ("global", 3)):
        a, b = _run(seq, hm, mode, seed), _run(seq_moved, carried, mode, seed)
        assert abs(_ate(a) - _ate(b)) < 0.01, (mode, seed, _ate(a), _ate(b))
        if mode == "global":
            conv, conv_b = a.metrics()["converged_frame"], b.metrics()["converged_frame"]
            assert conv is not None and conv_b is not None and abs(conv - conv_b) <= 1, (seed, conv, conv_b)
            # tracking once converged, in both frames, within the 10 cm (measured 2026-12-25: 0.063 and
            # 0.031 m; it was under 0.06 m before this day's map component count and compiled pose arithmetic)
            assert max(_ate(a, 15), _ate(b, 15)) < 0.1
