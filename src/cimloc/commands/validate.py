"""``cimloc validate``: the emulator's programmed columns against ngspice's full 6T netlist.

Programs ``--columns`` random columns as the array does (coupled pair shifts, mean bits,
ISPP with verify), simulates each in ngspice with exactly the programmed threshold shifts,
and prints the emulator's error: the peak position (mV) and the current at ``--points``
random input points over the DAC range (decades), RMS and worst case, beside the goals
(peaks within 10 mV, currents within 0.1 decade RMS) and the bounds the test suite holds.
Needs ngspice and the FreePDK45 models (the optional extra ``cimloc[device]``).
"""

from __future__ import annotations

import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "validate",
        help="compare the emulator's programmed columns with ngspice (peak in mV, current in decades)",
        description=__doc__.split("\n\n")[0].strip("`"),
    )
    p.add_argument("--preset", default="fgcim45", help="hardware preset name or preset JSON file (default fgcim45)")
    p.add_argument("--card", type=Path, default=None, help="device card JSON (default: the preset's)")
    p.add_argument("--columns", type=int, default=8, help="programmed columns to simulate (default 8)")
    p.add_argument("--points", type=int, default=64, help="random input points per column (default 64)")
    p.add_argument("--seed", type=int, default=0, help="seed of the targets, ISPP and points (default 0)")
    p.add_argument("--json", type=Path, default=None, help="also write the summary and per-column errors as JSON")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --json file cimloc did not write")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from cimloc.cim import CimError, load_preset
    from cimloc.cim.array import load_card
    from cimloc.cim.validation import BOUNDS, TARGETS, validate_columns
    from cimloc.device.card import DeviceCard
    from cimloc.device.pdk import model_library_path

    for name in ("columns", "points"):
        if getattr(args, name) < 1:
            raise CimError(f"must be >= 1, got {getattr(args, name)}", field=f"--{name}")
    if args.json is not None:
        from cimloc.outdirs import check_output_file

        check_output_file(args.json, overwrite=args.overwrite)
    config = load_preset(args.preset)
    card = DeviceCard.load(args.card) if args.card is not None else load_card(config.device_card)
    model_library_path(card.pdk)  # without the optional extra: one line naming it, before any work
    v = validate_columns(card, config, args.columns, args.points, seed=args.seed)
    s = v.summary()
    meets_t, meets_b = v.within(TARGETS), v.within(BOUNDS)
    print(
        f"{card.pdk} {card.corner}: {s['columns']} programmed columns x {s['points_per_column']} points "
        f"over the DAC range [{config.dac.v_lo_V:g}, {config.dac.v_hi_V:g}] V, ngspice full 6T netlist"
    )
    if s["points_unresolved"]:
        n = s["points_unresolved"]
        print(f"{n} points left out: ngspice's current there is not positive (below its 1 pA tolerance)")
    print(f"{'error':34s} {'RMS':>9s} {'worst':>9s} {'goal':>8s} {'bound':>8s}")
    x, y, z = s["peak_rms_mV_xyz"]
    print(
        f"{'peak position (mV)':34s} {s['peak_rms_mV']:9.2f} {s['peak_max_mV']:9.2f} "
        f"{TARGETS['peak_max_mV']:8.3g} {BOUNDS['peak_max_mV']:8.3g}  "
        f"{_word(meets_t['peak_max_mV'], meets_b['peak_max_mV'])}  (RMS X {x:.1f}, Y {y:.1f}, Z {z:.1f})"
    )
    print(
        f"{'current, all points (dec)':34s} {s['current_rms_dec']:9.3f} {s['current_max_dec']:9.3f} "
        f"{TARGETS['current_rms_dec']:8.3g} {BOUNDS['current_rms_dec']:8.3g}  "
        f"{_word(meets_t['current_rms_dec'], meets_b['current_rms_dec'])}  (mean {s['current_mean_dec']:+.3f})"
    )
    print(
        f"{'current, >= 1e-3 of the peak (dec)':34s} {s['current_rms_dec_above']:9.3f} "
        f"{s['current_max_dec_above']:9.3f} {'':8s} {BOUNDS['current_rms_dec_above']:8.3g}  "
        f"{'within the bound' if meets_b['current_rms_dec_above'] else 'BEYOND THE BOUND'}  "
        f"({s['points_above']} points)"
    )
    if args.json is not None:
        from cimloc.fileio import write_json

        write_json(
            args.json,
            {
                "summary": s,
                "targets": TARGETS,
                "bounds": BOUNDS,
                "card": {"pdk": card.pdk, "corner": card.corner, "command": card.meta.get("command")},
                "target_V": v.target_V.tolist(),
                "peak_error_mV": v.peak_error_mV.tolist(),
                "delvto_V": v.delvto_V.tolist(),
                "current_error_dec": [[float(x) if np.isfinite(x) else None for x in r] for r in v.current_error_dec],
            },
        )
    sys.stdout.flush()
    return 0


def _word(goal: bool, bound: bool) -> str:
    return "meets the goal" if goal else ("misses the goal, within the bound" if bound else "BEYOND THE BOUND")
