"""What the localization sweep kinds' cells share: defaults, the scene and its map, the filter run, the CIM
backend and the chip's numbers.

The kinds themselves (:mod:`~cimloc.studies.kinds.precision`, :mod:`~cimloc.studies.kinds.variability`,
:mod:`~cimloc.studies.kinds.components`, :mod:`~cimloc.studies.kinds.banks`,
:mod:`~cimloc.studies.kinds.weighting`) build their cells from these.  Every cell runs the particle
filter (:func:`cimloc.localize.run.localize_sequence`) on one scene in one mode and returns its accuracy
(ATE RMSE without alignment, etc.); the CIM cells also return the chip's frame time, power, energy split
and the digital baseline ratio from :mod:`cimloc.cim.energy`, with the array's current simulated over
the scene's own depth points.

Seeds: the filter's noise and the CIM's programming / variability draws come from the
cell's ``trial_seed`` (common random numbers: trial t sees the same draws at every bit
width or sigma, so differences come from the swept parameter); the map is fitted once per
scene with the sweep's ``map_seed``; the sensor noise of rendered depth is seeded by the
base seed.  The same cell therefore gives the same numbers in any process.
"""

from __future__ import annotations

import functools
import time
from typing import Any

import numpy as np

from cimloc.cim.modes import CIM_MODES, PAPER_ALPHA_M, PAPER_SIGMA_M
from cimloc.studies.errors import StudyError
from cimloc.studies.scenes import MAP_SOURCES, check_map_source, load_scene
from cimloc.studies.spec import Cell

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
    """The cell's setting ``name``, or its value in :data:`DEFAULTS`."""
    return cell.settings.get(name, DEFAULTS[name])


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


def _scene_args(cell: Cell) -> tuple:
    """The cell's ``(scene, frames, image_scale, noise, noise_seed)``, which its scene and its map are made from."""
    return (
        cell.scene,
        int(setting(cell, "frames")),
        float(setting(cell, "image_scale")),
        str(setting(cell, "noise")),
        int(cell.settings.get("noise_seed", 0)),
    )


def cell_scene(cell: Cell):
    """The cell's scene (:func:`cimloc.studies.scenes.load_scene` with the cell's settings)."""
    return load_scene(*_scene_args(cell), check_map_source(str(setting(cell, "map_source"))))


def cell_map(cell: Cell, model: str, components: int, widths: tuple):
    """:func:`fitted_map` of the cell's scene with the cell's settings: ``(model, fit seconds)``."""
    return fitted_map(
        *_scene_args(cell),
        model,
        int(components),
        widths,
        int(setting(cell, "map_iter")),
        int(setting(cell, "map_seed")),
        check_map_source(str(setting(cell, "map_source"))),
    )


def metres_widths(cell: Cell) -> tuple:
    """The paper's mode's ``widths`` for :func:`fitted_map`: ``("metres", sigma_m, alpha_m)`` of the cell."""
    return ("metres", float(setting(cell, "sigma_m")), float(setting(cell, "alpha_m")))


def cim_backend(cell: Cell, model, cfg):
    """The cell's ``cim`` backend: ``model`` programmed with ``cfg`` as ``cimloc localize`` does (trial seed)."""
    from cimloc.localize.pipeline import build_backend

    return build_backend("cim", model, config=cfg, seed=cell.trial_seed)


def cim_row(cell: Cell, model, cfg, sd) -> dict[str, Any]:
    """A CIM cell's row: the filter run on ``model`` programmed with ``cfg``, and the chip's numbers."""
    backend = cim_backend(cell, model, cfg)
    row = localize(cell, backend, sd, model.means_)
    row["cim_mode"] = backend.cim_mode
    row.update(chip_numbers(backend.array, cfg, scene_points(sd, 8, PAPER_PIXELS, cell.settings.get("noise_seed", 0))))
    return row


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

    mode = check_cim_mode(str(setting(cell, "cim_mode")), "cim_mode")
    comps = int(setting(cell, "components"))
    preset, columns = str(setting(cell, "preset")), int(setting(cell, "columns"))
    if mode == "paper":
        model, _ = cell_map(cell, "hmgm", comps, metres_widths(cell))
    else:
        model, _ = cell_map(cell, "hmgm", comps, ("device", BANK_TILE_M, preset))
        columns = max(columns, comps)
    cfg = mode_config(mode, model.bounds_, preset=preset, columns=columns, n_components=model.n_components, **fields)
    return model, cfg


def check_cim_mode(mode: str, field: str) -> str:
    """``mode`` if it is one of :data:`cimloc.cim.modes.CIM_MODES`, else a :class:`StudyError` naming ``field``."""
    if mode not in CIM_MODES:
        raise StudyError(f"cim_mode {mode!r}; expected one of {list(CIM_MODES)}", field=field)
    return mode
