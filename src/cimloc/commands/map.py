"""``cimloc map``: the mapping phase -- fuse a sequence's depth frames with their poses and fit the map.

A user runs it once per space; ``cimloc localize --map`` then reads the file.  The map is
an HMGM (for the ``hmgm`` and ``cim`` backends, fitted for the paper's mode or the banked,
physically consistent mode) or a GMM (the ``gmm`` backend).  It is fitted in the scene's own
frame (gravity from the fused cloud's horizontal planes, checked against the camera's mean
down axis, and the dominant vertical planes; :mod:`cimloc.datasets.scene_frame`), which the
file stores with the gravity; ``--gravity X,Y,Z`` gives the gravity instead.  An HMGM gets
one component per 16 cm square of the fused surface by default
(:func:`cimloc.maps.init.surface_components`: its widths are fixed, so a larger room needs
more of them), a GMM 512.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from cimloc.errors import InputError

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    from cimloc.cim.modes import (
        BANK_TILE_M,
        CIM_MODES,
        DEFAULT_COMPONENTS,
        MAP_LIKELIHOOD_RTOL,
        MODELS,
        PAPER_ALPHA_M,
        PAPER_SIGMA_M,
    )
    from cimloc.commands._bag_options import add_bag_options
    from cimloc.datasets.layouts import FOLDER_LAYOUTS
    from cimloc.runconfig import ConfigSpec, add_config_option

    p = subparsers.add_parser(
        "map",
        help="fuse a depth sequence with its poses and fit the localization map",
        description="Fuse the depth frames of a sequence with their ground-truth poses "
        "into a voxel-downsampled cloud and fit the map (HMGM or GMM).",
    )
    p.add_argument("--dataset", required=True, type=Path, help="dataset folder or ROS bag")
    p.add_argument(
        "--format",
        choices=list(FOLDER_LAYOUTS),
        default=None,
        help="dataset layout (default: recognised from its files)",
    )
    p.add_argument("--scene", type=int, default=None, help="scene number (rgbd-scenes)")
    p.add_argument("-o", "--output", required=True, type=Path, help="map file to write (.npz)")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing output file that cimloc did not write (a file cimloc wrote is replaced without it)",
    )
    p.add_argument("--model", choices=list(MODELS), default="hmgm", help="map model")
    p.add_argument(
        "--cim-mode",
        choices=list(CIM_MODES),
        default="banked",
        help="HMGM widths: 'banked' (default: the device card over one tile) or 'paper' (chosen in metres); "
        "see docs/cim-modes.md",
    )
    p.add_argument(
        "--components",
        type=int,
        default=None,
        help="mixture components (default: an HMGM one per 16 cm square of the fused surface, "
        f"maps.init.surface_components; a GMM {DEFAULT_COMPONENTS})",
    )
    p.add_argument("--sigma-m", type=float, default=PAPER_SIGMA_M, help="paper's mode sigma of eq. 10 (m)")
    p.add_argument("--alpha-m", type=float, default=PAPER_ALPHA_M, help="paper's mode alpha of eq. 10 (m)")
    p.add_argument("--tile-m", type=float, default=BANK_TILE_M, help="banked mode tile edge (m)")
    p.add_argument("--preset", default="fgcim45", help="hardware preset (banked widths)")
    # datasets.fusion.MAP_VOXEL_M (tested equal): importing that module here would slow --help
    p.add_argument("--voxel-m", type=float, default=0.02, help="voxel size of the fused cloud (m)")
    p.add_argument("--stride", type=int, default=4, help="pixel stride within a frame when fusing")
    p.add_argument("--max-frames", type=int, default=None, help="fuse at most this many frames (default: all)")
    p.add_argument("--max-iter", type=int, default=50, help="EM iterations")
    p.add_argument("--seed", type=int, default=0, help="seed of the EM initialization")
    p.add_argument(
        "--likelihood-rtol",
        type=float,
        default=MAP_LIKELIHOOD_RTOL,
        help="HMGM: relative tolerance of its likelihood, saved with the map: each density at most this "
        "fraction below the exact mixture sum, never above (default %(default)g; 0: the exact sum)",
    )
    p.add_argument(
        "--gravity",
        default=None,
        metavar="X,Y,Z",
        help="gravity direction in the dataset's world frame (default: estimated from the data)",
    )
    add_bag_options(p)
    add_config_option(p, run, ConfigSpec("map", output=lambda a: a.output.with_suffix(".config.toml")))


def run(args) -> int:
    from cimloc.cim.modes import default_components, fit_map_cloud
    from cimloc.commands._bag_options import bag_options
    from cimloc.datasets import open_sequence
    from cimloc.datasets.fusion import fuse_map_cloud
    from cimloc.datasets.scene_frame import parse_gravity

    if args.components is not None and args.components < 1:
        raise InputError(f"{args.components}; expected a positive number of components", field="--components")
    if not args.voxel_m > 0:
        raise InputError(f"{args.voxel_m}; expected a positive voxel size in metres", field="--voxel-m")
    if args.output.suffix != ".npz":
        raise InputError("expected a .npz map file name", path=args.output, field="-o")
    from cimloc.maps.kernels import check_rtol

    check_rtol(args.likelihood_rtol, "--likelihood-rtol")  # before any work
    gravity = None if args.gravity is None else parse_gravity(args.gravity)
    from cimloc.outdirs import check_output_file

    # before fusing and fitting, not after; a map file cimloc wrote may be replaced
    check_output_file(args.output, overwrite=args.overwrite, kinds=("cimloc.maps.",))
    kw = {} if args.scene is None else {"scene": args.scene}
    kw.update(bag_options(args, args.dataset))
    t0 = time.perf_counter()
    seq = open_sequence(args.dataset, args.format, **kw)
    cloud = fuse_map_cloud(seq, voxel_m=args.voxel_m, stride=args.stride, max_frames=args.max_frames, gravity=gravity)
    frame = cloud.frame
    g = ", ".join(f"{v:.3f}" for v in frame.gravity_world)
    (log.info if frame.gravity_source != "trajectory" else log.warning)(f"map frame: gravity ({g}): {frame.note}")
    if args.components is None:  # an HMGM's fixed widths cover a surface only with enough components
        args.components = default_components(args.model, len(cloud), args.voxel_m)
    if len(cloud) < args.components:
        raise InputError(
            f"the fused cloud has {len(cloud)} points, fewer than the {args.components} components "
            "asked for; use a smaller --voxel-m or fewer --components",
            field="--components",
        )
    model = fit_map_cloud(
        cloud,
        args.model,
        voxel_m=args.voxel_m,
        n_components=args.components,
        cim_mode=args.cim_mode,
        sigma_m=args.sigma_m,
        alpha_m=args.alpha_m,
        preset=args.preset,
        tile_m=args.tile_m,
        max_iter=args.max_iter,
        seed=args.seed,
        likelihood_rtol=args.likelihood_rtol,
        desc="fitting the map",
    )
    model.save(args.output)
    mode = f", {args.cim_mode} mode" if args.model == "hmgm" else ""
    print(
        f"map: {args.model}{mode}, {model.n_components} components from {len(cloud)} points of {len(seq)} "
        f"frames, model score {model.trace_[-1]:.3f}, {time.perf_counter() - t0:.1f} s -> {args.output}"
    )
    return 0
