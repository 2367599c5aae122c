"""Accuracy studies on real geometry: the scene 03 cloud along its real 861-frame trajectory.

RGB-D Scenes v2 ships the reconstructed cloud and the camera trajectory; the depth frames
are rendered from the cloud by surfel splatting with Kinect-like noise
(:func:`cimloc.studies.scenes.cloud_scene`, the sweeps' ``scene03``).  The map is fitted on
points fused from a mapping pass with its own sensor noise (``map_source="fused-frames"``,
the default, as ``cimloc map`` makes a map); ``map_source="cloud"`` is the old behaviour,
the map fitted on the very cloud the depth is rendered from (an inverse crime).  Every
run's metrics carry its ``map_source``.
:func:`scene03_sequence` builds that sequence, :func:`scene03_run` runs one configuration
(backend, CIM mode, local or global, seed) and returns its metrics, and
``python -m cimloc.studies.accuracy`` runs the study.  Runs take minutes (861 frames), so
they are not unit tests.

The measured runs of this study, and what they decided, are in docs/measurements.md
("Localization accuracy on scene 03").
"""

from __future__ import annotations

import functools
from pathlib import Path

from cimloc.localize.config import FilterConfig
from cimloc.localize.initialization import FreeSpace
from cimloc.localize.pipeline import build_backend
from cimloc.localize.run import RunSettings, localize_sequence
from cimloc.studies.scenes import MAP_SOURCES, check_map_source, cloud_scene, rgbd_scenes_cloud, scene_gravity


def scene03_sequence(
    data_dir: str | Path | None = None,
    *,
    scale: float = 0.25,
    frames: int | None = None,
    noise_seed: int = 0,
    map_source: str = MAP_SOURCES[0],
):
    """Scene 03 rendered along its trajectory with Kinect noise, and the points its map is fitted on.

    Returns ``(sequence, points (P, 3))``; the camera is the RGB-D Scenes v2 Kinect scaled
    by ``scale`` (0.25: 160x120); ``points`` come from ``map_source``
    (:mod:`cimloc.studies.scenes`: a fused mapping pass, or the cloud itself).
    """
    sd = cloud_scene(
        rgbd_scenes_cloud(3, data_dir), frames, scale, "kinect", noise_seed, name="scene03", map_source=map_source
    )
    return sd.sequence, sd.map_points


def scene03_run(
    model,
    backend: str,
    *,
    mode: str = "local",
    seed: int = 0,
    n_particles: int | None = None,
    n_pixels: int = 256,
    frames: int | None = None,
    sequence=None,
    vth_sigma_mV: float = 0.0,
    weighting: str = "bayesian",
    out_dir: str | Path | None = None,
    columns_per_component: int | None = None,
    config_overrides: dict | None = None,
    map_source: str | None = None,
    odometry: str | None = None,
    controls=None,
) -> dict:
    """One localization run on scene 03; returns the metrics (and writes the run's files to ``out_dir``).

    ``model`` is the fitted map (an HMGM for ``hmgm``/``cim``, a GMM for ``gmm``); ``cim``
    programs it in the mode it was fitted for (paper's or banked), with
    ``columns_per_component * n_components`` columns when given (else the pipeline's
    default budget): identical columns of one component average their V_TH offsets.
    ``map_source`` says how ``model`` was made (recorded in the metrics; see :func:`scene03_map`).
    ``odometry`` is the control source, default ``cimloc localize``'s
    (:func:`~cimloc.localize.odometry.default_odometry`: ICP on the depth); ``controls`` its
    increments already computed for ``sequence`` (shared by the runs of one sequence).  A
    map with a frame of its own (``T_map_world_``) is localized in it, as ``cimloc localize`` does.
    """
    from cimloc.localize.odometry import default_odometry
    from cimloc.localize.outputs import write_run

    seq = sequence if sequence is not None else scene03_sequence(frames=frames)[0]
    columns = None
    if backend == "cim" and columns_per_component is not None:
        columns = int(columns_per_component) * int(model.n_components)
    be = build_backend(backend, model, vth_sigma_mV=vth_sigma_mV, seed=seed, columns=columns)
    K = n_particles or (100 if mode == "local" else 20000)
    cfg = FilterConfig.local(n_pixels, weighting=weighting) if mode == "local" else FilterConfig.for_global(K, n_pixels)
    if config_overrides:
        cfg = cfg.with_overrides(config_overrides)
    free = FreeSpace(model.bounds_, model.means_)
    run = localize_sequence(
        seq,
        be,
        settings=RunSettings(
            mode=mode,
            n_particles=K,
            gravity_world=scene03_gravity() if model.gravity_world_ is None else tuple(model.gravity_world_),
            odometry=default_odometry() if odometry is None else odometry,
        ),
        config=cfg,
        seed=seed,
        free_space=free,
        frames=frames,
        desc=f"scene 03 {backend} {mode}",
        T_map_world=model.T_map_world_,
        controls=controls,
    )
    extra = {
        "scene": "rgbd-scenes-v2/03",
        "map_source": None if map_source is None else check_map_source(map_source),
        "cim_mode": getattr(be, "cim_mode", None),
        "vth_sigma_mV": vth_sigma_mV,
        "cim_columns": getattr(getattr(be, "array", None), "n_columns", None),
    }
    if out_dir is not None:
        return write_run(run, out_dir, metrics_extra=extra, title=f"scene 03, {backend}, {mode}")
    m = run.metrics()
    m.update(extra)
    return m


