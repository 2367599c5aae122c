"""The whole particle-filter step: the paper's workload against the chip, 100 x 3072 pixels, global mode.

One step = predict (the default adaptive motion model: its velocity and matched noise), draw
the frame's non-zero pixels and back-project them (eq. 5a), move them into the world for
every particle (eq. 5b), the likelihood, the Bayesian weights, the estimate (mean, bounds,
covariance) and resampling. The CIM backend is the emulated FG-CIM array (``fgcim45``,
paper's mode, 8-bit DACs and ADC) by its lookup-table path, through the filter's fused step
(projection and table lookups in one compiled pass); the float baseline is the same step
with the float HMGM likelihood (``HMGM.log_likelihood_sum``, compiled, with spatial
culling). Map: a 256-component HMGM of the real scene 03 cloud; frames: scene 03's first
poses rendered at 640x480.

Rows:

- ``filter_step_paper_workload``: 100 particles x 185 pixels (the chip's workload), resampled
  every frame as the paper does, against the chip's 1.33 ms frame time -- a number taken
  from the paper, not measured here.  Target: at most 0.33 ms (4x faster than the chip).
  The step is the fused one (:mod:`cimloc.localize.fused_step`); the general path (the
  step piece by piece, world points written out, ``backend.log_likelihood``; same
  numbers), the per-piece times, the CPU time per step and the step's fixed cost (the
  same step on a 8x6 frame with one pixel: what is left when the kernels have no work,
  the Python and dispatch overhead) are in the params.
- ``filter_step_100x3072``: the same at 3072 pixels against the float HMGM step.  Target:
  at most 2 ms (500 frames/s).
- ``global_first_frames_{cim,hmgm}``: global localization's first frames (20,000 particles
  over the map's free space with a simulated IMU gravity prior, ``FilterConfig.for_global``
  with its default pixel budget: 32 pixels per particle, KLD-adaptive count, adaptive
  tempering, roughening), the mean time per frame over the first 4 frames from the same
  start, against the float HMGM's (the float HMGM's row: against the same frames by the
  step piece by piece).  Targets: >= 30 frames/s for the CIM path, >= 10 for the float HMGM.
  The median of three runs, interleaved with the other rows' (a drift of the machine's speed
  hits them alike), after two runs each that compile, build the tables and let the
  thread choice (:mod:`cimloc.threads`) finish its first trial at each call site: that trial
  alternates one and two threads for its first 8 calls, which is 8 frames here (a one-time
  cost of a process, like compiling, not of a frame). The second of those runs' frames are
  in the params (``start_run_per_frame_s``), and so are the calls per thread count during
  the timed runs (``thread_calls``).
  The float HMGM is at the tolerance of the maps made for localization (``HMGM.likelihood_rtol``,
  :data:`cimloc.cim.modes.MAP_LIKELIHOOD_RTOL` = 1e-6: each pixel's density at most 1e-6
  relative below the exact mixture sum, never above).
- ``global_first_frames_hmgm_exact``: the same frames with the exact sum
  (``likelihood_rtol = 0``), against the default's frames; the same target, >= 10 frames/s.

Every row carries the one-minute load average measured right after it: on a shared
machine the medians move with the load, the minima much less.
"""

from __future__ import annotations

import os
import time

import numpy as np

from benchmarks.harness import load_average, row

#: The chip's frame time at its own workload (100 particles x ~185 pixels): a number from
#: the paper (Sec. V), used as the baseline of the paper-workload row, never measured here.
PAPER_CHIP_FRAME_S = 1.33e-3

GLOBAL_PARTICLES = 20_000
GLOBAL_FRAMES = 4


_load = load_average


def _times(fn, repeats: int, warmup: int = 3) -> np.ndarray:
    from benchmarks.harness import timings

    return timings(fn, repeats, warmup)[0]


def _cpu_s(fn, repeats: int) -> float:
    """CPU seconds per call (all threads), to read beside the wall time on a shared machine."""
    from benchmarks.harness import timings

    return timings(fn, repeats, 1)[1]


def _fixed_cost(backend, cam, T0, fused: bool) -> tuple[float, float]:
    """``(min, median)`` seconds of a step of 100 particles on an 8x6 frame with one pixel.

    The kernels then have next to no work: what is left is the step's Python and dispatch
    overhead (and its small allocations), the part that does not scale with the workload.
    """
    small = cam.scaled(8 / cam.width)
    pf = _local_filter(backend, small, T0, 1, fused=fused)
    frame = np.full(small.shape, 1.5, dtype=np.float32)
    t = _times(lambda: pf.step(frame), 400, warmup=5)
    return float(t.min()), float(np.median(t))


