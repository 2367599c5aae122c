"""From a fitted map to a likelihood backend for the filter, and reading maps back.

The CLI (``cimloc localize``), the demo, the benchmarks and the accuracy studies build
their backends here.  The array of the ``cim`` backend is configured by
:func:`cimloc.cim.modes.mode_config` in the CIM mode the map was fitted for
(:func:`cimloc.cim.modes.fit_map`), so every caller programs the same array for the same
map.
"""

from __future__ import annotations

from typing import Any

from cimloc.cim.modes import BANK_TILE_M, cim_mode_of, mode_config
from cimloc.errors import InputError

#: The likelihood backends a map can be given to.
BACKENDS = ("gmm", "hmgm", "cim")


class PipelineError(InputError):
    """Unknown backend, or a map that does not fit the backend asked for."""


def _check(value: str, allowed: tuple, field: str) -> str:
    if value not in allowed:
        raise PipelineError(f"{field} = {value!r}; expected one of {list(allowed)}", field=field)
    return value


def load_map(path) -> Any:
    """Read a map written by ``cimloc map`` / ``cimloc fit``: an HMGM or a GMM, told apart by its kind."""
    from cimloc.errors import FormatError
    from cimloc.maps.gmm import GMM
    from cimloc.maps.hmgm import HMGM

    errors = []
    for cls in (HMGM, GMM):
        try:
            return cls.load(path)
        except FormatError as exc:
            if getattr(exc, "field", None) != "kind":
                raise
            errors.append(str(exc))
    raise PipelineError(f"neither an HMGM nor a GMM map ({errors[0]})", path=path, field="kind")


def map_kind(model: Any) -> str:
    """``"hmgm"`` or ``"gmm"`` for a fitted map."""
    from cimloc.maps.hmgm import HMGM

    return "hmgm" if isinstance(model, HMGM) else "gmm"


def build_backend(
    name: str,
    model: Any,
    *,
    preset: str = "fgcim45",
    vth_sigma_mV: float = 0.0,
    seed: int = 0,
    tile_m: float = BANK_TILE_M,
    columns: int | None = None,
    config=None,
):
    """The likelihood backend ``name`` over a fitted map.

    ``gmm`` needs a GMM map, ``hmgm`` and ``cim`` an HMGM; ``cim`` programs the HMGM onto the
    emulated array of ``preset`` in the mode the map was fitted for (device widths ->
    banked, metres -> the paper's mode), with sigma(V_TH) = ``vth_sigma_mV`` sampled from
    ``seed``, and evaluates it by the lookup-table path.  The column budget follows the map
    (:func:`cimloc.cim.modes.mode_config`) unless ``columns`` is given.  ``config`` is an
    array configuration of the map's mode made by :func:`cimloc.cim.modes.mode_config` with
    further settings (the sweeps' bit widths); it replaces ``preset``, ``vth_sigma_mV``,
    ``tile_m`` and ``columns``.
    """
    # Imported here: the backends' names (the CLI's choices) need no compiled kernels.
    from cimloc.localize.backends import CimLikelihood, MapLikelihood

    _check(name, BACKENDS, "backend")
    kind = map_kind(model)
    if name == "gmm":
        if kind != "gmm":
            raise PipelineError(
                "the gmm backend needs a GMM map; fit one with `cimloc map --model gmm`", field="backend"
            )
        return MapLikelihood(model, "gmm")
    if kind != "hmgm":
        raise PipelineError(
            f"the {name} backend needs an HMGM map; fit one with `cimloc map --model hmgm`", field="backend"
        )
    if name == "hmgm":
        return MapLikelihood(model, "hmgm")
    from cimloc.cim.array import program_array

    mode = cim_mode_of(model)
    if config is None:
        config = mode_config(
            mode,
            model.bounds_,
            preset=preset,
            vth_sigma_mV=vth_sigma_mV,
            tile_m=tile_m,
            n_components=model.n_components,
            columns=columns,
        )
    array = program_array(model, config=config, seed=seed, variability=config.variability.sigma_vth_V > 0)
    return CimLikelihood(array, name="cim", cim_mode=mode, floor_margin_m=floor_margin_m(model))


def floor_margin_m(model) -> float:
    """How far outside the mapped box a pixel still scores by the DACs' clipped conversion (m).

    The distance ``d`` at which the widest component's Gaussian-like function (eq. 10,
    ``g(d) = d^2 / (sigma (alpha + d))``) falls to ``e^-2``: ``d = sigma + sqrt(sigma^2 + 2
    sigma alpha)``, the largest over the axes.  A pixel that near a face of the box (where
    the cloud's outermost walls lie) is within a component's reach of the wall it is clipped
    onto; a farther one gets the floor code (:class:`~cimloc.localize.backends.CimLikelihood`).
    """
    import numpy as np

    sigma = np.max(np.asarray(model.sigma_, dtype=np.float64))
    alpha = np.max(np.asarray(model.alpha_, dtype=np.float64))
    return float(sigma + np.sqrt(sigma * sigma + 2.0 * sigma * alpha))
