"""``cimloc demo``: the end-to-end demonstration on the embedded procedural scene, as a list of stages.

Each stage is a function ``stage(ctx) -> list[(label, value)]`` that reads and extends the
shared context ``ctx`` (a dict) and returns rows for the summary table:

scene -> render (the tracked frames, and a mapping pass: the same flight with sensor noise of
its own) -> write (TUM sequence, cloud, mesh) -> map (as ``cimloc map`` makes it: the mapping
pass's frames fused in the scene's own frame; HMGMs in the paper's and the banked mode and the
GMM baseline) -> card (the shipped FreePDK45 device card) ->
array (the HMGM programmed onto the emulated ``fgcim45`` array with sigma(V_TH) = 20 mV) ->
localize (local and global runs for gmm, hmgm and cim, each written under
``localize/<backend>-<mode>/`` with trajectories, metrics and Fig. 8-9 plots; the hmgm local
run also as ``localize/hmgm-local.rrd`` for the rerun viewer) and a ``metrics.json`` with
every run side by side.

No run uses the ground truth beyond the first pose of the local runs: the control input is
frame-to-frame ICP odometry from the depth alone, with
the motion model's default (:func:`demo_odometry`; the procedural flight moves up to 3 cm and
2 degrees per frame, often sideways along a blank wall, where a motion model alone loses
track).  Each row of the table names the odometry source and motion model it ran with.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

Stage = Callable[[dict], list]


def stage_scene(ctx: dict) -> list:
    """Build the procedural room, furniture, map cloud and flight from the seed."""
    from cimloc.datasets import procedural_scene
    from cimloc.geometry import PinholeCamera

    camera = PinholeCamera.rgbd_scenes_v2().scaled(ctx["scale"])
    scene = procedural_scene(ctx["seed"], n_frames=max(ctx["frames"], 2), camera=camera)
    ctx["scene"] = scene
    L, W, H = scene.room_size
    sp = scene.speeds()
    labels = [o.label for o in scene.objects]
    return [
        ("room (m)", f"{L:.2f} x {W:.2f} x {H:.2f}"),
        ("objects", f"{len(labels)}: " + ", ".join(sorted(set(labels)))),
        ("mesh", f"{scene.mesh.vertices.shape[0]} vertices, {scene.mesh.triangles.shape[0]} triangles"),
        ("map cloud", f"{len(scene.cloud)} points with normals"),
        ("flight", f"{len(scene.timestamps)} frames, {scene.timestamps[-1]:.1f} s, {sp.min():.2f}-{sp.max():.2f} m/s"),
    ]


def stage_render(ctx: dict) -> list:
    """Ray-cast the depth frames along the flight."""
    import numpy as np

    from cimloc.datasets import MemorySequence, kinect_noise, render_mesh_depth
    from cimloc.datasets.errors import DatasetError
    from cimloc.progress import progress
    from cimloc.studies.scenes import MAP_NOISE_SEED_OFFSET

    scene = ctx["scene"]
    T = scene.poses[: ctx["frames"]]
    batches = progress(range(0, T.shape[0], 16), desc="rendering")
    clean = np.concatenate([render_mesh_depth(scene.mesh, scene.camera, T[s : s + 16]) for s in batches])

    def noisy(seed):  # the tracked frames (the seed), the mapping pass (its own noise: none of theirs in the map)
        depths = np.stack([kinect_noise(d, np.random.default_rng([seed, i])) for i, d in enumerate(clean)])
        return depths, MemorySequence(scene.camera, scene.timestamps[: T.shape[0]], T, depths)

    depths, ctx["sequence"] = noisy(ctx["seed"])
    ctx["mapping"] = noisy(ctx["seed"] + MAP_NOISE_SEED_OFFSET)[1]
    valid = depths > 0
    if not valid.any():
        raise DatasetError("no rendered pixel hit a surface", field="render")
    return [
        ("frames rendered", f"{depths.shape[0]} at {scene.camera.width}x{scene.camera.height}"),
        ("valid pixels", f"{valid.mean():.1%}"),
        (
            "depth range (m)",
            f"{depths[valid].min():.2f} - {depths[valid].max():.2f} (median {np.median(depths[valid]):.2f})",
        ),
    ]


def stage_write(ctx: dict) -> list:
    """Write the TUM-layout sequence, the map cloud and the mesh under the output folder."""
    from cimloc.datasets import write_mesh_ply, write_ply, write_tum_sequence

    out: Path = ctx["out"]
    scene = ctx["scene"]
    write_tum_sequence(out / "sequence", ctx["sequence"])
    write_ply(out / "scene_cloud.ply", scene.cloud)
    write_mesh_ply(out / "scene_mesh.ply", scene.mesh)
    return [("written", f"{out}/sequence (TUM layout), scene_cloud.ply, scene_mesh.ply")]


#: How the banked mode's HMGM widths were chosen (the summary's words).
_BANKED = "device card over one tile's DAC scale: the banked mode"
#: Particles of the local runs and at the start of the global ones.
DEMO_LOCAL_PARTICLES = 100
DEMO_GLOBAL_PARTICLES = 5000
#: Device-to-device sigma(V_TH) of the demo's array (the paper finds < 20 mV tolerable, Fig. 11).
DEMO_VTH_SIGMA_MV = 20.0
#: Pixels per frame of the local runs and of the global runs once their particle set has
#: shrunk (the global runs start with ``n_pixels // 8`` per particle, see
#: ``FilterConfig.for_global``); docs/measurements.md says why 256.
DEMO_PIXELS = 256


def stage_map(ctx: dict) -> list:
    """Make the maps as ``cimloc map`` does, from the mapping pass's frames (the flight rendered
    with sensor noise of its own) fused with their poses in the scene's own frame: HMGM in the
    paper's mode (widths in metres), HMGM in the banked mode (the device card's widths over one
    tile's DAC scale) and the GMM baseline."""
    import numpy as np

    from cimloc.cim.modes import fit_map_cloud
    from cimloc.datasets.fusion import MAP_VOXEL_M, fuse_map_cloud

    cloud = fuse_map_cloud(ctx["mapping"], voxel_m=MAP_VOXEL_M)
    rows = [("map frame", f"{len(cloud)} fused points of {MAP_VOXEL_M * 100:.0f} cm; {cloud.frame.note}")]
    for key, kind, mode, m in (
        ("hmgm", "hmgm", "paper", ctx["hmgm_components"]),
        ("hmgm_banked", "hmgm", "banked", ctx["hmgm_components"]),
        ("gmm", "gmm", None, ctx["gmm_components"]),
    ):
        t0 = time.perf_counter()
        model = fit_map_cloud(
            cloud,
            kind,
            voxel_m=MAP_VOXEL_M,
            n_components=m,
            cim_mode=mode or "paper",
            max_iter=30,
            seed=ctx["seed"],
            desc=f"fitting the {key}",
        )
        ctx[key] = model
        model.save(ctx["out"] / f"map_{key}.npz")
        if kind == "hmgm":
            how = "chosen in metres: the paper's mode" if mode == "paper" else _BANKED
            extra = f", sigma {np.mean(model.sigma_) * 100:.1f} cm, alpha {np.mean(model.alpha_) * 100:.1f} cm ({how})"
        else:
            extra = ", full covariance"
        took = f"{model.n_iter_} EM iterations, {time.perf_counter() - t0:.1f} s"
        rows.append(
            (f"{key} map", f"{model.n_components} components{extra}, model score {model.trace_[-1]:.2f}, {took}")
        )
    return rows


