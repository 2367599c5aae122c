"""``cimloc fit``: learn an HMGM or GMM map from a point cloud or a depth sequence.

Examples::

    cimloc fit ../shared/data/rgbd-scenes-v2/03_ascii.ply --model hmgm --components 256 \\
        --sigma 0.01 --alpha 0.05 -o outputs/map03.npz --trace outputs/trace03.csv
    cimloc fit scene.ply --model hmgm --device-card nom --dac-range 0 1 -o map.npz
    cimloc fit outputs/s03 --model gmm --components 128 --voxel 0.03 -o gmm.npz

A folder INPUT is a depth sequence (TUM, Open3D or RGB-D Scenes v2 layout): its frames
are fused with their ground-truth poses and voxel-downsampled before fitting, and the map is
fitted in the scene's own frame with its gravity, as ``cimloc map`` does
(:func:`cimloc.datasets.fusion.fuse_map_cloud`).  A cloud file has no trajectory to check
its planes against, so its map gets a frame only from ``--gravity X,Y,Z`` (the cloud's
world frame); without it the map stays in the cloud's frame with no gravity, and global
localization from it needs ``cimloc localize --gravity``.
"""

from __future__ import annotations

import logging
import re
import time
from pathlib import Path
from typing import TYPE_CHECKING

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    import numpy as np


def register(subparsers) -> None:
    from cimloc.cim.modes import MAP_LIKELIHOOD_RTOL

    p = subparsers.add_parser(
        "fit",
        help="learn an HMGM or GMM map by EM",
        description=__doc__,
    )
    p.add_argument("input", help="point cloud (.ply/.pcd) or depth-sequence folder")
    p.add_argument("--model", choices=("hmgm", "gmm"), default="hmgm", help="map model")
    p.add_argument("--components", "-m", type=int, default=256, help="number of components M")
    p.add_argument("--sigma", type=float, default=None, help="HMGM sigma of eq. 10 (m), paper's mode")
    p.add_argument("--alpha", type=float, default=None, help="HMGM alpha of eq. 10 (m), paper's mode")
    p.add_argument(
        "--device-card",
        default=None,
        help="HMGM widths from a device card: a card JSON or a shipped corner (nom/ff/ss)",
    )
    p.add_argument(
        "--dac-range",
        type=float,
        nargs=2,
        metavar=("V_LO", "V_HI"),
        default=None,
        help="DAC output range (V) for --device-card (default 0..VDD of the card)",
    )
    p.add_argument("--covariance", choices=("full", "diag"), default="full", help="GMM covariance type")
    p.add_argument("--max-iter", type=int, default=100, help="EM iterations at most")
    p.add_argument("--tol", type=float, default=1e-5, help="relative change of the model score")
    p.add_argument("--seed", type=int, default=0, help="seed of the EM initialization")
    p.add_argument(
        "--likelihood-rtol",
        type=float,
        default=MAP_LIKELIHOOD_RTOL,
        help="HMGM: relative tolerance of its likelihood, saved with the map: each density at most this "
        "fraction below the exact mixture sum, never above (default %(default)g, as cimloc map; 0: the exact sum)",
    )
    p.add_argument("--voxel", type=float, default=0.02, help="voxel size (m) for fusing a sequence")
    p.add_argument("--format", default=None, help="sequence layout (tum, open3d, rgbd-scenes)")
    p.add_argument("--scene", default=None, help="scene number for the rgbd-scenes layout")
    p.add_argument(
        "--gravity",
        default=None,
        metavar="X,Y,Z",
        help="gravity direction in the input's world frame (default: estimated from a sequence; none for a cloud)",
    )
    p.add_argument("-o", "--output", required=True, help="map file to write (.npz)")
    p.add_argument("--trace", default=None, help="CSV of the model score per EM iteration")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing output file that cimloc did not write (a file cimloc wrote is replaced without it)",
    )
    p.set_defaults(func=run)


def load_points(path: str, voxel_m: float, fmt: str | None, scene: str | None, gravity=None):
    """Points ``(P, 3)`` in the map's frame and that frame (a ``SceneFrame``, or None for a cloud without gravity).

    A sequence folder is fused with its ground-truth poses in the scene's own frame
    (:func:`~cimloc.datasets.fusion.fuse_map_cloud`); a cloud file is moved into the frame of
    its planes about ``gravity`` when one is given, else kept as it is.
    """
    from cimloc.datasets import open_sequence, read_point_cloud
    from cimloc.datasets.fusion import fuse_map_cloud
    from cimloc.datasets.scene_frame import estimate_scene_frame

    p = Path(path)
    if p.is_dir():
        kw = {} if scene is None else {"scene": scene}
        cloud = fuse_map_cloud(open_sequence(p, fmt, **kw), voxel_m=voxel_m, gravity=gravity)
        return cloud.points, cloud.frame
    points = read_point_cloud(p).points
    if gravity is None:
        return points, None
    frame = estimate_scene_frame(points, gravity=gravity)
    R, t = frame.T_map_world[:3, :3], frame.T_map_world[:3, 3]
    return points @ R.T + t, frame