@functools.lru_cache(maxsize=2)
def scene03_gravity(data_dir: str | Path | None = None) -> tuple:
    """Gravity of scene 03's world frame (its first camera's), estimated from its cloud and trajectory."""
    from cimloc.datasets import read_scene_pair

    cloud, poses = read_scene_pair(rgbd_scenes_cloud(3, data_dir))
    return scene_gravity(cloud.points, poses)


def scene03_map(
    model: str = "hmgm",
    cim_mode: str = "banked",
    n_components: int | None = None,
    seed: int = 0,
    data_dir: str | Path | None = None,
    map_source: str = MAP_SOURCES[0],
):
    """The map of scene 03 (the mapping phase of the study), fitted on the points of ``map_source``.

    ``"fused-frames"``: a mapping pass over the trajectory fused (:func:`scene03_sequence`'s
    points); ``"cloud"``: the cloud the depth is rendered from (the old behaviour).  As
    ``cimloc map`` makes a map: fitted in the scene's own frame (gravity and the dominant
    vertical planes, :func:`cimloc.datasets.fusion.map_cloud`) with ``cimloc map``'s
    component count unless ``n_components`` says otherwise
    (:func:`cimloc.cim.modes.fit_map_cloud`).
    """
    from cimloc.cim.modes import fit_map_cloud
    from cimloc.datasets.fusion import MAP_VOXEL_M

    cloud = _scene03_map_cloud(data_dir, map_source)
    return fit_map_cloud(cloud, model, voxel_m=MAP_VOXEL_M, n_components=n_components, cim_mode=cim_mode, seed=seed)


@functools.lru_cache(maxsize=2)
def _scene03_map_cloud(data_dir, map_source: str):
    """The points of ``map_source`` moved into the scene's own frame (one mapping pass for all maps)."""
    from cimloc.datasets.fusion import map_cloud

    seq, points = scene03_sequence(data_dir, map_source=map_source)
    return map_cloud(points, seq.poses, voxel_m=None)  # the mapping pass's voxels of MAP_VOXEL_M


#: The metrics the summary keeps of a local run and of a global run.
LOCAL_KEYS = (
    "ate_rmse_m",
    "mean_position_error_m",
    "max_position_error_m",
    "mean_rotation_error_deg",
    "ms_per_frame",
    "chip",
    "cim_mode",
    "cim_columns",
    "map_source",
    "odometry_source",
)
GLOBAL_KEYS = (
    "converged_frame",
    "time_to_converge_frames",
    "time_to_converge_s",
    "recall_5cm_5deg",
    "median_position_error_m",
    "median_rotation_error_deg",
    "ate_rmse_converged_m",
    "particles_first",
    "particles_last",
    "ms_per_frame",
    "chip",
    "cim_mode",
    "map_source",
    "odometry_source",
)