def _setup():
    from cimloc.cim.modes import fit_map
    from cimloc.datasets import read_point_cloud, read_rgbd_scenes_poses, render_cloud_depth
    from cimloc.geometry import PinholeCamera
    from cimloc.localize.pipeline import build_backend
    from cimloc.paths import shared_data_dir

    d = shared_data_dir() / "rgbd-scenes-v2"
    cloud = read_point_cloud(d / "03_ascii.ply")
    T = read_rgbd_scenes_poses(d / "03.pose")
    cam = PinholeCamera.rgbd_scenes_v2()
    depth = render_cloud_depth(cloud, cam, T[:GLOBAL_FRAMES])
    hmgm = fit_map(cloud.points, "hmgm", n_components=256, max_iter=20, seed=0)
    backends = {name: build_backend(name, hmgm, seed=0) for name in ("cim", "hmgm")}
    return cloud, T, cam, depth, hmgm, backends


def _local_filter(backend, cam, T0, n_pixels: int, fused: bool = True):
    from cimloc.localize.filter import FilterConfig, ParticleFilter
    from cimloc.localize.initialization import local_particles

    cfg = FilterConfig.local(n_pixels).with_overrides({"resampling.ess_fraction": 1.0})  # every frame, as the paper
    pf = ParticleFilter(backend, cam, config=cfg, rng=0, fused=fused)
    pf.initialize(local_particles(100, np.random.default_rng(0), T0))
    return pf


def _step_rows(T, cam, depth, backends) -> list[dict]:
    out = []
    frame = depth[0]
    for n_pixels, name, target_s in (
        (185, "filter_step_paper_workload", 0.33e-3),
        (3072, "filter_step_100x3072", 2e-3),
    ):
        fused = _local_filter(backends["cim"], cam, T[0], n_pixels)
        general = _local_filter(backends["cim"], cam, T[0], n_pixels, fused=False)
        hmgm = _local_filter(backends["hmgm"], cam, T[0], n_pixels)
        load_start = _load()
        t_fused = _times(lambda pf=fused: pf.step(frame), 200)
        cpu_fused = _cpu_s(lambda pf=fused: pf.step(frame), 200)
        parts = {}
        for _ in range(50):
            fused.step(frame)
            for k, v in fused.info.timings_s.items():
                parts.setdefault(k, []).append(v)
        t_general = _times(lambda pf=general: pf.step(frame), 100)
        t_hmgm = _times(lambda pf=hmgm: pf.step(frame), 30)
        ours = float(np.median(t_fused))
        fixed = _fixed_cost(backends["cim"], cam, T[0], True) if n_pixels == 185 else None
        fixed_general = _fixed_cost(backends["cim"], cam, T[0], False) if n_pixels == 185 else None
        common = dict(
            particles=100,
            pixels=n_pixels,
            components=256,
            image="640x480",
            path=fused.info.path,
            motion=type(fused.motion).__name__,
            min_s=float(t_fused.min()),
            cpu_s_per_step=cpu_fused,
            frames_per_s=1.0 / ours,
            general_path_s=float(np.median(t_general)),
            general_path_min_s=float(t_general.min()),
            float_hmgm_step_s=float(np.median(t_hmgm)),
            piece_median_ms={k: float(np.median(v)) * 1e3 for k, v in parts.items()},
            load_average_start=load_start,
            load_average_1min=_load(),
            cpus=os.cpu_count(),
        )
        if fixed is not None:
            common.update(
                fixed_cost_min_s=fixed[0],
                fixed_cost_median_s=fixed[1],
                general_fixed_cost_min_s=fixed_general[0],
                general_fixed_cost_median_s=fixed_general[1],
            )
        if n_pixels == 185:
            r = row(
                name,
                ours,
                "the chip's frame time at this workload, 1.33 ms (number from the paper, not measured)",
                PAPER_CHIP_FRAME_S,
                **common,
                target="ours_s <= 0.33e-3 (4x faster than the chip)",
            )
        else:
            r = row(
                name,
                ours,
                "same step, float HMGM likelihood",
                common["float_hmgm_step_s"],
                **common,
                target=f"ours_s <= {target_s:g} (500 frames/s)",
            )
        out.append(r)
    return out


