"""The paper's studies as sweep kinds: precision (Fig. 10), variability (Fig. 11), components
(Fig. 4c and beyond) and banks (the banked, physically consistent array).

Every cell runs the particle filter (:func:`cimloc.localize.run.localize_sequence`) on one
scene in one mode and returns its accuracy (ATE RMSE without alignment, etc.); the CIM
cells also return the chip's frame time, power, energy split and the digital baseline
ratio from :mod:`cimloc.cim.energy`, with the array's current simulated over the scene's
own depth points.

Seeds: the filter's noise and the CIM's programming / variability draws come from the
cell's ``trial_seed`` (common random numbers: trial t sees the same draws at every bit
width or sigma, so differences come from the swept parameter); the map is fitted once per
scene with the sweep's ``map_seed``; the sensor noise of rendered depth is seeded by the
base seed.  The same cell therefore gives the same numbers in any process.
"""

from __future__ import annotations

import argparse
import functools
import time
from typing import Any

import numpy as np

from cimloc.cim.modes import CIM_MODES, PAPER_ALPHA_M, PAPER_SIGMA_M
from cimloc.studies.errors import StudyError
from cimloc.studies.kinds.registry import SweepKind, parse_list, register_kind
from cimloc.studies.scenes import MAP_SOURCES, check_map_source, load_scene
from cimloc.studies.spec import Cell

#: Bit width standing for "fp" in the emulator (its converters and programming go up to 16 bits).
FP_BITS = 16
#: Pixels per frame and particles of the paper's workload, for the energy numbers (Sec. VI).
PAPER_PIXELS, PAPER_PARTICLES = 185, 100

DEFAULTS: dict[str, Any] = {
    "frames": 90,  # frames per run (3 s at 30 frames/s)
    "image_scale": 0.25,  # 160 x 120 depth images
    "noise": "kinect",
    "particles": 100,  # local mode (the paper's 100 pose hypotheses)
    "global_particles": 2000,
    "pixels": 185,  # depth pixels per frame (the paper's ~185 non-zero pixels)
    "components": 128,
    "columns": 256,
    "sigma_m": PAPER_SIGMA_M,  # the paper's mode: widths chosen in metres
    "alpha_m": PAPER_ALPHA_M,
    "map_iter": 30,
    "map_seed": 0,
    "preset": "fgcim45",
    "cim_mode": "paper",  # precision, variability: "paper" (widths in metres) or "banked"
    "map_source": MAP_SOURCES[0],  # "fused-frames" (a mapping pass fused) or "cloud" (the old inverse crime)
    "odometry": "none",  # control input (cimloc.localize.odometry): no ground truth in the sweeps
    "motion": None,  # motion model: the mode's default (RunSettings: adaptive local, random walk global)
}


def setting(cell: Cell, name: str):
    return cell.settings.get(name, DEFAULTS[name])


# ------------------------------------------------------------------ building blocks
@functools.lru_cache(maxsize=8)
def fitted_map(
    scene: str,
    frames: int,
    image_scale: float,
    noise: str,
    noise_seed: int,
    model: str,
    components: int,
    widths: tuple,
    map_iter: int,
    map_seed: int,
    map_source: str = MAP_SOURCES[0],
):
    """The scene's map, fitted once per process by :func:`cimloc.cim.modes.fit_map`: ``(model, fit seconds)``.

    ``widths`` is ``("metres", sigma_m, alpha_m)`` (the paper's mode), ``("device", tile_m,
    preset)`` (the banked mode: the card's widths over the DAC scale of one tile of
    ``preset``'s array, ``tile_m = None`` for one tile over the whole map) or ``("full",)``
    for the GMM.  ``map_source`` says which points it is fitted on (:mod:`cimloc.studies.scenes`).
    """
    from cimloc.cim.modes import fit_map

    sd = load_scene(scene, frames, image_scale, noise, noise_seed, map_source)
    common = dict(n_components=components, max_iter=map_iter, seed=map_seed)
    t0 = time.perf_counter()
    if model == "gmm":
        m = fit_map(sd.map_points, "gmm", **common)
    elif widths[0] == "metres":
        m = fit_map(sd.map_points, "hmgm", cim_mode="paper", sigma_m=widths[1], alpha_m=widths[2], **common)
    else:
        m = fit_map(sd.map_points, "hmgm", cim_mode="banked", tile_m=widths[1], preset=widths[2], **common)
    return m, time.perf_counter() - t0


