"""``cimloc energy``: latency, power and energy per frame of the FG-CIM, beside the digital baseline.

The array's power is computed from the column currents of a simulated localization step
(:func:`cimloc.studies.workload.localization_workload`: cimloc's procedural room, an HMGM
fitted to it and programmed onto the array, one ray-cast depth frame projected for every
particle), the converters' from the preset's circuit parameters (:mod:`cimloc.cim.circuits`).
Every energy term is printed with its formula and its source; the paper's figures appear
only beside them, as comparisons.  ``--preset paper-calibrated`` gives the paper's own
operating point (converter energies and latencies solved from its power split and frame
time).
"""

from __future__ import annotations

import json
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "energy",
        help="latency, power and energy per frame of the FG-CIM (Fig. 12b, 13)",
        description=__doc__,
    )
    p.add_argument(
        "--preset",
        default="fgcim45",
        help="hardware preset name or preset JSON file (default fgcim45, computed from circuit parameters; "
        "paper-calibrated: converter energies and latencies solved from the paper's figures)",
    )
    p.add_argument("--particles", type=int, default=100, help="pose hypotheses K per frame (default 100)")
    p.add_argument(
        "--pixels",
        type=int,
        default=185,
        help="non-zero depth pixels N per frame (default 185, the count the paper's 1.33 ms at 72 ns per pixel "
        "and 100 particles implies)",
    )
    p.add_argument("--columns", type=int, default=None, help="column budget (default: the preset's)")
    p.add_argument(
        "--components", type=int, default=None, help="components of the fitted map (default: the column budget)"
    )
    p.add_argument(
        "--width-mode",
        choices=("device", "metres"),
        default=None,
        help="physically consistent widths from the card, or the paper's widths in metres (default: the preset's)",
    )
    p.add_argument(
        "--cim-mode",
        choices=("paper", "banked"),
        default=None,
        help="configure the array for one of the two CIM modes (cimloc.cim.modes: the paper's widths in metres "
        "on one array, or the card's widths on banks of 0.5 m tiles with 6-bit DACs); default: the preset as it is",
    )
    p.add_argument("--dac-bits", type=int, default=None, help="DAC resolution (default: the preset's or the mode's)")
    p.add_argument("--adc-bits", type=int, default=None, help="log-ADC resolution (default: the preset's)")
    p.add_argument("--map", default=None, help="a fitted HMGM .npz of the procedural scene to use instead of fitting")
    p.add_argument("--seed", type=int, default=0, help="scene, fit, pixels, particles and programming seed")
    p.add_argument("--json", action="store_true", help="print the report as JSON instead of a table")
    p.set_defaults(func=run)


def run(args) -> int:
    from cimloc.cim import CimError, load_preset
    from cimloc.cim.energy import array_activity, estimate_energy
    from cimloc.cim.energy_table import report_table
    from cimloc.device.card import load_card
    from cimloc.studies.workload import localization_workload

    for name in ("particles", "pixels", "columns", "components"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise CimError(f"must be >= 1, got {v}", field=f"--{name}")
    config = load_preset(args.preset)
    if args.columns is not None:
        config = config.with_overrides({"columns": args.columns})
    if args.cim_mode is not None:
        import numpy as np

        from cimloc.cim.modes import mode_config
        from cimloc.datasets import procedural_scene

        pts = procedural_scene(args.seed, n_frames=2).cloud.points
        config = mode_config(args.cim_mode, np.stack([pts.min(axis=0), pts.max(axis=0)]), preset=config)
    for name in ("dac", "adc"):
        if getattr(args, f"{name}_bits") is not None:
            config = config.with_overrides({f"{name}.bits": getattr(args, f"{name}_bits")})
    card = load_card(config.device_card)
    hmgm = None
    if args.map is not None:
        from cimloc.maps.hmgm import HMGM

        hmgm = HMGM.load(args.map)
    wl = localization_workload(
        config,
        particles=args.particles,
        pixels=args.pixels,
        n_components=args.components,
        width_mode=args.width_mode,
        seed=args.seed,
        card=card,
        hmgm=hmgm,
    )
    report = estimate_energy(config, card, array_activity(wl.array, wl.points), args.particles, args.pixels)
    if args.json:
        out = report.to_dict()
        out["preset"] = config.name
        out["array"] = wl.array.summary()
        json.dump(out, sys.stdout, indent=2, default=_default)
        sys.stdout.write("\n")
    else:
        s = wl.array.summary()
        print(
            f"preset {config.name}: {config.columns} columns, {s['allocation']['components']} map components "
            f"({s['allocation']['components_with_columns']} with columns), width mode {s['width_mode']}, "
            f"DAC {config.dac.bits} b, log-ADC {config.adc.bits} b, {s['banks']} bank(s) of "
            f"{s['physical_columns']} physical columns"
        )
        print(report_table(report))
    return 0


def _default(o):
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)
