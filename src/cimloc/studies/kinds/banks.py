"""The ``banks`` sweep kind: the banked, physically consistent array's accuracy and energy against tile size."""

from __future__ import annotations

from typing import Any

import numpy as np

from cimloc.studies.errors import StudyError
from cimloc.studies.kinds.cells import DEFAULTS, cell_map, cell_scene, cim_row, setting
from cimloc.studies.kinds.options import add_common_settings, settings_from_args
from cimloc.studies.kinds.registry import SweepKind, parse_list, register_kind
from cimloc.studies.spec import Cell


def _tile(value) -> float | None:
    return None if str(value) == "whole" else float(value)


def banks_cell(cell: Cell) -> list[dict[str, Any]]:
    """The banked, physically consistent array with tiles of ``tile_m`` (``whole`` = one bank).

    The DACs have the banked mode's :data:`cimloc.cim.modes.BANK_DAC_BITS` bits at every
    tile size (8-bit tables for hundreds of 0.25 m tiles exceed the lookup-table cap).
    """
    from cimloc.cim.modes import mode_config

    sd = cell_scene(cell)
    tile = _tile(cell.params["tile_m"])
    comps = int(setting(cell, "components"))
    preset = str(setting(cell, "preset"))
    model, _ = cell_map(cell, "hmgm", comps, ("device", tile, preset))
    cfg = mode_config(
        "banked",
        model.bounds_,
        preset=preset,
        tile_m=tile,
        columns=max(int(setting(cell, "columns")), comps),
        n_components=model.n_components,
    )
    row = cim_row(cell, model, cfg, sd)
    row["dac_bits"] = float(cfg.dac.bits)
    row["tile_size_m"] = tile if tile is not None else float(np.max(sd.bounds[1] - sd.bounds[0]))
    return [row]


def _args(p):
    p.add_argument("--tile-m", default="0.25,0.5,1,2,whole", help="tile sizes in metres; whole = one bank")
    add_common_settings(p)


def _build(args):
    t = parse_list(args.tile_m, field="--tile-m", convert=float, allowed=("whole",))
    if any(isinstance(v, float) and v <= 0 for v in t):
        raise StudyError(f"tile sizes {list(t)} must be positive", field="--tile-m")
    return {"tile_m": t}, settings_from_args(args)


register_kind(
    SweepKind(
        "banks",
        "banked physically consistent array: accuracy and energy against tile size",
        banks_cell,
        _args,
        _build,
        defaults=DEFAULTS,
    )
)
