"""``cimloc localize``: run the particle filter on a depth sequence against a map, write results.

Writes into ``-o DIR``: ``trajectory.tum``, ``groundtruth.tum`` (TUM, full precision, for
``evo_ape`` / ``evo_rpe``), ``metrics.json`` (ATE without alignment, RPE per frame and per
metre, position and rotation errors, 5 cm / 5 deg recall, time to converge, ms per frame,
and for ``cim`` the emulated chip's frame time, power and energy), ``bounds.csv``,
``covariance.csv`` (6x6 pose covariance per frame), ``error.png`` and ``trajectory.png``
(Fig. 8-9); docs/localization-outputs.md lists every field.  ``--dataset synthetic`` uses the procedural scene
(no files needed; the map is fitted on the fly unless ``--map`` is given).
The map's frame and gravity (estimated by ``cimloc map``) come with the map file;
``--gravity X,Y,Z`` (the dataset's world frame) overrides the gravity of global mode's IMU prior.
``--rerun FILE.rrd`` records the run for the rerun viewer (``rerun FILE.rrd``: the map, each
frame's depth points, the weighted particles, the estimate with its covariance and the ground
truth); ``--rerun-spawn`` starts a viewer and streams to it live (needs ``cimloc[viz]``).
"""

from __future__ import annotations

import time
from pathlib import Path

from cimloc.errors import InputError


def register(subparsers) -> None:
    from cimloc.cim.modes import CIM_MODES, DEFAULT_COMPONENTS
    from cimloc.commands._bag_options import add_bag_options
    from cimloc.datasets.layouts import FOLDER_LAYOUTS
    from cimloc.localize.config import MODES, RESAMPLING_METHODS, WEIGHTINGS, FilterConfig
    from cimloc.localize.pipeline import BACKENDS
    from cimloc.runconfig import ConfigSpec, add_config_option

    p = subparsers.add_parser(
        "localize", help="localize a depth sequence in a map with the particle filter", description=__doc__
    )
    p.add_argument(
        "--dataset", required=True, help="dataset folder or ROS bag, or 'synthetic' for the procedural scene"
    )
    p.add_argument(
        "--format",
        choices=list(FOLDER_LAYOUTS),
        default=None,
        help="dataset layout (default: recognised from its files)",
    )
    p.add_argument("--scene", type=int, default=None, help="scene number (rgbd-scenes) or procedural scene seed")
    p.add_argument(
        "--map",
        type=Path,
        default=None,
        help="map file from cimloc map (.npz; default: fitted on the fly for synthetic)",
    )
    p.add_argument("--backend", choices=list(BACKENDS), default="hmgm", help="likelihood backend")
    p.add_argument("--preset", default="fgcim45", help="CIM hardware preset")
    p.add_argument("--vth-sigma-mv", type=float, default=0.0, help="CIM device-to-device sigma(V_TH), mV")
    p.add_argument(
        "--cim-mode",
        choices=list(CIM_MODES),
        default="banked",
        help="map widths when fitting on the fly (synthetic): banked (default) or the paper's mode",
    )
    p.add_argument(
        "--components",
        type=int,
        default=DEFAULT_COMPONENTS,
        help="components of a map fitted on the fly (synthetic without --map)",
    )
    p.add_argument("--mode", choices=list(MODES), default="local", help="local or global localization")
    p.add_argument(
        "--particles", type=int, default=None, help="particles at the start (default 100 local, 20000 global)"
    )
    p.add_argument("--pixels", type=int, default=FilterConfig().pixels.per_frame, help="depth pixels per frame")
    p.add_argument(
        "--frames", type=int, default=None, help="only the first FRAMES frames (default: all; 300 for synthetic)"
    )
    p.add_argument("--weighting", choices=list(WEIGHTINGS), default=FilterConfig().weighting.rule, help="weight update")
    p.add_argument(
        "--resampler",
        choices=list(RESAMPLING_METHODS),
        default=FilterConfig().resampling.method,
        help="resampling scheme",
    )
    p.add_argument("--kld", action="store_true", help="KLD-adaptive particle count (default in global mode)")
    p.add_argument("--recovery", action="store_true", help="random particle injection when lost")
    p.add_argument(
        "--robust",
        type=float,
        default=None,
        metavar="FRACTION",
        help="outlier-robust likelihood: mixture with a uniform of this weight",
    )
    p.add_argument(
        "--odometry",
        nargs="?",
        const="auto",
        default=None,
        metavar="SOURCE",
        help="control input u_t: icp (default: projective ICP on the depth alone, local and global), none (the "
        "motion model alone), FILE (a TUM odometry trajectory, associated by timestamp), "
        "icp-open3d (Open3D's ICP, needs cimloc[open3d]), recorded (a bag's --odometry-topic), simulated "
        "(ground truth plus noise); bare: recorded, else icp",
    )
    p.add_argument(
        "--odometry-max-gap",
        type=float,
        default=None,
        metavar="SECONDS",
        help="largest time between a depth frame and the odometry samples of FILE (default 0.02)",
    )
    p.add_argument(
        "--motion",
        choices=["adaptive", "random-walk"],
        default=None,
        help="motion model: adaptive constant velocity (default in local mode) or the paper's fixed-noise "
        "random walk (default in global mode, where the filter's mean is no pose until it converges)",
    )
    p.add_argument("--scale", type=float, default=0.25, help="image scale of the synthetic camera")
    p.add_argument(
        "--gravity",
        default=None,
        metavar="X,Y,Z",
        help="gravity direction in the dataset's world frame (default: the map's, estimated by cimloc map)",
    )
    p.add_argument("--seed", type=int, default=0, help="filter seed")
    p.add_argument("-o", "--output", required=True, type=Path, help="output folder")
    p.add_argument(
        "--rerun", type=Path, default=None, metavar="FILE.rrd", help="write a rerun recording of the run (3D view)"
    )
    p.add_argument(
        "--rerun-spawn", action="store_true", help="stream the run to a rerun viewer started for it (live 3D view)"
    )
    add_bag_options(p)
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write into a folder holding files cimloc did not write (they are kept; only cimloc's own are replaced)",
    )
    add_config_option(p, run, ConfigSpec("localize", output=lambda a: a.output / "config.toml", paths=("dataset",)))