def stage_card(ctx: dict) -> list:
    """Load the shipped device card (FreePDK45, nominal corner, made by ``cimloc characterize``)."""
    from cimloc.cim import load_preset
    from cimloc.device.card import load_card

    card = load_card(load_preset("fgcim45").device_card)
    ctx["card"] = card
    return [
        (
            "device card",
            f"FreePDK45 nom: VDD {card.vdd_V:.2f} V, I0 {card.i0_A * 1e6:.2f} uA, sigma "
            f"{card.sigma_V * 1e3:.1f} mV, alpha {card.alpha_V:.3f} V, settle {card.settle_ns:.1f} ns",
        )
    ]


def stage_array(ctx: dict) -> list:
    """Program both HMGMs onto the emulated fgcim45 array (paper's mode, banked mode), sigma(V_TH) = 20 mV."""
    from cimloc.localize.pipeline import build_backend

    rows = []
    for key, src in (("cim-paper", "hmgm"), ("cim-banked", "hmgm_banked")):
        be = build_backend("cim", ctx[src], vth_sigma_mV=DEMO_VTH_SIGMA_MV, seed=ctx["seed"])
        ctx[key] = be
        a = be.array
        built = a.build_tables()
        rows.append(
            (
                f"array ({be.cim_mode})",
                f"fgcim45, {a.n_columns} columns in {a.n_banks} bank(s), "
                f"{a.config.dac.bits}-bit DACs, {a.config.adc.bits}-bit log-ADC, "
                f"sigma(V_TH) {DEMO_VTH_SIGMA_MV:.0f} mV, {built} lookup table(s)",
            )
        )
    return rows


