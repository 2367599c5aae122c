"""Motion-model study: local tracking with defaults and without ground-truth odometry, slow to fast.

Two families of sequences, each localized with 100 particles in local mode by gmm, hmgm and
cim (sigma(V_TH) = 20 mV), both on the HMGM fitted in ``cimloc map``'s default mode (banked;
``hmgm-paper``, ``cim-paper``: on the paper's mode map instead, :data:`ROWS`), the default motion
model (or ``--motion``) and the default odometry of ``cimloc localize``
(:func:`cimloc.localize.odometry.default_odometry`: the compiled ICP on the depth;
``--odometry none|icp`` picks one), never the ground truth:

- scene 03 of RGB-D Scenes v2 at trajectory strides 1-4 (every ``stride``-th pose; the
  per-frame motion is in docs/measurements.md).  Depth is splatted from
  the dataset's cloud with Kinect noise; the map is fitted on a cloud *fused from a mapping
  pass* over the same poses (every 4th frame, 2 cm voxels, its own noise draw), as
  ``cimloc map`` does, not on the cloud the frames come from;
- procedural drone flights (:func:`cimloc.datasets.procedural_scene`, mean speed 0.6 m/s at
  30 frames/s) replayed at a lower frame rate so that the mean speed per 30 Hz-equivalent is
  0.3-2 m/s (``fps = 30 * 0.6 / speed``); depth ray cast from the room's mesh, map fused from
  a mapping pass along the same route.

A mapping pass renders the poses again with sensor noise of its own
(:data:`cimloc.studies.scenes.MAP_NOISE_SEED_OFFSET` added to the noise seed), so that no
tracked frame's noise is in its map.  The scene 03 map is fused from every 4th of the poses
the runs cover (the first ``max(strides) * frames``).

``python -m cimloc.studies.motion_study OUT [--frames F] [--strides 1,2,3,4] [--speeds ...]``
writes ``summary.json`` (one row per run: sequence, stride or speed, backend, ATE, target, met)
and prints the table.  Runs take minutes; they are not unit tests.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cimloc.studies.scenes import MAP_NOISE_SEED_OFFSET

#: The issue's local-mode targets (ATE RMSE, m) per backend.
TARGETS_M = {"gmm": 0.05, "hmgm": 0.05, "cim": 0.08}
#: Mean speed of the procedural flights at 30 frames/s (m/s), :func:`cimloc.datasets.procedural_scene`.
FLIGHT_MEAN_SPEED = 0.6


def scene03_strided(stride: int, frames: int | None, *, scale: float = 0.25, noise_seed: int = 0, data_dir=None):
    """Scene 03 rendered along every ``stride``-th pose of its trajectory (first ``frames``)."""
    from cimloc import datasets as ds
    from cimloc.geometry import PinholeCamera
    from cimloc.studies.scenes import rgbd_scenes_cloud

    cloud, poses = ds.read_scene_pair(rgbd_scenes_cloud(3, data_dir))
    poses = poses[:: int(stride)]
    F = len(poses) if frames is None else min(int(frames), len(poses))
    cam = PinholeCamera.rgbd_scenes_v2().scaled(scale)
    splat = ds.SurfelSplatter(cloud, cam)
    return ds.RenderedSequence(
        cam,
        ds.frame_timestamps(F),
        poses[:F],
        splat.render,
        noise=ds.kinect_noise,
        seed=noise_seed,
    )


def flight(speed: float, frames: int, *, seed: int = 0, scale: float = 0.25, noise_seed: int = 0):
    """The procedural flight of ``seed`` sampled so that its mean speed per 1/30 s frame step is ``speed`` m/s."""
    from cimloc import datasets as ds
    from cimloc.geometry import PinholeCamera

    fps = 30.0 * FLIGHT_MEAN_SPEED / float(speed)
    scene = ds.procedural_scene(
        seed, n_frames=max(int(frames), 2), fps=fps, camera=PinholeCamera.rgbd_scenes_v2().scaled(scale)
    )
    return scene.sequence(noise=ds.kinect_noise, seed=noise_seed)


#: The maps :func:`fused_maps` can fit.
MAP_KINDS = ("gmm", "hmgm", "hmgm-paper")


def fused_maps(sequence, n_components: int | None = None, *, seed: int = 0, kinds=MAP_KINDS) -> dict:
    """The maps ``kinds`` of one scene as ``cimloc map`` makes them from ``sequence`` (every 4th
    frame fused in the scene's own frame, :func:`~cimloc.cim.modes.fit_map_cloud`): of
    :data:`MAP_KINDS`, gmm, hmgm (banked, ``cimloc map``'s default mode) and hmgm-paper (the
    paper's mode); ``n_components`` defaults to ``cimloc map``'s count
    (:func:`~cimloc.cim.modes.default_components`)."""
    from cimloc.cim.modes import fit_map_cloud
    from cimloc.datasets.fusion import MAP_VOXEL_M, fuse_map_cloud

    cloud = fuse_map_cloud(sequence, voxel_m=MAP_VOXEL_M, frame_step=4)
    kw = {"voxel_m": MAP_VOXEL_M, "n_components": n_components, "seed": seed}
    how = {"gmm": ("gmm", "paper"), "hmgm": ("hmgm", "banked"), "hmgm-paper": ("hmgm", "paper")}
    return {k: fit_map_cloud(cloud, how[k][0], cim_mode=how[k][1], **kw) for k in kinds}


#: Rows of the study: backend name -> (map of :func:`fused_maps`, likelihood backend, label).
ROWS = {
    "gmm": ("gmm", "gmm", "gmm"),
    "hmgm": ("hmgm", "hmgm", "hmgm (banked map)"),
    "hmgm-paper": ("hmgm-paper", "hmgm", "hmgm (paper's mode map)"),
    "cim": ("hmgm", "cim", "cim (banked, 20 mV)"),
    "cim-paper": ("hmgm-paper", "cim", "cim (paper's mode, 20 mV)"),
}


def run_one(
    sequence, model, backend: str, *, seed: int = 0, motion: str = "adaptive", frames=None, controls=None
) -> dict:
    """One local run with the defaults (100 particles; no odometry, or ``controls`` from ``odometry_controls``)."""
    from cimloc.localize.filter import FilterConfig
    from cimloc.localize.initialization import FreeSpace
    from cimloc.localize.pipeline import build_backend
    from cimloc.localize.run import RunSettings, localize_sequence

    be = build_backend(backend, model, vth_sigma_mV=20.0 if backend == "cim" else 0.0, seed=seed)
    run = localize_sequence(
        sequence,
        be,
        settings=RunSettings(
            mode="local", n_particles=100, motion=motion, odometry="none" if controls is None else "icp"
        ),
        config=FilterConfig.local(),
        seed=seed,
        free_space=FreeSpace(model.bounds_, model.means_),
        frames=frames,
        desc=f"{backend}",
        controls=controls,
        T_map_world=model.T_map_world_,
    )
    return run.metrics()


def motion_study(
    out: str | Path,
    *,
    frames: int = 100,
    strides=(1, 2, 3, 4),
    speeds=(0.3, 1.0, 2.0),
    backends=("gmm", "hmgm", "cim"),
    n_components: int | None = None,
    motion: str = "adaptive",
    seed: int = 0,
    data_dir=None,
    odometry: str | None = None,
) -> list[dict]:
    """Run the study (see the module docstring); writes ``OUT/summary.json`` and returns its rows.

    ``odometry``: ``"none"``, ``"icp"`` (one ICP pass per sequence, shared by its runs) or
    None for :func:`~cimloc.localize.odometry.default_odometry`.
    """
    from cimloc.fileio import write_json
    from cimloc.localize.odometry import default_odometry, odometry_controls

    odometry = default_odometry() if odometry is None else odometry

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    kinds = sorted({ROWS[b][0] for b in backends})  # only the maps the rows use

    def record(seq_name, knob, seq, maps):
        steps = np.asarray(seq.poses, dtype=np.float64)
        step_m = float(np.mean(np.linalg.norm(np.diff(steps[:, :3, 3], axis=0), axis=1))) if len(steps) > 1 else 0.0
        ctl = None if odometry == "none" else odometry_controls(odometry, seq, len(seq), seed=seed)
        for b in backends:
            map_key, backend, label = ROWS[b]
            m = run_one(seq, maps[map_key], backend, seed=seed, motion=motion, controls=ctl)
            ate = m.get("ate_rmse_m")
            row = {
                "sequence": seq_name,
                **knob,
                "frames": len(seq),
                "step_cm_mean": 100 * step_m,
                "backend": label,
                "motion": motion,
                "odometry_source": m.get("odometry_source"),
                "ate_m": ate,
                "target_m": TARGETS_M[b.partition("-")[0]],
                "met": bool(ate is not None and ate <= TARGETS_M[b.partition("-")[0]]),
            }
            rows.append(row)
            write_json(out / "summary.json", rows)
            print(_row_text(row), flush=True)

    if strides:
        # the map from a mapping pass over the poses the runs cover (every 4th of the first
        # max(strides) * frames) with sensor noise of its own, not the tracked frames' draw
        n_map = None if frames is None else max(strides) * frames
        mapping = scene03_strided(1, n_map, noise_seed=MAP_NOISE_SEED_OFFSET, data_dir=data_dir)
        maps = fused_maps(mapping, n_components, seed=seed, kinds=kinds)
        for s in strides:
            seq = scene03_strided(s, frames, data_dir=data_dir)
            record("scene03", {"stride": int(s)}, seq, maps)
    for v in speeds:
        seq = flight(v, frames or 300, seed=seed)
        mapping = flight(v, frames or 300, seed=seed, noise_seed=MAP_NOISE_SEED_OFFSET)  # the same route, own noise
        maps = fused_maps(mapping, n_components, seed=seed, kinds=kinds)
        record("procedural", {"speed_m_s": float(v)}, seq, maps)
    return rows


def _row_text(r: dict) -> str:
    knob = f"stride {r['stride']}" if "stride" in r else f"{r['speed_m_s']:.1f} m/s"
    ate = "n/a" if r["ate_m"] is None else f"{r['ate_m']:.3f}"
    return (
        f"| {r['sequence']} | {knob} ({r['step_cm_mean']:.1f} cm/frame) | {r['backend']} | {ate} | "
        f"<= {r['target_m']:.2f} | {'yes' if r['met'] else 'no'} |"
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m cimloc.studies.motion_study OUT [options]``: run the study and print its table."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m cimloc.studies.motion_study")
    ap.add_argument("out", type=Path)
    ap.add_argument("--frames", type=int, default=100, help="frames per run (0: scene 03's whole trajectory)")
    ap.add_argument("--strides", default="1,2,3,4")
    ap.add_argument("--speeds", default="0.3,1.0,2.0")
    ap.add_argument("--backends", default="gmm,hmgm,cim")
    ap.add_argument("--components", type=int, default=None, help="default: as cimloc map")
    ap.add_argument("--motion", default="adaptive", choices=["adaptive", "random-walk"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--odometry", default=None, choices=["none", "icp"], help="default: cimloc localize's")
    a = ap.parse_args(argv)
    unknown = sorted(set(a.backends.split(",")) - set(ROWS))
    if unknown:
        ap.error(f"--backends: unknown {unknown}; expected some of {sorted(ROWS)}")
    motion_study(
        a.out,
        frames=a.frames or None,
        strides=tuple(int(s) for s in a.strides.split(",") if s),
        speeds=tuple(float(v) for v in a.speeds.split(",") if v),
        backends=tuple(a.backends.split(",")),
        n_components=a.components,
        motion=a.motion,
        seed=a.seed,
        odometry=a.odometry,
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