def _check_args(args) -> None:
    if args.particles is not None and args.particles < 1:
        raise InputError(f"{args.particles}; expected a positive particle count", field="--particles")
    if args.components < 1:
        raise InputError(f"{args.components}; expected a positive number of components", field="--components")
    if args.pixels < 1:
        raise InputError(f"{args.pixels}; expected a positive pixel count", field="--pixels")
    if args.frames is not None and args.frames < 1:
        raise InputError(f"{args.frames}; expected a positive frame count", field="--frames")
    if args.robust is not None and not 0 < args.robust < 1:
        raise InputError(f"{args.robust}; expected an outlier fraction in (0, 1)", field="--robust")
    if args.vth_sigma_mv < 0:
        raise InputError(f"{args.vth_sigma_mv}; expected sigma(V_TH) >= 0 mV", field="--vth-sigma-mv")
    if args.dataset != "synthetic" and args.map is None:
        raise InputError("a map is needed for a dataset folder; make one with `cimloc map`", field="--map")
    if args.map is not None and not args.map.is_file():
        raise InputError("map file not found", path=args.map, field="--map")
    if args.dataset != "synthetic" and not Path(args.dataset).exists():
        raise InputError("dataset folder or bag not found (or pass 'synthetic')", path=args.dataset, field="--dataset")
    if args.rerun is not None and args.rerun.suffix != ".rrd":
        raise InputError("expected an .rrd file name", path=args.rerun, field="--rerun")
    if not args.scale > 0:
        raise InputError(f"{args.scale}; expected a positive image scale", field="--scale")
    _check_odometry(args)
    from cimloc.outdirs import check_output_dir

    check_output_dir(args.output, overwrite=args.overwrite)  # before the run, not after it


def _check_odometry(args) -> None:
    from cimloc.localize.odometry import SOURCES, default_odometry

    if args.odometry is None:  # ICP on the depth: its increments move every particle in its own frame
        args.odometry = default_odometry()
    if args.odometry not in SOURCES and not Path(args.odometry).is_file():
        raise InputError(
            f"odometry file not found (or one of {', '.join(SOURCES)})", path=args.odometry, field="--odometry"
        )
    if args.odometry_max_gap is not None and not args.odometry_max_gap > 0:
        raise InputError(f"{args.odometry_max_gap}; expected a positive time in seconds", field="--odometry-max-gap")
    if args.odometry == "icp-open3d":
        from cimloc.datasets.rendering import open3d_available

        if not open3d_available():
            raise InputError("--odometry icp-open3d needs Open3D: pip install 'cimloc[open3d]'", field="--odometry")


def open_input(args):
    """The sequence, its layout name and (for synthetic) the cloud to fit a map on."""
    from cimloc.datasets import kinect_noise, open_sequence, procedural_scene
    from cimloc.datasets.layouts import detect_layout

    if args.dataset == "synthetic":
        seed = 0 if args.scene is None else args.scene
        frames = args.frames or 300
        scene = procedural_scene(seed, n_frames=max(frames, 2))
        scene = _with_camera(scene, scene.camera.scaled(args.scale))
        return scene.sequence(noise=kinect_noise, seed=seed), "synthetic", scene.cloud
    from cimloc.commands._bag_options import bag_options

    kw = {} if args.scene is None else {"scene": args.scene}
    kw.update(bag_options(args, args.dataset))
    seq = open_sequence(args.dataset, args.format, **kw)
    fmt = args.format or detect_layout(args.dataset)
    return seq, fmt, None


