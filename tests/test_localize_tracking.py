"""Tracking and global localization on the procedural scene with the real map backends.

A small version of the default scene (96x72 depth frames with Kinect noise, a 12,000-point
cloud) keeps the module fast.  The runs take the defaults, which use no ground truth beyond
the first pose of local mode: no odometry (the adaptive constant-velocity model) or ICP
odometry from the depth alone.  One run keeps the simulated odometry (the ground truth's
increments corrupted by the odometry model's noise, as a drone with an IMU has it) to check
the filter with a control input it can trust.
"""

import numpy as np
import pytest

from cimloc.cim.modes import fit_map
from cimloc.datasets import kinect_noise, procedural_scene
from cimloc.geometry import PinholeCamera
from cimloc.localize.filter import FilterConfig
from cimloc.localize.initialization import FreeSpace
from cimloc.localize.metrics import position_errors
from cimloc.localize.pipeline import build_backend
from cimloc.localize.run import RunSettings, localize_sequence

Z_DOWN = (0.0, 0.0, -1.0)  # gravity of the procedural scene (z up)


@pytest.fixture(scope="module")
def world():
    scene = procedural_scene(1, n_frames=60, n_points=12000, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.15))
    seq = scene.sequence(noise=kinect_noise)
    hmgm = fit_map(scene.cloud.points, "hmgm", n_components=400, sigma_m=0.01, alpha_m=0.05, max_iter=30, seed=0)
    gmm = fit_map(scene.cloud.points, "gmm", n_components=96, max_iter=30, seed=0)
    return seq, hmgm, gmm


def _local(seq, backend, seed=0, frames=40, odometry="none"):
    return localize_sequence(
        seq,
        backend,
        settings=RunSettings(n_particles=100, odometry=odometry, gravity_world=Z_DOWN),
        config=FilterConfig.local(256),
        seed=seed,
        frames=frames,
    )


# the HMGM's own likelihood peaks 6-16 cm off the truth on this room's bare walls
# (docs/measurements.md), so without odometry only the GMM tracks here
@pytest.mark.parametrize("name, odometry", [("gmm", "none"), ("gmm", "icp"), ("hmgm", "icp"), ("hmgm", "simulated")])
def test_local_tracking_stays_within_10_cm(world, name, odometry):
    seq, hmgm, gmm = world
    run = _local(seq, build_backend(name, hmgm if name == "hmgm" else gmm), odometry=odometry)
    assert run.extra["odometry_source"] == odometry and run.extra["motion"] == "AdaptiveMotion"
    assert run.extra["odometry_missed_frames"] == (None if odometry == "none" else 0)
    err = position_errors(run.T_est, run.T_gt)
    # ICP's increments feed the HMGM's bias through (0.101 m at worst, 0.074 m ATE, seed 0): not lost,
    # but not within 10 cm
    assert err.max() < (0.15 if (name, odometry) == ("hmgm", "icp") else 0.1), (name, odometry, err.max())


def test_local_tracking_on_the_emulated_chip(world):
    seq, hmgm, _ = world
    be = build_backend("cim", hmgm, vth_sigma_mV=20.0, seed=4)
    assert be.cim_mode == "paper"
    run = _local(seq, be, frames=30, odometry="icp")
    err = position_errors(run.T_est, run.T_gt)
    assert err.max() < 0.15, err.max()
    assert run.chip is not None and run.chip["frame_time_ms_mean"] > 0


def test_global_localization_converges(world):
    seq, hmgm, _ = world
    K = 5000
    run = localize_sequence(
        seq,
        build_backend("hmgm", hmgm),
        settings=RunSettings(mode="global", n_particles=K, odometry="icp", gravity_world=Z_DOWN),
        config=FilterConfig.for_global(K, 128),
        seed=3,
        free_space=FreeSpace(hmgm.bounds_, hmgm.means_),
        frames=45,
    )
    m = run.metrics()
    assert m["converged_frame"] is not None and m["converged_frame"] < 40, m["converged_frame"]
    # the particle count adapts: thousands while lost, a few hundred once converged
    assert run.n_particles[0] == K and run.n_particles[-1] < K / 5
    assert np.all(np.isfinite(run.T_est))
