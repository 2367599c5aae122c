"""The ``variability`` sweep kind (Fig. 11): accuracy per sigma(V_TH) of the array, Monte Carlo trials."""

from __future__ import annotations

from typing import Any

from cimloc.studies.errors import StudyError
from cimloc.studies.kinds.cells import DEFAULTS, cell_scene, cim_map_and_config, cim_row
from cimloc.studies.kinds.options import add_cim_mode_arg, add_common_settings, cim_settings_from_args
from cimloc.studies.kinds.registry import SweepKind, parse_list, register_kind
from cimloc.studies.spec import Cell


def variability_cell(cell: Cell) -> list[dict[str, Any]]:
    """Fig. 11: the preset's converters with sigma(V_TH) = ``vth_sigma_mV``, one Monte Carlo trial."""
    sd = cell_scene(cell)
    model, cfg = cim_map_and_config(cell, sd, vth_sigma_mV=float(cell.params["vth_sigma_mV"]))
    row = cim_row(cell, model, cfg, sd)
    row.update(
        {
            "dac_bits": float(cfg.dac.bits),
            "adc_bits": float(cfg.adc.bits),
            "mean_bits": float(cfg.programming.mean_bits),
        }
    )
    return [row]


def _args(p):
    add_cim_mode_arg(p)
    p.add_argument("--vth-sigma-mv", default="0,10,20,30,40,50", help="sigma(V_TH) values in mV")
    add_common_settings(p)


def _build(args):
    s = parse_list(args.vth_sigma_mv, field="--vth-sigma-mv", convert=float)
    if any(v < 0 or v > 200 for v in s):
        raise StudyError(f"sigma values {list(s)} must be within 0..200 mV", field="--vth-sigma-mv")
    return {"vth_sigma_mV": s}, cim_settings_from_args(args)


register_kind(
    SweepKind(
        "variability",
        "Fig. 11: RMSE distribution per sigma(V_TH), Monte Carlo trials",
        variability_cell,
        _args,
        _build,
        default_trials=20,
        defaults=DEFAULTS,
    )
)