def _fit_synthetic_map(args, seq, cloud, gravity):
    """The map of the procedural scene, fitted on its cloud in the scene's own frame (as cimloc map does)."""
    from cimloc.cim.modes import fit_map
    from cimloc.datasets.scene_frame import estimate_scene_frame

    frame = estimate_scene_frame(cloud.points, seq.poses, gravity=gravity, normals=cloud.normals)
    R, t = frame.T_map_world[:3, :3], frame.T_map_world[:3, 3]
    kind = "gmm" if args.backend == "gmm" else "hmgm"
    model = fit_map(
        cloud.points @ R.T + t,
        kind,
        n_components=args.components,
        cim_mode=args.cim_mode,
        seed=0,
        desc="fitting the map",
    )
    return model.set_frame(frame.T_map_world, frame.gravity_world, frame.note)


def _with_camera(scene, camera):
    from dataclasses import replace

    return replace(scene, camera=camera)


def _rerun_view(args, seq, model, settings):
    """The rerun log of ``--rerun FILE.rrd`` / ``--rerun-spawn`` with the map logged, or a null context."""
    import contextlib

    if args.rerun is None and not args.rerun_spawn:
        return contextlib.nullcontext()
    from cimloc.localize.rerun_log import RerunLog

    view = RerunLog(args.rerun, spawn=args.rerun_spawn, camera=seq.camera, gravity_world=settings.gravity_world)
    try:
        view.log_map(model, seed=args.seed)
    except BaseException:
        view.abort()
        raise
    return view


def run(args) -> int:
    from cimloc.localize.backends import RobustLikelihood
    from cimloc.localize.config import FilterConfig
    from cimloc.localize.initialization import FreeSpace
    from cimloc.localize.outputs import write_run
    from cimloc.localize.pipeline import build_backend, load_map
    from cimloc.localize.run import RunSettings, localize_sequence
    from cimloc.resources import check_memory, filter_bytes

    _check_args(args)
    t0 = time.perf_counter()
    global_mode = args.mode == "global"
    K = args.particles or (20000 if global_mode else 100)
    common = dict(weighting=args.weighting, resampler=args.resampler, recovery=args.recovery)
    if global_mode:
        config = FilterConfig.for_global(K, args.pixels, **common)
    else:
        config = FilterConfig.local(args.pixels, kld=args.kld, **common)
    check_memory(
        filter_bytes(K, config.pixels.for_particles(K)),
        f"{K} particles x {config.pixels.for_particles(K)} pixels",
        field="--particles",
    )
    from cimloc.datasets.scene_frame import parse_gravity

    gravity = None if args.gravity is None else parse_gravity(args.gravity)
    model = None if args.map is None else load_map(args.map)  # fail on a bad map before any work
    seq, fmt, cloud = open_input(args)
    if model is None:
        model = _fit_synthetic_map(args, seq, cloud, gravity)
    if gravity is None:
        gravity = model.gravity_world_
    backend = build_backend(args.backend, model, preset=args.preset, vth_sigma_mV=args.vth_sigma_mv, seed=args.seed)
    free = FreeSpace(model.bounds_, model.means_)
    if args.robust is not None:
        backend = RobustLikelihood(backend, args.robust, free.volume_m3)
    if gravity is None and (global_mode or args.recovery):
        raise InputError(
            "the map holds no gravity direction (it was not made by cimloc map); pass --gravity X,Y,Z",
            path=args.map,
            field="--gravity",
        )
    odo = {} if args.odometry_max_gap is None else {"odometry_max_gap_s": args.odometry_max_gap}
    settings = RunSettings(
        mode=args.mode,
        n_particles=K,
        gravity_world=None if gravity is None else tuple(float(v) for v in gravity),
        odometry=args.odometry,
        motion=args.motion,
        **odo,
    )
    with _rerun_view(args, seq, model, settings) as view:
        run_ = localize_sequence(
            seq,
            backend,
            settings=settings,
            config=config,
            seed=args.seed,
            free_space=free,
            frames=args.frames,
            desc=f"localize ({args.backend})",
            on_frame=None if view is None else view.on_frame,
            T_map_world=model.T_map_world_,
        )
    extra = {"dataset": str(args.dataset), "format": fmt, "map": None if args.map is None else str(args.map)}
    if getattr(backend, "cim_mode", None):
        extra["cim_mode"] = backend.cim_mode
        extra["vth_sigma_mV"] = args.vth_sigma_mv
    m = write_run(run_, args.output, metrics_extra=extra, overwrite=args.overwrite)
    conv = m.get("converged_frame")
    ate = m.get("ate_rmse_m")
    print(
        f"localize: {args.backend}, {args.mode}, {run_.settings['motion']} motion, odometry {m['odometry_source']}, "
        f"{len(run_.timestamps)} frames, ATE "
        f"{'n/a' if ate is None else f'{ate:.3f} m'}, converged at frame {conv}, "
        f"{m['ms_per_frame']:.1f} ms/frame, {time.perf_counter() - t0:.1f} s -> {args.output}"
    )
    return 0


__all__ = ["register", "run"]