def demo_odometry() -> str:
    """The demo's odometry source: local tracking's default, ICP on the depth frames.

    The runs' motion model is the default of their mode (adaptive in local mode, the random walk
    in global mode: :class:`cimloc.localize.run.RunSettings`); with ICP odometry both use its
    increments.
    """
    from cimloc.localize.odometry import default_odometry

    return default_odometry()


def stage_localize(ctx: dict) -> list:
    """Local and global localization for gmm, hmgm and cim; files per run and a summary table.

    Local: gmm, hmgm, cim in the paper's mode and cim in the banked mode.  Global: gmm, hmgm
    and cim in the banked mode (in the paper's mode the V_TH spread moves every component by
    centimetres at the room-wide DAC scale, and global runs from that map go nowhere).
    """
    from cimloc.fileio import write_json
    from cimloc.localize.config import FilterConfig
    from cimloc.localize.initialization import FreeSpace
    from cimloc.localize.odometry import odometry_controls
    from cimloc.localize.outputs import write_run
    from cimloc.localize.pipeline import build_backend
    from cimloc.localize.run import RunSettings, localize_sequence

    seq = ctx["sequence"]
    hmgm = ctx["hmgm"]
    backends = {
        "gmm": build_backend("gmm", ctx["gmm"]),
        "hmgm": build_backend("hmgm", hmgm),
        "cim-paper": ctx["cim-paper"],
        "cim-banked": ctx["cim-banked"],
    }
    free = FreeSpace(hmgm.bounds_, hmgm.means_)
    gravity = tuple(hmgm.gravity_world_)  # the map's: from the fused planes, checked against the flight
    odometry = demo_odometry()
    controls, source = odometry_controls(odometry, seq, ctx["frames"], seed=ctx["seed"])  # one ICP pass for all runs
    results, rows = {}, []
    for mode in ("local", "global"):
        K = DEMO_LOCAL_PARTICLES if mode == "local" else ctx["global_particles"]
        frames = ctx["frames"] if mode == "local" else min(ctx["frames"], ctx["global_frames"])
        cfg = FilterConfig.local(DEMO_PIXELS) if mode == "local" else FilterConfig.for_global(K, DEMO_PIXELS)
        for name, be in backends.items():
            if mode == "global" and name == "cim-paper":
                continue  # 20 mV of V_TH spread is centimetres at the whole room's DAC scale: it cannot relocalize
            with _rerun_view(ctx, f"{name}-{mode}", hmgm, gravity, rows) as view:
                run = localize_sequence(
                    seq,
                    be,
                    settings=RunSettings(mode=mode, n_particles=K, odometry=odometry, gravity_world=gravity),
                    config=cfg,
                    seed=ctx["seed"],
                    free_space=free,
                    frames=frames,
                    desc=f"{name} {mode}",
                    on_frame=None if view is None else view.on_frame,
                    controls=(None if controls is None else controls[:frames], source),
                    T_map_world=hmgm.T_map_world_,  # the three maps share the fused cloud's frame
                )
            extra = {
                "cim_mode": getattr(be, "cim_mode", None),
                "vth_sigma_mV": DEMO_VTH_SIGMA_MV if name.startswith("cim") else None,
            }
            m = write_run(
                run,
                ctx["out"] / "localize" / f"{name}-{mode}",
                metrics_extra=extra,
                title=f"demo scene {ctx['seed']}: {name}, {mode}",
                cloud=ctx["scene"].cloud.points,
            )
            results[f"{name}-{mode}"] = m
            conv = m["converged_frame"]
            chip = m.get("chip")
            chip_txt = (
                "" if chip is None else (f", chip {chip['frame_time_ms_mean']:.2f} ms/frame {chip['power_uW']:.1f} uW")
            )
            rows.append(
                (
                    f"{name} {mode}",
                    f"ATE {m['ate_rmse_m']:.3f} m, max {m['max_position_error_m']:.3f} m, "
                    f"rot {m['mean_rotation_error_deg']:.1f} deg, converged @ "
                    f"{'never' if conv is None else conv}, {m['ms_per_frame']:.0f} ms/frame"
                    f"{chip_txt}, odometry {m['odometry_source']}, {m['motion']} motion",
                )
            )
    ctx["results"] = results
    write_json(ctx["out"] / "metrics.json", results)
    return rows


