"""``cimloc localize --rerun FILE.rrd``: the recording read back with rerun's own reader, checked against the run's
files; the ellipsoid geometry against independent derivations; bad names and aborted recordings leave nothing."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from cimloc.cli import main
from cimloc.datasets import read_tum_trajectory
from cimloc.localize.rerun_log import RerunLog, covariance_ellipsoids, map_ellipsoids
from cimloc.maps import GMM, HMGM
from cimloc.maps.hmg import gaussian_like_exponent

FRAMES, PARTICLES, COMPONENTS = 4, 30, 32


def _entities(path) -> dict[str, list[pa.RecordBatch]]:
    out: dict[str, list[pa.RecordBatch]] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def _column(batches: list[pa.RecordBatch], name: str) -> list:
    """A column over all chunks of an entity, rows ordered by the frame timeline when there is one."""
    rows = []
    for b in batches:
        frames = b.column("frame").to_pylist() if "frame" in b.schema.names else [0] * b.num_rows
        rows += list(zip(frames, b.column(name).to_pylist()))
    return [v for _, v in sorted(rows, key=lambda r: r[0])]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("rerun")
    argv = ["localize", "--dataset", "synthetic", "--frames", str(FRAMES), "--particles", str(PARTICLES)]
    argv += ["--components", str(COMPONENTS), "--pixels", "64", "-o", str(root / "run"), "--rerun", str(root / "v.rrd")]
    assert main(argv) == 0
    return root


def test_recording_holds_the_map_and_every_frame(recorded):
    ent = _entities(recorded / "v.rrd")
    for path in (
        "/world/map/means",
        "/world/map/components",
        "/world/map/samples",
        "/world/depth",
        "/world/particles",
        "/world/estimate/pose",
        "/world/estimate/covariance",
        "/world/estimate/trajectory",
        "/world/ground_truth/pose",
        "/world/ground_truth/trajectory",
        "/metrics/position_error_m",
        "/metrics/ess",
    ):
        assert path in ent, f"{path} missing from the recording; it holds {sorted(ent)}"
    # the map: static, one mean and one ellipsoid per component
    assert len(_column(ent["/world/map/means"], "Points3D:positions")[0]) == COMPONENTS
    assert len(_column(ent["/world/map/components"], "Ellipsoids3D:half_sizes")[0]) == COMPONENTS
    # frame by frame: the frame timeline runs 0..F-1, K particles with weights summing to 1
    frames = [f for b in ent["/world/particles"] for f in b.column("frame").to_pylist()]
    assert sorted(frames) == list(range(FRAMES))
    for pos, w in zip(
        _column(ent["/world/particles"], "Points3D:positions"), _column(ent["/world/particles"], "weight")
    ):
        assert len(pos) == PARTICLES and len(w) == PARTICLES
        assert np.sum(w) == pytest.approx(1.0)
    # the weights of each frame before resampling, not the uniform ones after it
    assert max(np.ptp(w) for w in _column(ent["/world/particles"], "weight")) > 1e-3
    assert all(len(d) > 100 for d in _column(ent["/world/depth"], "Points3D:positions"))


def test_recording_agrees_with_the_written_trajectories(recorded):
    ent = _entities(recorded / "v.rrd")
    t_est, T_est = read_tum_trajectory(recorded / "run" / "trajectory.tum")
    _, T_gt = read_tum_trajectory(recorded / "run" / "groundtruth.tum")
    est = np.array(_column(ent["/world/estimate/pose"], "Transform3D:translation")).reshape(FRAMES, 3)
    gt = np.array(_column(ent["/world/ground_truth/pose"], "Transform3D:translation")).reshape(FRAMES, 3)
    np.testing.assert_allclose(est, T_est[:, :3, 3], atol=2e-6)  # the TUM file holds 6 decimals
    np.testing.assert_allclose(gt, T_gt[:, :3, 3], atol=2e-6)
    err = np.array(_column(ent["/metrics/position_error_m"], "Scalars:scalars")).reshape(-1)
    np.testing.assert_allclose(err, np.linalg.norm(T_est[:, :3, 3] - T_gt[:, :3, 3], axis=1), atol=1e-5)
    times = [t for b in ent["/world/estimate/pose"] for t in b.column("time").cast(pa.int64()).to_pylist()]
    np.testing.assert_allclose(np.sort(times) * 1e-9, t_est, atol=1e-6)
    strip = _column(ent["/world/estimate/trajectory"], "LineStrips3D:strips")[-1][0]
    np.testing.assert_allclose(np.array(strip), est, atol=1e-6)


def test_covariance_ellipsoids_rebuild_the_covariance():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(20, 3, 3))
    C = A @ np.swapaxes(A, 1, 2) + 1e-3 * np.eye(3)
    half, R = covariance_ellipsoids(C, n_std=2.0)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    rebuilt = R @ (np.eye(3) * (half / 2.0)[:, None, :] ** 2) @ np.swapaxes(R, 1, 2)
    np.testing.assert_allclose(rebuilt, C, atol=1e-12)


def test_map_ellipsoids_sit_at_the_e_minus_2_level():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(600, 3)) * [0.5, 0.2, 0.1]
    hm = HMGM(8, sigma=[0.01, 0.02, 0.03], alpha=0.05, max_iter=3, random_state=0).fit(pts)
    centers, half, R = map_ellipsoids(hm)
    np.testing.assert_array_equal(centers, hm.means_)
    sig, alp = np.broadcast_to(hm.sigma_, (8, 3)), np.broadcast_to(hm.alpha_, (8, 3))
    np.testing.assert_allclose(gaussian_like_exponent(half, sig, alp), 2.0, rtol=1e-9)
    np.testing.assert_array_equal(R, np.broadcast_to(np.eye(3), (8, 3, 3)))
    gmm = GMM(4, max_iter=3, random_state=0).fit(pts)
    _, half_g, R_g = map_ellipsoids(gmm)
    # e^-2 of a Gaussian: Mahalanobis distance 2 along each principal axis
    axes = R_g * half_g[:, None, :]
    for j in range(4):
        P = np.linalg.inv(gmm.covariances_[j])
        np.testing.assert_allclose(np.einsum("ia,ij,ja->a", axes[j], P, axes[j]), 4.0, rtol=1e-9)


def test_bad_name_and_abort_leave_nothing(tmp_path, capsys):
    rc = main(["localize", "--dataset", "synthetic", "--frames", "2", "-o", str(tmp_path / "r"), "--rerun", "x.png"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "field '--rerun'" in err and "x.png" in err
    assert not (tmp_path / "r").exists()
    log = RerunLog(tmp_path / "a.rrd")
    log.abort()
    assert list(tmp_path.iterdir()) == []
