"""The ``components`` sweep kind (Fig. 4c and beyond): model score and accuracy of HMGM and GMM maps."""

from __future__ import annotations

import json
from typing import Any

from cimloc.studies.errors import StudyError
from cimloc.studies.kinds.cells import DEFAULTS, cell_map, cell_scene, localize, metres_widths
from cimloc.studies.kinds.options import add_common_settings, settings_from_args
from cimloc.studies.kinds.registry import SweepKind, parse_list, register_kind
from cimloc.studies.spec import Cell


def components_cell(cell: Cell) -> list[dict[str, Any]]:
    """Fig. 4c and beyond: model score (eq. 13) and accuracy of HMGM and GMM with ``components``."""
    sd = cell_scene(cell)
    comps = int(cell.params["components"])
    rows = []
    for model_name in cell.settings.get("models", ("hmgm", "gmm")):
        from cimloc.localize.backends import MapLikelihood

        widths = metres_widths(cell) if model_name == "hmgm" else ("full",)
        model, fit_s = cell_map(cell, model_name, comps, widths)
        row = localize(cell, MapLikelihood(model, model_name), sd, model.means_)
        row.update(
            {
                "model": model_name,
                "model_score": float(model.model_score(sd.map_points)),
                "fit_s": fit_s,
                "em_iterations": float(model.n_iter_),
                "trace_json": json.dumps([float(x) for x in model.trace_]),
            }
        )
        rows.append(row)
    return rows


def _args(p):
    p.add_argument("--components", default="16,32,64,128,256,512,1024", help="numbers of components")
    p.add_argument("--models", default="hmgm,gmm", help="hmgm, gmm or both")
    add_common_settings(p)


def _build(args):
    c = parse_list(args.components, field="--components", convert=int)
    if any(v < 1 for v in c):
        raise StudyError(f"component counts {list(c)} must be positive", field="--components")
    models = parse_list(args.models, field="--models")
    if any(m not in ("hmgm", "gmm") for m in models):
        raise StudyError(f"models {list(models)}; expected hmgm and/or gmm", field="--models")
    s = settings_from_args(args)
    s["models"] = list(models)
    return {"components": c}, s


register_kind(
    SweepKind(
        "components",
        "Fig. 4c+: model score and accuracy against components, HMGM and GMM",
        components_cell,
        _args,
        _build,
        defaults=DEFAULTS,
    )
)
