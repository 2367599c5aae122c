"""From a point cloud to a likelihood backend: map fitting and backend construction for the filter.

The CLI (``cimloc map``, ``cimloc localize``), the demo, the benchmarks and the accuracy
studies build their maps and backends here, so that every one of them uses the same
two named CIM modes (DESIGN.md, "What the device's width means for the map"):

- ``"paper"`` -- the paper's mode: the HMGM's widths are chosen in metres (cm-scale, so the
  map can hold a room's geometry); the array is given those widths at the DAC scale of
  the whole map, which the shipped device does not have: the device's physics only shapes
  the curve of eq. 10.  ``CimConfig.width_mode = "metres"``, no banking.
- ``"banked"`` -- the physically consistent mode: the map is tiled so that the card's
  widths divided by the DAC scale of one tile (``sigma_V / s``) are cm-scale, the HMGM is
  fitted with exactly those widths (``HMGM.from_device_card``), and the array holds one
  bank of columns per tile (``CimConfig.width_mode = "device"``, banking on).

Results are always labelled with the mode; the two are never mixed.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from cimloc.errors import InputError
from cimloc.localize.backends import CimLikelihood, MapLikelihood

BACKENDS = ("gmm", "hmgm", "cim")
CIM_MODES = ("paper", "banked")
MODELS = ("hmgm", "gmm")

#: Paper's-mode widths (eq. 10, metres): components about 4.5 cm to their e^-2 level.
PAPER_SIGMA_M = 0.01
PAPER_ALPHA_M = 0.05
#: Banked mode: tile edge (m).  The shipped card's widths over one tile give components of
#: about the same extent as the paper's-mode ones (DESIGN.md: ~22 % of the range to e^-2).
BANK_TILE_M = 0.5
#: Banked mode: DAC bits (a 64^3 table per bank keeps hundreds of banks in memory; 8 mm steps
#: over a 0.5 m tile).
BANK_DAC_BITS = 6
#: Columns per map component when the column budget follows the map (weights in steps of 1/2
#: of the mean weight; the array's power barely grows with its columns, Sec. VI).
COLUMNS_PER_COMPONENT = 2
#: Default number of components of a map fitted for localization.
DEFAULT_COMPONENTS = 512
#: GMM baseline: covariance floor added to every component (m^2), a standard deviation of at
#: least 1 cm along every axis, the depth noise of a Kinect at about 2 m.  With scikit-learn's
#: 1e-6 (1 mm) a component fitted on a flat patch of 40 points is a few mm thin, and the
#: filter's likelihood punishes the sensor's own noise: on scene 03 (local, 100 particles,
#: 512 components) the ATE is 0.062 m with 1e-6 and 0.040 / 0.041 / 0.041 m (seeds 0, 1, 2)
#: with 1e-4 (0.041 m with 4e-4).
GMM_REG_COVAR_M2 = 1e-4


class PipelineError(InputError):
    """Unknown backend, model or CIM mode, or a map that does not fit the backend asked for."""


def _check(value: str, allowed: tuple, field: str) -> str:
    if value not in allowed:
        raise PipelineError(f"{field} = {value!r}; expected one of {list(allowed)}", field=field)
    return value


def banked_tiles(bounds: np.ndarray, tile_m: float = BANK_TILE_M) -> tuple[int, int, int]:
    """Tiles per axis so that no tile is longer than ``tile_m`` metres."""
    ext = np.asarray(bounds, dtype=np.float64)[1] - np.asarray(bounds, dtype=np.float64)[0]
    return tuple(int(max(1, np.ceil(e / tile_m))) for e in ext)


def cim_config(
    cim_mode: str,
    bounds: np.ndarray | None = None,
    *,
    preset: str = "fgcim45",
    vth_sigma_mV: float = 0.0,
    tile_m: float = BANK_TILE_M,
    dac_bits: int | None = None,
    n_components: int | None = None,
    columns: int | None = None,
):
    """The :class:`cimloc.cim.CimConfig` of one CIM mode, from a preset.

    Parameters
    ----------
    cim_mode : {"paper", "banked"}
    bounds : (2, 3) array
        The map's bounding box (needed for the banked tiling).
    preset : str
        Hardware preset (default ``fgcim45``).
    vth_sigma_mV : float
        Device-to-device sigma(V_TH), millivolts.
    tile_m : float
        Banked mode: longest tile edge (m).
    dac_bits : int, optional
        Override the preset's DAC resolution (banked default :data:`BANK_DAC_BITS`).
    n_components : int, optional
        Components of the map to program.  The column budget then defaults to
        ``max(preset columns, COLUMNS_PER_COMPONENT * n_components)`` with at least one column
        per component: the paper's 100-column array holds at most 100 components, and a
        map with more would silently lose the lighter ones.
    columns : int, optional
        Explicit column budget (overrides the default above; ``100`` is the paper's array).
    """
    from cimloc.cim import load_preset

    _check(cim_mode, CIM_MODES, "cim_mode")
    if not (np.isfinite(vth_sigma_mV) and vth_sigma_mV >= 0):
        raise PipelineError(f"vth_sigma_mV = {vth_sigma_mV!r}; expected >= 0 millivolts", field="vth_sigma_mV")
    cfg = load_preset(preset)
    cfg = replace(cfg, variability=replace(cfg.variability, sigma_vth_V=float(vth_sigma_mV) * 1e-3))
    if columns is None and n_components is not None:
        columns = max(cfg.columns, COLUMNS_PER_COMPONENT * int(n_components))
    if columns is not None:
        cfg = replace(cfg, columns=int(columns), min_columns_per_component=1 if columns >= (n_components or 0) else 0)
    if cim_mode == "paper":
        cfg = replace(cfg, width_mode="metres", banking=replace(cfg.banking, enabled=False))
        if dac_bits is not None:
            cfg = replace(cfg, dac=replace(cfg.dac, bits=int(dac_bits)))
        return cfg
    if bounds is None:
        raise PipelineError("the banked mode needs the map's bounds to tile it", field="bounds")
    tiles = banked_tiles(bounds, tile_m)
    bits = BANK_DAC_BITS if dac_bits is None else int(dac_bits)
    overlap = 0.1 * float(tile_m)  # a larger overlap needs V_TH shifts beyond the preset's +-0.6 V
    return replace(
        cfg,
        width_mode="device",
        dac=replace(cfg.dac, bits=bits),
        banking=replace(cfg.banking, enabled=True, tiles=tiles, overlap_m=(overlap,) * 3),
    )


def fit_map(
    points: np.ndarray,
    model: str = "hmgm",
    *,
    n_components: int = DEFAULT_COMPONENTS,
    cim_mode: str = "paper",
    sigma_m: float = PAPER_SIGMA_M,
    alpha_m: float = PAPER_ALPHA_M,
    preset: str = "fgcim45",
    tile_m: float = BANK_TILE_M,
    max_iter: int = 50,
    seed: int = 0,
    desc: str | None = None,
):
    """Fit the map a localization run uses from world-frame ``points (P, 3)``.

    ``model="gmm"`` fits the conventional full-covariance GMM baseline.  ``model="hmgm"``
    fits the HMGM with the widths of ``cim_mode``: chosen in metres (``"paper"``) or the
    device card's over one tile's DAC scale (``"banked"``, physically consistent).
    """
    from cimloc import maps

    _check(model, MODELS, "model")
    pts = np.asarray(points, dtype=np.float64)
    n = int(min(n_components, max(1, pts.shape[0] // 4)))
    if model == "gmm":
        gmm = maps.GMM(
            n_components=n, covariance_type="full", max_iter=max_iter, reg_covar=GMM_REG_COVAR_M2, random_state=seed
        )
        return gmm.fit(pts, desc=desc)
    _check(cim_mode, CIM_MODES, "cim_mode")
    if cim_mode == "paper":
        return maps.HMGM(n, sigma_m, alpha_m, max_iter=max_iter, random_state=seed).fit(pts, desc=desc)
    from cimloc.cim import device_scale_V_per_m, load_card

    bounds = np.stack([pts.min(axis=0), pts.max(axis=0)])
    cfg = cim_config("banked", bounds, preset=preset, tile_m=tile_m)
    card = load_card(cfg.device_card)
    scale = device_scale_V_per_m(bounds, cfg)
    hm = maps.HMGM.from_device_card(card, scale, n_components=n, max_iter=max_iter, random_state=seed)
    return hm.fit(pts, desc=desc)


def load_map(path) -> Any:
    """Read a map written by ``cimloc map`` / ``cimloc fit``: an HMGM or a GMM, told apart by its kind."""
    from cimloc import maps
    from cimloc.errors import FormatError

    errors = []
    for cls in (maps.HMGM, maps.GMM):
        try:
            return cls.load(path)
        except FormatError as exc:
            if getattr(exc, "field", None) != "kind":
                raise
            errors.append(str(exc))
    raise PipelineError(f"neither an HMGM nor a GMM map ({errors[0]})", path=path, field="kind")


def map_kind(model: Any) -> str:
    """``"hmgm"`` or ``"gmm"`` for a fitted map."""
    from cimloc import maps

    return "hmgm" if isinstance(model, maps.HMGM) else "gmm"


def cim_mode_of(model: Any) -> str:
    """The CIM mode an HMGM was fitted for: ``"banked"`` for device widths, else ``"paper"``."""
    return "banked" if getattr(model, "width_mode", "metres") == "device" else "paper"


def build_backend(
    name: str,
    model: Any,
    *,
    preset: str = "fgcim45",
    vth_sigma_mV: float = 0.0,
    seed: int = 0,
    tile_m: float = BANK_TILE_M,
    columns: int | None = None,
):
    """The likelihood backend ``name`` over a fitted map.

    ``gmm`` needs a GMM map, ``hmgm`` and ``cim`` an HMGM; ``cim`` programs the HMGM onto the
    emulated array of ``preset`` in the mode the map was fitted for (device widths ->
    banked, metres -> the paper's mode), with sigma(V_TH) = ``vth_sigma_mV`` sampled from
    ``seed``, and evaluates it by the lookup-table path.  The column budget follows the map
    (:func:`cim_config`) unless ``columns`` is given.
    """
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
    from cimloc.cim import program_array

    mode = cim_mode_of(model)
    cfg = cim_config(
        mode,
        model.bounds_,
        preset=preset,
        vth_sigma_mV=vth_sigma_mV,
        tile_m=tile_m,
        n_components=model.n_components,
        columns=columns,
    )
    array = program_array(model, config=cfg, seed=seed, variability=vth_sigma_mV > 0)
    return CimLikelihood(array, name="cim", cim_mode=mode)