def chip_numbers(array, cfg, points: np.ndarray) -> dict[str, float]:
    """Frame time, power, energy split and digital ratio at the paper's workload.

    The array's current is simulated over ``points (K, N, 3)`` (the scene's depth pixels at
    the ground-truth poses: what the converged filter feeds the array).
    """
    from cimloc.cim.energy import array_activity, estimate_energy
    from cimloc.device.card import load_card

    card = load_card(cfg.device_card)
    rep = estimate_energy(cfg, card, array_activity(array, points), PAPER_PARTICLES, PAPER_PIXELS)
    out = {
        "frame_time_ms": rep.frame_time_s * 1e3,
        "power_uW": rep.total_power_W * 1e6,
        "energy_per_frame_J": rep.total_energy_J,
        "ratio_vs_digital": rep.ratio_vs_digital,
        "ratio_vs_digital_arith": rep.ratio_vs_digital_arith,
        "n_banks": array.n_banks,
        "physical_columns": array.n_columns,
    }
    for k, v in rep.shares.items():
        out[f"share_{k}"] = float(v)
    return out


def scene_points(sd, n_frames: int, n_pixels: int, seed: int) -> np.ndarray:
    """Depth pixels of ``n_frames`` frames spread over the run, in the world frame ``(F, N, 3)``."""
    from cimloc.geometry import backproject, select_pixels, transform_points

    rng = np.random.default_rng(seed)
    idx = np.linspace(0, len(sd.sequence) - 1, n_frames).round().astype(int)
    out = []
    for i in idx:
        fr = sd.sequence[int(i)]
        if fr.depth_m is None or not np.any(fr.depth_m > 0):
            continue
        v, u = select_pixels(fr.depth_m, mode="count", n=n_pixels, rng=rng)
        pc = backproject(fr.depth_m, sd.sequence.camera, v, u)
        out.append(transform_points(np.asarray(fr.T_wc)[None], pc)[0])
    if not out:
        raise StudyError(f"scene {sd.name!r} has no valid depth pixels", field="scenes")
    n = min(len(o) for o in out)
    return np.stack([o[:n] for o in out])


def localize(cell: Cell, backend, sd, map_points, weighting: str = "bayesian") -> dict[str, Any]:
    """Run the filter for the cell with the weight rule ``weighting``; accuracy and timing metrics."""
    from cimloc.localize.config import FilterConfig
    from cimloc.localize.initialization import FreeSpace
    from cimloc.localize.run import RunSettings, localize_sequence

    if cell.mode == "local":
        settings = RunSettings(
            mode="local",
            n_particles=int(setting(cell, "particles")),
            gravity_world=sd.gravity_world,
            odometry=setting(cell, "odometry"),
            motion=setting(cell, "motion"),
        )
        config = FilterConfig.local(int(setting(cell, "pixels")), weighting=weighting)
    else:
        # the localize layer's global settings (KLD-adaptive count, pixel budget, adaptive
        # tempering, roughening): without the last two the set does not survive its first frames
        k = int(setting(cell, "global_particles"))
        settings = RunSettings(
            mode="global",
            n_particles=k,
            gravity_world=sd.gravity_world,
            odometry=setting(cell, "odometry"),
            motion=setting(cell, "motion"),
        )
        config = FilterConfig.for_global(k, int(setting(cell, "pixels")), weighting=weighting)
    free = FreeSpace(sd.bounds, map_points)
    t0 = time.perf_counter()
    run = localize_sequence(
        sd.sequence,
        backend,
        settings=settings,
        config=config,
        seed=cell.trial_seed,
        free_space=free,
        frames=int(setting(cell, "frames")),
        desc=f"cell {cell.id}",
    )
    m = run.metrics()
    keys = (
        "ate_rmse_m",
        "mean_position_error_m",
        "max_position_error_m",
        "mean_rotation_error_deg",
        "converged_frame",
        "ate_rmse_converged_m",
        "frames",
        "ms_per_frame",
    )
    out = {k: (np.nan if m.get(k) is None else float(m[k])) for k in keys}
    out["run_s"] = time.perf_counter() - t0
    out["backend"] = run.backend
    out["odometry"] = float(m["odometry_source"] != "none")
    out["odometry_source"] = m["odometry_source"]
    out["motion"] = m["motion"]  # the model that ran (AdaptiveMotion, RandomWalk, NoisyOdometry)
    out["map_source"] = sd.map_source
    return out