def _global_rows(cloud, T, cam, depth, hmgm, backends) -> list[dict]:
    from cimloc.localize.filter import FilterConfig, ParticleFilter
    from cimloc.localize.initialization import FreeSpace, global_particles, simulate_imu_gravity
    from cimloc.threads import pick_counts

    cfg = FilterConfig.for_global(GLOBAL_PARTICLES)
    bounds = np.stack([cloud.points.min(0), cloud.points.max(0)])
    rng = np.random.default_rng(0)
    g = simulate_imu_gravity(T[0], np.array([0.0, 1.0, 0.0]), 0.02, rng)
    start = global_particles(GLOBAL_PARTICLES, rng, FreeSpace(bounds, hmgm.means_), gravity_camera=g)

    def run(backend, fused=True):
        pf = ParticleFilter(backend, cam, config=cfg, rng=1, fused=fused)
        pf.initialize(start)
        per = np.empty(GLOBAL_FRAMES)
        cpu = np.empty(GLOBAL_FRAMES)
        kept = []
        pieces = {}
        for i in range(GLOBAL_FRAMES):
            t0, c0 = time.perf_counter(), time.process_time()
            pf.step(depth[i])
            per[i] = time.perf_counter() - t0
            cpu[i] = time.process_time() - c0
            kept.append(len(pf.particles))
            for k, v in pf.info.timings_s.items():
                pieces.setdefault(k, []).append(v)
        return per, kept, pf.info.path, pieces, cpu

    load_start = _load()
    res = {}
    default_rtol = hmgm.likelihood_rtol
    rtols = {"cim": default_rtol, "hmgm": default_rtol, "hmgm_exact": 0.0}
    names = ("cim", "hmgm", "hmgm_exact")

    def one(name):
        hmgm.likelihood_rtol = rtols[name]
        return run(backends[name.removesuffix("_exact")])

    start_runs = {}
    for name in names:
        one(name)  # compile, build the tables
        start_runs[name] = one(name)[0]  # the thread choice's first trial ends (8 calls a site)
    # the three ways' runs interleaved, so that a drift of the machine's speed hits them alike
    runs = {name: [] for name in names}
    calls = {name: {} for name in names}  # the timed runs' calls per thread count
    for _ in range(3):
        for name in names:
            calls0 = pick_counts()
            runs[name].append(one(name))
            for n, k in pick_counts().items():
                calls[name][n] = calls[name].get(n, 0) + k - calls0.get(n, 0)
    for name in names:
        per = np.array([r[0] for r in runs[name]])
        pieces = {k: float(np.median([v for r in runs[name] for v in r[3][k]])) * 1e3 for k in runs[name][0][3]}
        cpu = np.array([r[4] for r in runs[name]])
        first = runs[name][0]
        res[name] = (per, first[1], first[2], pieces, cpu, start_runs[name], calls[name])
    hmgm.likelihood_rtol = default_rtol
    out = []
    general = float(run(backends["hmgm"], fused=False)[0].mean())  # one run: a frame takes seconds
    default_s = float(np.median(res["hmgm"][0].mean(axis=1)))
    baselines = {
        "cim": ("same frames, float HMGM likelihood", default_s),
        "hmgm": ("same frames and likelihood, the step piece by piece (the general path)", general),
        "hmgm_exact": ("same frames, float HMGM likelihood at its default tolerance", default_s),
    }
    for name, fps in (("cim", 30), ("hmgm", 10), ("hmgm_exact", 10)):
        per, kept, path, pieces, cpu, start_run, calls = res[name]
        mean = float(np.median(per.mean(axis=1)))
        cpu_mean = float(np.median(cpu.mean(axis=1)))
        out.append(
            row(
                f"global_first_frames_{name}",
                mean,
                *baselines[name],
                particles=GLOBAL_PARTICLES,
                pixels_first_frame=cfg.pixels.for_particles(GLOBAL_PARTICLES),
                frames=GLOBAL_FRAMES,
                particles_after_each_frame=kept,
                per_frame_median_s=np.median(per, axis=0).tolist(),
                piece_median_ms=pieces,
                frames_per_s=1.0 / mean,
                cpu_s_per_frame=cpu_mean,
                frames_per_cpu_s=1.0 / cpu_mean,
                min_per_frame_s=per.min(axis=0).tolist(),
                start_run_per_frame_s=start_run.tolist(),
                thread_calls={str(n): k for n, k in sorted(calls.items())},
                path=path,
                load_average_start=load_start,
                load_average_1min=_load(),
                cpus=os.cpu_count(),
                likelihood_rtol=rtols[name],
                target=f"frames_per_s >= {fps}",
            )
        )
    return out


def rows() -> list[dict]:
    cloud, T, cam, depth, hmgm, backends = _setup()
    return _step_rows(T, cam, depth, backends) + _global_rows(cloud, T, cam, depth, hmgm, backends)
