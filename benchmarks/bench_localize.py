"""The whole particle-filter step, 100 particles x 3072 pixels: CIM lookup-table likelihood vs float HMGM.

One step = predict (random walk), draw 3072 non-zero pixels of the frame and back-project
them (eq. 5a), move them into the world for every particle (eq. 5b), the likelihood,
the Bayesian weights, the estimate (mean, bounds, covariance) and systematic resampling.
Ours uses the emulated FG-CIM array (``fgcim45``, paper's mode, 8-bit DACs and ADC) by its
lookup-table path; the baseline is the same step with the direct float HMGM likelihood
(``HMGM.log_likelihood_sum``, compiled, with spatial culling).  Map: a 256-component HMGM
of the real scene 03 cloud; frame: scene 03's first pose rendered at 640x480.
Target: 200 frames/s or more (a step of at most 5 ms).
"""

from __future__ import annotations

import numpy as np

from benchmarks.harness import compare


def _setup():
    from cimloc.cim.modes import fit_map
    from cimloc.datasets import read_point_cloud, read_rgbd_scenes_poses, render_cloud_depth
    from cimloc.geometry import PinholeCamera
    from cimloc.localize.filter import FilterConfig, ParticleFilter
    from cimloc.localize.initialization import local_particles
    from cimloc.localize.pipeline import build_backend
    from cimloc.paths import shared_data_dir

    d = shared_data_dir() / "rgbd-scenes-v2"
    cloud = read_point_cloud(d / "03_ascii.ply")
    T = read_rgbd_scenes_poses(d / "03.pose")
    cam = PinholeCamera.rgbd_scenes_v2()
    depth = render_cloud_depth(cloud, cam, T[:1])[0]
    hmgm = fit_map(cloud.points, "hmgm", n_components=256, max_iter=20, seed=0)
    # resample every step, as the paper does
    cfg = FilterConfig.local(3072).with_overrides({"resampling.ess_fraction": 1.0})

    def make(name):
        be = build_backend(name, hmgm, seed=0)
        pf = ParticleFilter(be, cam, config=cfg, rng=0)
        pf.initialize(local_particles(100, np.random.default_rng(0), T[0]))
        pf.step(depth)  # first step: compile, build the lookup table
        return pf

    return make("cim"), make("hmgm"), depth


def rows() -> list[dict]:
    import numba

    cim, hmgm, depth = _setup()
    out = []
    threads = numba.get_num_threads()
    # all threads, then one: on a shared 2-core machine a parallel kernel waits for a
    # descheduled worker, so the single-threaded step can be the faster one
    for n in sorted({threads, 1}, reverse=True):
        numba.set_num_threads(n)
        try:
            r = compare(
                f"filter step 100 particles x 3072 pixels (cim LUT), {n} thread(s)",
                lambda: cim.step(depth),
                "same step, float HMGM likelihood",
                lambda: hmgm.step(depth),
                repeats=30,
                baseline_repeats=5,
                particles=100,
                pixels=3072,
                components=256,
                image="640x480",
                numba_threads=n,
                target="ours_s <= 0.005 (200 frames/s)",
            )
        finally:
            numba.set_num_threads(threads)
        r["params"]["frames_per_s"] = 1.0 / r["ours_s"]
        r["params"]["timings_ms_last_step"] = {k: v * 1e3 for k, v in cim.info.timings_s.items()}
        out.append(r)
    return out