#: The demo run recorded for the rerun viewer (``localize/<run>.rrd``).
DEMO_RERUN_RUN = "hmgm-local"


def _rerun_view(ctx: dict, run: str, model, gravity, rows: list):
    """The rerun recording of the run :data:`DEMO_RERUN_RUN` (a null context for the others, or without rerun)."""
    import contextlib

    from cimloc.localize.rerun_log import RerunError, RerunLog

    if run != DEMO_RERUN_RUN:
        return contextlib.nullcontext()
    path = ctx["out"] / "localize" / f"{run}.rrd"
    try:
        view = RerunLog(path, camera=ctx["sequence"].camera, gravity_world=gravity)
    except RerunError as exc:
        rows.append(("3D view", f"not written: {exc}"))
        return contextlib.nullcontext()
    view.log_map(model, seed=ctx["seed"])
    rows.append(("3D view", f"rerun {path}"))
    return view


def stage_report(ctx) -> list[tuple[str, str]]:
    """The self-contained HTML report of this demo's runs (figures and the paper-vs-ours table)."""
    from cimloc.studies.report import build_report

    path = ctx["out"] / "report.html"
    build_report([ctx["out"]], path)
    return [("report", f"{path} (add sweep folders with `cimloc report {ctx['out']} outputs/sweeps -o ...`)")]


STAGES: list[tuple[str, Stage]] = [
    ("scene", stage_scene),
    ("render", stage_render),
    ("write", stage_write),
    ("map", stage_map),
    ("card", stage_card),
    ("array", stage_array),
    ("localize", stage_localize),
    ("report", stage_report),
]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="run the demonstration on the procedural scene",
        description="Build the procedural scene, render its depth along the flight, write "
        "a TUM-layout sequence and the scene's cloud, and print a summary.",
    )
    p.add_argument("-o", "--output", type=Path, default=Path("outputs/demo"), help="output folder")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write into a folder holding files cimloc did not write (they are kept; only cimloc's own are replaced)",
    )
    p.add_argument("--seed", type=int, default=0, help="scene seed")
    p.add_argument(
        "--frames", type=int, default=120, help="frames to render and track locally (30 per second of flight)"
    )
    p.add_argument("--global-frames", type=int, default=60, help="frames of the global runs")
    p.add_argument(
        "--global-particles", type=int, default=DEMO_GLOBAL_PARTICLES, help="particles at the start of the global runs"
    )
    comp_help = "components of the %s (default: as cimloc map, %s)"
    p.add_argument("--hmgm-components", type=int, help=comp_help % ("HMGMs", "one per 16 cm square of the surface"))
    p.add_argument("--gmm-components", type=int, help=comp_help % ("GMM", "512"))
    p.add_argument(
        "--scale",
        type=float,
        default=0.25,
        help="image scale of the 640x480 Kinect (default 0.25: 160x120, 19,200 pixels, plenty for the "
        "256 a particle filter draws per frame)",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from cimloc.datasets.errors import DatasetError
    from cimloc.fileio import write_json

    what = {"frames": "frame count", "global_frames": "frame count", "global_particles": "number"}
    for name in (*what, "hmgm_components", "gmm_components"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            raise DatasetError(
                f"{getattr(args, name)}; expected a positive {what.get(name, 'number')}",
                field="--" + name.replace("_", "-"),
            )
    if not args.scale > 0:
        raise DatasetError(f"{args.scale}; expected a positive image scale", field="--scale")
    ctx = {
        "seed": args.seed,
        "frames": args.frames,
        "global_frames": args.global_frames,
        "scale": args.scale,
        "out": args.output,
        "global_particles": args.global_particles,
        "hmgm_components": args.hmgm_components,
        "gmm_components": args.gmm_components,
    }
    from cimloc.outdirs import owned_dir

    rows, timings = [], {}
    t_all = time.perf_counter()
    with owned_dir(args.output, overwrite=args.overwrite):  # the folder is cimloc's; a user's is refused
        for name, stage in STAGES:
            t0 = time.perf_counter()
            rows += stage(ctx)
            timings[name] = time.perf_counter() - t0
        total = time.perf_counter() - t_all
        rows.append(("time (s)", ", ".join(f"{k} {v:.1f}" for k, v in timings.items()) + f"; total {total:.1f}"))
        write_json(args.output / "summary.json", {"seed": args.seed, "rows": dict(rows), "timings_s": timings})
    width = max(len(k) for k, _ in rows)
    print(f"cimloc demo (seed {args.seed})")
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")
    return 0