def _scene(cell: Cell):
    return load_scene(
        cell.scene,
        int(setting(cell, "frames")),
        float(setting(cell, "image_scale")),
        str(setting(cell, "noise")),
        int(cell.settings.get("noise_seed", 0)),
        check_map_source(str(setting(cell, "map_source"))),
    )


def _map(cell: Cell, model: str, components: int, widths: tuple):
    return fitted_map(
        cell.scene,
        int(setting(cell, "frames")),
        float(setting(cell, "image_scale")),
        str(setting(cell, "noise")),
        int(cell.settings.get("noise_seed", 0)),
        model,
        int(components),
        widths,
        int(setting(cell, "map_iter")),
        int(setting(cell, "map_seed")),
        check_map_source(str(setting(cell, "map_source"))),
    )


def _metres(cell: Cell) -> tuple:
    return ("metres", float(setting(cell, "sigma_m")), float(setting(cell, "alpha_m")))


def cim_backend(cell: Cell, model, cfg):
    """The cell's ``cim`` backend: ``model`` programmed with ``cfg`` as ``cimloc localize`` does (trial seed)."""
    from cimloc.localize.pipeline import build_backend

    return build_backend("cim", model, config=cfg, seed=cell.trial_seed)


def _cim_row(cell: Cell, model, cfg, sd) -> dict[str, Any]:
    backend = cim_backend(cell, model, cfg)
    row = localize(cell, backend, sd, model.means_)
    row["cim_mode"] = backend.cim_mode
    row.update(chip_numbers(backend.array, cfg, scene_points(sd, 8, PAPER_PIXELS, cell.settings.get("noise_seed", 0))))
    return row


# ------------------------------------------------------------------ cell functions
def cim_map_and_config(cell: Cell, sd, **fields):
    """The HMGM and the array configuration of the cell's CIM mode, with ``fields`` set.

    Both come from :mod:`cimloc.cim.modes` exactly as ``cimloc map`` / ``cimloc localize``
    make them (same tiling, overlap, DAC bits and column rule): ``cim_mode = "paper"``, the
    map's widths in metres (``sigma_m``, ``alpha_m``); ``"banked"``, the card's widths over
    the DAC scale of one tile of :data:`cimloc.cim.modes.BANK_TILE_M`, with at least
    ``components`` columns.  ``fields`` are :func:`cimloc.cim.modes.mode_config`'s swept
    settings (``dac_bits``, ``adc_bits``, ``mean_bits``, ``vth_sigma_mV``).
    """
    from cimloc.cim.modes import BANK_TILE_M, mode_config

    mode = _check_cim_mode(str(setting(cell, "cim_mode")), "cim_mode")
    comps = int(setting(cell, "components"))
    preset, columns = str(setting(cell, "preset")), int(setting(cell, "columns"))
    if mode == "paper":
        model, _ = _map(cell, "hmgm", comps, _metres(cell))
    else:
        model, _ = _map(cell, "hmgm", comps, ("device", BANK_TILE_M, preset))
        columns = max(columns, comps)
    cfg = mode_config(mode, model.bounds_, preset=preset, columns=columns, n_components=model.n_components, **fields)
    return model, cfg


def precision_cell(cell: Cell) -> list[dict[str, Any]]:
    """Fig. 10: one converter (``param`` = dac, adc or mean) at ``bits``, the others at 16 bits.

    ``bits = "fp"`` puts the swept converter at 16 bits too: the emulator's floating-point
    limit (DAC steps of (range)/65535, mean steps of 18 uV), the reference every finite
    width is compared with: the same map, array, programming draws and filter seeds.
    """
    param, bits = cell.params["param"], cell.params["bits"]
    b = FP_BITS if str(bits) == "fp" else int(bits)
    sd = _scene(cell)
    widths = {"dac_bits": FP_BITS, "adc_bits": FP_BITS, "mean_bits": FP_BITS}
    widths[f"{param}_bits"] = b
    model, cfg = cim_map_and_config(cell, sd, **widths)
    row = _cim_row(cell, model, cfg, sd)
    row.update({k: float(v) for k, v in widths.items()})
    return [row]


def variability_cell(cell: Cell) -> list[dict[str, Any]]:
    """Fig. 11: the preset's converters with sigma(V_TH) = ``vth_sigma_mV``, one Monte Carlo trial."""
    sd = _scene(cell)
    model, cfg = cim_map_and_config(cell, sd, vth_sigma_mV=float(cell.params["vth_sigma_mV"]))
    row = _cim_row(cell, model, cfg, sd)
    row.update(
        {
            "dac_bits": float(cfg.dac.bits),
            "adc_bits": float(cfg.adc.bits),
            "mean_bits": float(cfg.programming.mean_bits),
        }
    )
    return [row]