def build_model(args, points: np.ndarray):
    """The estimator the arguments ask for (checking the width options)."""
    import numpy as np

    from cimloc.maps import GMM, HMGM, MapError

    common = dict(max_iter=args.max_iter, tol=args.tol, random_state=args.seed)
    if args.model == "gmm":
        if args.sigma is not None or args.alpha is not None or args.device_card is not None:
            raise MapError("--sigma/--alpha/--device-card are HMGM options", field="--model")
        return GMM(args.components, args.covariance, **common)
    common["likelihood_rtol"] = args.likelihood_rtol
    if args.device_card is not None:
        if args.sigma is not None or args.alpha is not None:
            raise MapError("give either --sigma/--alpha or --device-card, not both", field="--device-card")
        from cimloc.cim import CimConfig, device_scale_V_per_m
        from cimloc.device.card import load_card

        card = load_card(args.device_card)
        v_lo, v_hi = args.dac_range if args.dac_range else (0.0, float(card.vdd_V))
        if not v_hi > v_lo:
            raise MapError(f"DAC range {v_lo}..{v_hi} V is empty", field="--dac-range")
        # one DAC range over the cloud's whole box (no banking)
        config = CimConfig().with_overrides({"dac.v_lo_V": float(v_lo), "dac.v_hi_V": float(v_hi)})
        bounds = np.stack([points.min(axis=0), points.max(axis=0)])
        return HMGM.from_device_card(card, device_scale_V_per_m(bounds, config), args.components, **common)
    if args.sigma is None or args.alpha is None:
        raise MapError("an HMGM needs --sigma and --alpha (m) or --device-card", field="--sigma")
    return HMGM(args.components, args.sigma, args.alpha, **common)


def trace_csv(model) -> str:
    """``iteration,model_score`` lines, iteration 0 being the initialization."""
    rows = ["iteration,model_score", f"0,{model.initial_score_:.10g}"]
    rows += [f"{i},{s:.10g}" for i, s in enumerate(model.trace_, start=1)]
    return "\n".join(rows) + "\n"


def is_trace_csv(path: Path) -> bool:
    """Whether ``path`` holds a trace as :func:`trace_csv` writes it (its header, then ``iteration,score`` rows)."""
    try:
        if Path(path).stat().st_size > 1 << 22:
            return False
        lines = Path(path).read_text().splitlines()
    except (OSError, UnicodeDecodeError):
        return False
    row = re.compile(r"\d+,[-+]?(\d+\.?\d*([eE][-+]?\d+)?|inf|nan)")
    return bool(lines) and lines[0] == "iteration,model_score" and all(row.fullmatch(x) for x in lines[1:])


def run(args) -> int:
    from cimloc.fileio import write_text
    from cimloc.maps import MapError

    if args.voxel <= 0:
        raise MapError(f"voxel size must be > 0 m, got {args.voxel}", field="--voxel")
    from cimloc.maps.kernels import check_rtol

    check_rtol(args.likelihood_rtol, "--likelihood-rtol")  # before the input is read
    from cimloc.outdirs import check_output_file

    # before fitting, not after the map is written; files cimloc wrote may be replaced
    check_output_file(args.output, overwrite=args.overwrite, kinds=("cimloc.maps.",))
    if args.trace:
        check_output_file(args.trace, overwrite=args.overwrite, owned=is_trace_csv)
    from cimloc.datasets.scene_frame import parse_gravity

    gravity = None if args.gravity is None else parse_gravity(args.gravity)
    points, frame = load_points(args.input, args.voxel, args.format, args.scene, gravity)
    model = build_model(args, points)
    t0 = time.perf_counter()
    model.fit(points, desc=f"EM {args.model}")
    elapsed = time.perf_counter() - t0
    if frame is not None:
        log.info("map frame: gravity (%s): %s", ", ".join(f"{v:.3f}" for v in frame.gravity_world), frame.note)
        model.set_frame(frame.T_map_world, frame.gravity_world, frame.note)
    model.save(args.output)
    if args.trace:
        write_text(args.trace, trace_csv(model))
    if frame is None:  # after the writes: a failed write is the one line on stderr
        log.warning("the map has no gravity (a cloud without --gravity): global localization needs --gravity")
    state = "converged" if model.converged_ else "not converged"
    print(
        f"fit {args.model}: {model.n_components} components on {points.shape[0]} points, "
        f"model score {model.trace_[-1] if model.trace_.size else model.initial_score_:.4f} "
        f"after {model.n_iter_} iterations ({state}) in {elapsed:.1f} s -> {args.output}"
    )
    return 0
