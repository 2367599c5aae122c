"""``cimloc characterize``: simulate the floating-gate inverter with ngspice and write its device card.

``cimloc characterize --pdk freepdk45 --corner nom -o card.json [--plots DIR]`` runs the
DC sweeps, programming sweep, 2-D/3-D sweeps, transient step, threshold sensitivities and
a small Monte Carlo (:func:`cimloc.device.characterize.characterize`), fits eq. 10/11 and
the compact model, and writes the card atomically; ``--plots`` draws Fig. 3(b)-(e) and
Fig. 12(a) as PNGs into DIR (built in a temporary folder, moved into place at the end).
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "characterize",
        help="simulate the 6T floating-gate inverter (ngspice) and write a device card",
        description=__doc__.split("\n\n")[0].strip("`"),
    )
    p.add_argument("--pdk", default="freepdk45", help="process design kit (default freepdk45)")
    p.add_argument("--corner", default="nom", help="process corner: nom, ff or ss (default nom)")
    p.add_argument("-o", "--output", required=True, type=Path, help="device card to write (JSON)")
    p.add_argument("--plots", type=Path, default=None, help="folder for the PNG figures")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a card file cimloc did not write, and write into a --plots folder holding files cimloc did "
        "not write (they are kept; only cimloc's own are replaced)",
    )
    p.add_argument("--vdd", type=float, default=None, help="supply voltage in V (default 1.0)")
    p.add_argument("--w", type=float, default=None, help="transistor width in m (default 90e-9)")
    p.add_argument("--l", type=float, default=None, help="transistor length in m (default 50e-9)")
    p.add_argument("--c-load", type=float, default=None, help="output load in F (default 10e-15)")
    p.add_argument(
        "--mc-trials",
        type=int,
        default=30,
        help="Monte Carlo trials per sigma(V_TH) (default 30, 0 skips the Monte Carlo)",
    )
    p.add_argument("--seed", type=int, default=20240611, help="seed of the Monte Carlo offsets")
    p.add_argument(
        "--table-step",
        type=float,
        default=None,
        help="grid step of the 3-D column table in V (default 0.05, as the shipped cards; 0.1 takes an eighth of "
        "the ngspice time)",
    )
    p.add_argument("--no-load-sweep", action="store_true", help="skip the settling-time sweep over loads of 1-30 fF")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cimloc.device.characterize import DEFAULT_SPEC, characterize
    from cimloc.device.errors import DeviceInputError
    from cimloc.device.pdk import model_library_path
    from cimloc.device.spice import InverterSpec

    if args.mc_trials < 0 or args.mc_trials == 1:
        raise DeviceInputError(f"must be 0 or at least 2, got {args.mc_trials}", field="--mc-trials")
    if args.output.exists() and args.output.is_dir():
        raise DeviceInputError("is a folder; expected a JSON file name", path=args.output, field="-o")
    from cimloc.device.card import KIND as CARD_KIND
    from cimloc.outdirs import check_output_dir, check_output_file

    # before the simulations, not after them; a card cimloc wrote may be replaced
    check_output_file(args.output, overwrite=args.overwrite, kinds=(CARD_KIND,))
    if args.plots is not None:
        check_output_dir(args.plots, overwrite=args.overwrite)
    model_library_path(args.pdk)  # without the optional `device` extra: one line naming it, before any work
    over = {
        k: v
        for k, v in (("vdd_V", args.vdd), ("w_m", args.w), ("l_m", args.l), ("c_load_F", args.c_load))
        if v is not None
    }
    spec = InverterSpec(**{**_fields(DEFAULT_SPEC), **over, "pdk": args.pdk, "corner": args.corner})
    kw = {} if not args.no_load_sweep else {"settle_loads_F": ()}
    if args.table_step is not None:
        from cimloc.device.column_table import table_nodes

        table_nodes(args.table_step)  # a step that does not divide the grid's span: refused before any simulation
        kw["table_step_V"] = args.table_step
    card = characterize(spec, mc_trials=args.mc_trials, seed=args.seed, command=_command_line(args), **kw)
    if args.plots is not None:
        from cimloc.device.plots import draw_figures
        from cimloc.outdirs import atomic_dir

        with atomic_dir(args.plots, overwrite=args.overwrite) as tmp:
            draw_figures(card, tmp)
    card.save(args.output)
    f = card.fits["eq10_1d_X"]
    print(
        f"{args.output}: {card.pdk} {card.corner}, VDD {card.vdd_V:g} V: V_X peak "
        f"{card.fits['peaks_1d']['X']['mu_V']:.3f} V at {card.fits['peaks_1d']['X']['i_peak_A'] * 1e6:.2f} uA; "
        f"eq. 10 sigma {f['sigma_V'] * 1e3:.1f} mV alpha {f['alpha_V']:.3f} V ({f['rms_log10']:.3f} dec); "
        f"eq. 11 I0 {card.i0_A * 1e6:.2f} uA sigma {card.sigma_V * 1e3:.1f} mV alpha {card.alpha_V:.3f} V "
        f"({card.fit_rms_log10:.3f} dec); dmu/dD {card.dmu_dD:.3f}; settle {card.settle_ns:.2f} ns"
    )
    return 0


def _command_line(args: argparse.Namespace) -> str:
    """The command as typed, rebuilt from the parsed arguments (also right when called from Python)."""
    parts = ["cimloc", "characterize", "--pdk", args.pdk, "--corner", args.corner, "-o", str(args.output)]
    for flag, value in (
        ("--plots", args.plots),
        ("--vdd", args.vdd),
        ("--w", args.w),
        ("--l", args.l),
        ("--c-load", args.c_load),
    ):
        if value is not None:
            parts += [flag, str(value)]
    parts += ["--mc-trials", str(args.mc_trials), "--seed", str(args.seed)]
    if args.table_step is not None:
        parts += ["--table-step", str(args.table_step)]
    if args.no_load_sweep:
        parts.append("--no-load-sweep")
    return " ".join(shlex.quote(p) for p in parts)


def _fields(spec) -> dict:
    from dataclasses import fields

    return {f.name: getattr(spec, f.name) for f in fields(spec)}
