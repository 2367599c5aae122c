"""The command-line options the localization sweep kinds share, and the cell settings they give."""

from __future__ import annotations

import argparse
from typing import Any

from cimloc.studies.kinds.cells import DEFAULTS, check_cim_mode
from cimloc.studies.scenes import check_map_source


def add_common_settings(p: argparse.ArgumentParser) -> None:
    """Add the run options every localization kind takes (frames, particles, pixels, map and array)."""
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


def settings_from_args(args) -> dict[str, Any]:
    """The cell settings of the options :func:`add_common_settings` added."""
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


def add_cim_mode_arg(p: argparse.ArgumentParser) -> None:
    """Add ``--cim-mode`` (checked by :func:`cim_settings_from_args`, so that a bad mode names the option)."""
    p.add_argument(
        "--cim-mode",
        default=DEFAULTS["cim_mode"],
        dest="cim_mode",
        help="paper (the paper's mode: widths in metres, one DAC range) or banked (physically "
        "consistent, tiles of 0.5 m) (default: %(default)s)",
    )


def cim_settings_from_args(args) -> dict[str, Any]:
    """:func:`settings_from_args` and the checked ``--cim-mode``."""
    s = settings_from_args(args)
    s["cim_mode"] = check_cim_mode(args.cim_mode, "--cim-mode")
    return s