def components_cell(cell: Cell) -> list[dict[str, Any]]:
    """Fig. 4c and beyond: model score (eq. 13) and accuracy of HMGM and GMM with ``components``."""
    sd = _scene(cell)
    comps = int(cell.params["components"])
    rows = []
    for model_name in cell.settings.get("models", ("hmgm", "gmm")):
        from cimloc.localize.backends import MapLikelihood

        widths = _metres(cell) if model_name == "hmgm" else ("full",)
        model, fit_s = _map(cell, model_name, comps, widths)
        row = localize(cell, MapLikelihood(model, model_name), sd, model.means_)
        row.update(
            {
                "model": model_name,
                "model_score": float(model.model_score(sd.map_points)),
                "fit_s": fit_s,
                "em_iterations": float(model.n_iter_),
                "trace_json": __import__("json").dumps([float(x) for x in model.trace_]),
            }
        )
        rows.append(row)
    return rows


def _tile(value) -> float | None:
    return None if str(value) == "whole" else float(value)


def banks_cell(cell: Cell) -> list[dict[str, Any]]:
    """The banked, physically consistent array with tiles of ``tile_m`` (``whole`` = one bank).

    The DACs have the banked mode's :data:`cimloc.cim.modes.BANK_DAC_BITS` bits at every
    tile size (8-bit tables for hundreds of 0.25 m tiles exceed the lookup-table cap).
    """
    from cimloc.cim.modes import mode_config

    sd = _scene(cell)
    tile = _tile(cell.params["tile_m"])
    comps = int(setting(cell, "components"))
    preset = str(setting(cell, "preset"))
    model, _ = _map(cell, "hmgm", comps, ("device", tile, preset))
    cfg = mode_config(
        "banked",
        model.bounds_,
        preset=preset,
        tile_m=tile,
        columns=max(int(setting(cell, "columns")), comps),
        n_components=model.n_components,
    )
    row = _cim_row(cell, model, cfg, sd)
    row["dac_bits"] = float(cfg.dac.bits)
    row["tile_size_m"] = tile if tile is not None else float(np.max(sd.bounds[1] - sd.bounds[0]))
    return [row]


