"""The ``precision`` sweep kind (Fig. 10): accuracy and energy per bit width of the DAC, log-ADC and mean."""

from __future__ import annotations

from typing import Any

from cimloc.studies.errors import StudyError
from cimloc.studies.kinds.cells import DEFAULTS, cell_scene, cim_map_and_config, cim_row
from cimloc.studies.kinds.options import add_cim_mode_arg, add_common_settings, cim_settings_from_args
from cimloc.studies.kinds.registry import SweepKind, parse_list, register_kind
from cimloc.studies.spec import Cell

#: Bit width standing for "fp" in the emulator (its converters and programming go up to 16 bits).
FP_BITS = 16


def precision_cell(cell: Cell) -> list[dict[str, Any]]:
    """Fig. 10: one converter (``param`` = dac, adc or mean) at ``bits``, the others at 16 bits.

    ``bits = "fp"`` puts the swept converter at 16 bits too: the emulator's floating-point
    limit (DAC steps of (range)/65535, mean steps of 18 uV), the reference every finite
    width is compared with: the same map, array, programming draws and filter seeds.
    """
    param, bits = cell.params["param"], cell.params["bits"]
    b = FP_BITS if str(bits) == "fp" else int(bits)
    sd = cell_scene(cell)
    widths = {"dac_bits": FP_BITS, "adc_bits": FP_BITS, "mean_bits": FP_BITS}
    widths[f"{param}_bits"] = b
    model, cfg = cim_map_and_config(cell, sd, **widths)
    row = cim_row(cell, model, cfg, sd)
    row.update({k: float(v) for k, v in widths.items()})
    return [row]


def _args(p):
    add_cim_mode_arg(p)
    p.add_argument("--param", default="dac,adc,mean", help="dac, adc, mean or a comma list")
    p.add_argument("--bits", default="2,4,6,8,12,16,fp", help="bit widths; fp = floating point (16-bit limit)")
    add_common_settings(p)


def _build(args):
    params = parse_list(args.param, field="--param")
    bad = [x for x in params if x not in ("dac", "adc", "mean")]
    if bad:
        raise StudyError(f"{bad} not among dac, adc, mean", field="--param")
    bits = parse_list(args.bits, field="--bits", convert=int, allowed=("fp",))
    if any(isinstance(b, int) and not 1 <= b <= 16 for b in bits):
        raise StudyError(f"bit widths {list(bits)} must be 1..16 or fp", field="--bits")
    return {"param": params, "bits": bits}, cim_settings_from_args(args)


register_kind(
    SweepKind(
        "precision",
        "Fig. 10: RMSE per bit width of the DAC, log-ADC and mean programming",
        precision_cell,
        _args,
        _build,
        defaults=DEFAULTS,
    )
)
