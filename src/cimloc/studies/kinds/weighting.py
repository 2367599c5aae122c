"""The ``weighting`` sweep kind: the paper's eq. 15 against the Bayesian weight rule, end to end.

Every cell runs one backend (grid parameter ``likelihood``: ``hmgm``, the float map, or ``cim``, the array at
``vth_sigma_mV``) with one weight rule (``bayesian`` or ``eq15``,
:mod:`cimloc.localize.weighting`).  The cells of one scene share one map (an HMGM fitted in
the sweep's ``cim_mode``, so the float backend and the array evaluate the same mixture),
and cells of one trial share the filter's and the array's seeds (common random numbers):
the two rules see the same map, sequence, sensor noise, particles' initial draw and
threshold-voltage draw, so a difference between them comes from the rule alone.

Eq. 15's model score is measured in amperes: the array's summed column current for
``cim``, and for ``hmgm`` the density read as the current of a chip with the device card's
peak current (:func:`cimloc.localize.weighting.float_map_log_unit`).
"""

from __future__ import annotations

from typing import Any

from cimloc.localize.config import WEIGHTINGS
from cimloc.studies.errors import StudyError
from cimloc.studies.kinds.cells import (
    DEFAULTS,
    cell_scene,
    check_cim_mode,
    cim_backend,
    cim_map_and_config,
    localize,
    setting,
)
from cimloc.studies.kinds.options import add_common_settings, settings_from_args
from cimloc.studies.kinds.registry import SweepKind, parse_list, register_kind
from cimloc.studies.spec import Cell

#: Backends the kind compares the rules on.
BACKENDS = ("hmgm", "cim")


#: What a cell reads when the settings lack it: the localization kinds' defaults and sigma(V_TH) in mV.
WEIGHTING_DEFAULTS: dict[str, Any] = {**DEFAULTS, "vth_sigma_mV": 20.0}


def weighting_cell(cell: Cell) -> list[dict[str, Any]]:
    """One backend with one weight rule on the scene's shared map; accuracy metrics."""
    from cimloc.localize.backends import MapLikelihood

    rule, backend_name = str(cell.params["weighting"]), str(cell.params["likelihood"])
    sd = cell_scene(cell)
    vth = float(cell.settings.get("vth_sigma_mV", WEIGHTING_DEFAULTS["vth_sigma_mV"]))
    model, cfg = cim_map_and_config(cell, sd, vth_sigma_mV=vth)
    if backend_name == "cim":
        backend = cim_backend(cell, model, cfg)
    else:
        backend = MapLikelihood(model, "hmgm")
    row = localize(cell, backend, sd, model.means_, weighting=rule)
    row.update(
        {
            "cim_mode": check_cim_mode(str(setting(cell, "cim_mode")), "cim_mode"),
            "vth_sigma_mV": vth if backend_name == "cim" else 0.0,
            "eq15_log_unit": float(backend.eq15_log_unit),
        }
    )
    return [row]


def _args(p):
    p.add_argument("--weightings", default="bayesian,eq15", help="weight rules: bayesian, eq15 or both")
    p.add_argument("--backends", default="hmgm,cim", help="backends: hmgm, cim or both")
    p.add_argument(
        "--cim-mode",
        default="banked",
        dest="cim_mode",
        help="the map's and array's CIM mode: banked or paper (default: %(default)s)",
    )
    p.add_argument("--vth-sigma-mv", type=float, default=20.0, help="sigma(V_TH) of the cim backend (mV)")
    add_common_settings(p)


def _build(args):
    rules = parse_list(args.weightings, field="--weightings")
    bad = [r for r in rules if r not in WEIGHTINGS]
    if bad:
        raise StudyError(f"weight rules {bad} not among {list(WEIGHTINGS)}", field="--weightings")
    backends = parse_list(args.backends, field="--backends")
    bad = [b for b in backends if b not in BACKENDS]
    if bad:
        raise StudyError(f"backends {bad} not among {list(BACKENDS)}", field="--backends")
    if not 0 <= args.vth_sigma_mv <= 200:
        raise StudyError(f"sigma(V_TH) {args.vth_sigma_mv} mV must be within 0..200", field="--vth-sigma-mv")
    s = settings_from_args(args)
    s["cim_mode"] = check_cim_mode(args.cim_mode, "--cim-mode")
    s["vth_sigma_mV"] = float(args.vth_sigma_mv)
    return {"weighting": rules, "likelihood": backends}, s


register_kind(
    SweepKind(
        "weighting",
        "eq. 15 against the Bayesian weight rule on the same maps, seeds and sequences (hmgm, cim)",
        weighting_cell,
        _args,
        _build,
        default_scenes=("scene03",),
        default_trials=3,
        defaults=WEIGHTING_DEFAULTS,
    )
)