# ------------------------------------------------------------------ CLI hooks
def _common_settings(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("run")
    g.add_argument("--frames", type=int, default=DEFAULTS["frames"], help="frames per run")
    g.add_argument("--particles", type=int, default=DEFAULTS["particles"], help="particles (local mode)")
    g.add_argument(
        "--global-particles",
        type=int,
        default=DEFAULTS["global_particles"],
        help="initial particles in global mode (KLD-adaptive)",
    )
    g.add_argument("--pixels", type=int, default=DEFAULTS["pixels"], help="depth pixels per frame")
    g.add_argument(
        "--image-scale", type=float, default=DEFAULTS["image_scale"], help="rendered depth image scale (0.25 = 160x120)"
    )
    g.add_argument(
        "--map-components",
        type=int,
        default=DEFAULTS["components"],
        dest="map_components",
        help="map components (precision, variability, banks)",
    )
    g.add_argument("--columns", type=int, default=DEFAULTS["columns"], help="inverter columns of the array")
    g.add_argument("--preset", default=DEFAULTS["preset"], help="CIM preset (default: %(default)s)")
    g.add_argument(
        "--map-source",
        default=DEFAULTS["map_source"],
        dest="map_source",
        help="rendered scenes' map points: fused-frames (a mapping pass's noisy depth fused, as `cimloc map` "
        "does) or cloud (the old behaviour: the cloud the depth is rendered from) (default: %(default)s)",
    )


def _settings(args) -> dict[str, Any]:
    return {
        "frames": args.frames,
        "particles": args.particles,
        "global_particles": args.global_particles,
        "pixels": args.pixels,
        "image_scale": args.image_scale,
        "components": args.map_components,
        "columns": args.columns,
        "preset": args.preset,
        "noise": DEFAULTS["noise"],
        "sigma_m": DEFAULTS["sigma_m"],
        "alpha_m": DEFAULTS["alpha_m"],
        "map_iter": DEFAULTS["map_iter"],
        "map_seed": DEFAULTS["map_seed"],
        "noise_seed": args.seed,
        "map_source": check_map_source(args.map_source, "--map-source"),
    }


def _check_cim_mode(mode: str, field: str) -> str:
    """``mode`` if it is one of :data:`cimloc.cim.modes.CIM_MODES`, else a :class:`StudyError` naming ``field``."""
    if mode not in CIM_MODES:
        raise StudyError(f"cim_mode {mode!r}; expected one of {list(CIM_MODES)}", field=field)
    return mode


def _cim_mode_arg(p):
    # checked in _cim_settings, so that a bad mode names the option
    p.add_argument(
        "--cim-mode",
        default=DEFAULTS["cim_mode"],
        dest="cim_mode",
        help="paper (the paper's mode: widths in metres, one DAC range) or banked (physically "
        "consistent, tiles of 0.5 m) (default: %(default)s)",
    )


def _cim_settings(args) -> dict[str, Any]:
    s = _settings(args)
    s["cim_mode"] = _check_cim_mode(args.cim_mode, "--cim-mode")
    return s


def _precision_args(p):
    _cim_mode_arg(p)
    p.add_argument("--param", default="dac,adc,mean", help="dac, adc, mean or a comma list")
    p.add_argument("--bits", default="2,4,6,8,12,16,fp", help="bit widths; fp = floating point (16-bit limit)")
    _common_settings(p)


def _precision_build(args):
    params = parse_list(args.param, field="--param")
    bad = [x for x in params if x not in ("dac", "adc", "mean")]
    if bad:
        raise StudyError(f"{bad} not among dac, adc, mean", field="--param")
    bits = parse_list(args.bits, field="--bits", convert=int, allowed=("fp",))
    if any(isinstance(b, int) and not 1 <= b <= 16 for b in bits):
        raise StudyError(f"bit widths {list(bits)} must be 1..16 or fp", field="--bits")
    return {"param": params, "bits": bits}, _cim_settings(args)


def _variability_args(p):
    _cim_mode_arg(p)
    p.add_argument("--vth-sigma-mv", default="0,10,20,30,40,50", help="sigma(V_TH) values in mV")
    _common_settings(p)


def _variability_build(args):
    s = parse_list(args.vth_sigma_mv, field="--vth-sigma-mv", convert=float)
    if any(v < 0 or v > 200 for v in s):
        raise StudyError(f"sigma values {list(s)} must be within 0..200 mV", field="--vth-sigma-mv")
    return {"vth_sigma_mV": s}, _cim_settings(args)


def _components_args(p):
    p.add_argument("--components", default="16,32,64,128,256,512,1024", help="numbers of components")
    p.add_argument("--models", default="hmgm,gmm", help="hmgm, gmm or both")
    _common_settings(p)


def _components_build(args):
    c = parse_list(args.components, field="--components", convert=int)
    if any(v < 1 for v in c):
        raise StudyError(f"component counts {list(c)} must be positive", field="--components")
    models = parse_list(args.models, field="--models")
    if any(m not in ("hmgm", "gmm") for m in models):
        raise StudyError(f"models {list(models)}; expected hmgm and/or gmm", field="--models")
    s = _settings(args)
    s["models"] = list(models)
    return {"components": c}, s


def _banks_args(p):
    p.add_argument("--tile-m", default="0.25,0.5,1,2,whole", help="tile sizes in metres; whole = one bank")
    _common_settings(p)


def _banks_build(args):
    t = parse_list(args.tile_m, field="--tile-m", convert=float, allowed=("whole",))
    if any(isinstance(v, float) and v <= 0 for v in t):
        raise StudyError(f"tile sizes {list(t)} must be positive", field="--tile-m")
    return {"tile_m": t}, _settings(args)


for _kind in (
    SweepKind(
        "precision",
        "Fig. 10: RMSE per bit width of the DAC, log-ADC and mean programming",
        precision_cell,
        _precision_args,
        _precision_build,
        defaults=DEFAULTS,
    ),
    SweepKind(
        "variability",
        "Fig. 11: RMSE distribution per sigma(V_TH), Monte Carlo trials",
        variability_cell,
        _variability_args,
        _variability_build,
        default_trials=20,
        defaults=DEFAULTS,
    ),
    SweepKind(
        "components",
        "Fig. 4c+: model score and accuracy against components, HMGM and GMM",
        components_cell,
        _components_args,
        _components_build,
        defaults=DEFAULTS,
    ),
    SweepKind(
        "banks",
        "banked physically consistent array: accuracy and energy against tile size",
        banks_cell,
        _banks_args,
        _banks_build,
        defaults=DEFAULTS,
    ),
):
    register_kind(_kind)