def main(argv: list[str] | None = None) -> int:
    """``python -m cimloc.studies.accuracy local|global OUT [--frames F] [--seeds S]``: the scene 03 study.

    ``local``: 100 particles along all 861 frames for gmm, hmgm, cim (paper's mode) and cim
    (banked mode), both cim at sigma(V_TH) = 20 mV.  ``global``: hmgm and cim (banked mode),
    seeds 0..S-1, 60 frames.  Maps as :func:`scene03_map` (as ``cimloc map`` makes them), the
    runs with ``cimloc localize``'s default odometry (ICP on the depth), never the ground truth.
    Writes one folder per run and ``summary.json`` under OUT.
    """
    import argparse
    import json

    from cimloc.fileio import write_json
    from cimloc.localize.odometry import default_odometry, odometry_controls

    ap = argparse.ArgumentParser(prog="python -m cimloc.studies.accuracy")
    ap.add_argument("study", choices=["local", "global"])
    ap.add_argument("out", type=Path)
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--particles", type=int, default=None)
    ap.add_argument("--components", type=int, default=None, help="default: as cimloc map (scene03_map)")
    ap.add_argument("--runs", default=None, help="local: gmm,hmgm,cim-paper,cim-banked; global: hmgm,cim-banked")
    ap.add_argument("--odometry", default=None, help="control source (default: cimloc localize's, ICP)")
    ap.add_argument(
        "--map-source",
        choices=MAP_SOURCES,
        default=MAP_SOURCES[0],
        help="fused-frames (a mapping pass fused) or cloud (the old behaviour: the cloud the depth is rendered from)",
    )
    ap.add_argument(
        "--columns-per-component",
        type=int,
        default=None,
        help="cim runs: columns per map component (default: the pipeline's budget)",
    )
    a = ap.parse_args(argv)
    summary_path = a.out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    maps: dict = {}

    def record(key, metrics, keys, *label):
        # one run's metrics into summary.json (rewritten after every run) and on stdout
        summary[key] = {k: metrics.get(k) for k in keys}
        write_json(summary_path, summary)
        print(*label, summary[key], flush=True)

    def get_map(kind, cim_mode):
        key = (kind, cim_mode)
        if key not in maps:
            maps[key] = scene03_map(kind, cim_mode, n_components=a.components, map_source=a.map_source)
            print(f"map {kind} ({cim_mode}): {maps[key].n_components} components; {maps[key].frame_note_}", flush=True)
        return maps[key]

    odometry = default_odometry() if a.odometry is None else a.odometry
    if a.study == "local":
        seq, _ = scene03_sequence(frames=a.frames)
        controls = odometry_controls(odometry, seq, a.frames or len(seq))  # one pass shared by the runs
        for name in (a.runs or "gmm,hmgm,cim-paper,cim-banked").split(","):
            backend, _, cim_mode = name.partition("-")
            model = get_map("gmm" if backend == "gmm" else "hmgm", cim_mode or "banked")
            m = scene03_run(
                model,
                backend,
                mode="local",
                sequence=seq,
                frames=a.frames,
                n_particles=a.particles,
                vth_sigma_mV=20.0 if backend == "cim" else 0.0,
                out_dir=a.out / f"local-{name}",
                columns_per_component=a.columns_per_component,
                map_source=a.map_source,
                odometry=odometry,
                controls=controls,
            )
            record(f"local-{name}", m, LOCAL_KEYS, name)
    else:
        frames = a.frames or 60
        seq, _ = scene03_sequence(frames=frames)
        controls = odometry_controls(odometry, seq, frames)
        for name in (a.runs or "hmgm,cim-banked").split(","):
            backend, _, cim_mode = name.partition("-")
            model = get_map("gmm" if backend == "gmm" else "hmgm", cim_mode or "banked")
            for seed in range(a.seeds):
                if f"global-{name}-{seed}" in summary:  # a study resumed: the run is on record
                    continue
                m = scene03_run(
                    model,
                    backend,
                    mode="global",
                    sequence=seq,
                    frames=frames,
                    seed=seed,
                    n_particles=a.particles,
                    vth_sigma_mV=20.0 if backend == "cim" else 0.0,
                    columns_per_component=a.columns_per_component,
                    map_source=a.map_source,
                    odometry=odometry,
                    controls=controls,
                )
                record(f"global-{name}-{seed}", m, GLOBAL_KEYS, name, seed)
    return 0


__all__ = ["scene03_gravity", "scene03_sequence", "scene03_run", "scene03_map", "main"]

if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
