"""The two CIM modes: the array configuration of a mode, and the map fitted for it.

Every caller that puts a map on the array -- ``cimloc map``, ``cimloc localize``, the demo,
the benchmarks, the sweeps and the energy workload -- builds its configuration and fits its
map here, so the same mode, bounds and preset always give the same array:

- ``"paper"`` -- the paper's mode: the HMGM's widths are chosen in metres (cm-scale, so the
  map can hold a room's geometry); the array is given those widths at the DAC scale of the
  whole map, which the shipped device does not have: the device's physics only shapes the
  curve of eq. 10.  ``CimConfig.width_mode = "metres"``, no banking.
- ``"banked"`` -- the physically consistent mode: the map's box is cut into tiles of at most
  ``tile_m`` metres (:func:`banked_tiles`), the HMGM is fitted with the card's widths divided
  by the DAC scale of one tile (``sigma_V / s``, :meth:`cimloc.maps.HMGM.from_device_card`),
  and the array holds one bank of columns per tile (``CimConfig.width_mode = "device"``,
  banking on).

Results are always labelled with the mode; the two are never mixed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cimloc.cim.config import CimConfig, load_preset
from cimloc.cim.errors import CimError

__all__ = [
    "CIM_MODES",
    "MODELS",
    "PAPER_SIGMA_M",
    "PAPER_ALPHA_M",
    "BANK_TILE_M",
    "BANK_DAC_BITS",
    "BANK_OVERLAP",
    "COLUMNS_PER_COMPONENT",
    "DEFAULT_COMPONENTS",
    "MAP_LIKELIHOOD_RTOL",
    "GMM_REG_COVAR_M2",
    "ModeError",
    "banked_tiles",
    "mode_config",
    "fit_map",
    "default_components",
    "fit_map_cloud",
    "cim_mode_of",
]

#: The two named ways to put a map on the array (see the module docstring).
CIM_MODES = ("paper", "banked")
#: Map models: the HMGM and the conventional full-covariance GMM baseline.
MODELS = ("hmgm", "gmm")

#: Paper's-mode widths (eq. 10, metres): components about 4.5 cm to their e^-2 level.
PAPER_SIGMA_M = 0.01
PAPER_ALPHA_M = 0.05
#: Banked mode: tile edge (m).  The shipped card's widths over one tile give components of
#: about the same extent as the paper's-mode ones (~22 % of the range to e^-2).
BANK_TILE_M = 0.5
#: Banked mode: DAC bits (a 64^3 table per bank keeps hundreds of banks in memory; 8 mm steps
#: over a 0.5 m tile).
BANK_DAC_BITS = 6
#: Banked mode: margin around a tile, as a fraction of the tile edge, within which the
#: neighbours' components are also held (a larger one needs V_TH shifts beyond the preset's
#: +-0.65 V).
BANK_OVERLAP = 0.1
#: Columns per map component when the column budget follows the map (weights in steps of 1/2
#: of the mean weight; the array's power barely grows with its columns, Sec. VI).
COLUMNS_PER_COMPONENT = 2
#: Default number of components of a map fitted for localization.
DEFAULT_COMPONENTS = 512
#: The likelihood tolerance an HMGM fitted for localization carries (``HMGM.likelihood_rtol``,
#: saved with the map): each pixel's density at most one part in a million below the exact
#: mixture sum, never above.  A particle's log-likelihood over N pixels moves by at most
#: N x 1e-6 nats, far below what the fitted map knows (its widths and weights to a few per
#: cent); the terms it leaves out make global localization's first frames (20,000 particles,
#: most of their pixels in free space among many components' tails) 1.15-1.3x faster.
#: ``HMGM`` itself defaults to the exact sum, as its fit and its model score do.
MAP_LIKELIHOOD_RTOL = 1e-6
#: GMM baseline: covariance floor added to every component (m^2), a standard deviation of at
#: least 1 cm along every axis, the depth noise of a Kinect at about 2 m.  With scikit-learn's
#: 1e-6 (1 mm) a component fitted on a flat patch of 40 points is a few mm thin, and the
#: filter's likelihood punishes the sensor's own noise (the scene 03 study in
#: :mod:`cimloc.studies.accuracy` compares the two).
GMM_REG_COVAR_M2 = 1e-4


class ModeError(CimError):
    """Unknown CIM mode or map model, or settings a mode cannot be built from."""


def _check(value: str, allowed: tuple, field: str) -> str:
    if value not in allowed:
        raise ModeError(f"{field} = {value!r}; expected one of {list(allowed)}", field=field)
    return value


def banked_tiles(bounds, tile_m: float | None = BANK_TILE_M) -> tuple[int, int, int]:
    """Tiles per axis so that no tile of the box ``bounds (2, 3)`` is longer than ``tile_m`` metres.

    The count is ``ceil(extent / tile_m)``, less a relative 1e-9 of a tile so that an extent
    that is a whole number of tiles up to rounding (1.1 m / 0.1 m) is not given one more.
    ``tile_m = None`` is one tile over the whole box.
    """
    if tile_m is None:
        return (1, 1, 1)
    if not (np.isfinite(tile_m) and tile_m > 0):
        raise ModeError(f"tile_m = {tile_m!r}; expected a positive tile edge in metres", field="tile_m")
    b = np.asarray(bounds, dtype=np.float64)
    ext = b[1] - b[0]
    return tuple(int(max(1, math.ceil(float(e) / float(tile_m) - 1e-9))) for e in ext)


def mode_config(
    cim_mode: str,
    bounds=None,
    *,
    preset: str | CimConfig = "fgcim45",
    vth_sigma_mV: float | None = None,
    tile_m: float | None = BANK_TILE_M,
    dac_bits: int | None = None,
    adc_bits: int | None = None,
    mean_bits: int | None = None,
    n_components: int | None = None,
    columns: int | None = None,
) -> CimConfig:
    """The :class:`cimloc.cim.CimConfig` of one CIM mode, from a preset.

    Parameters
    ----------
    cim_mode : {"paper", "banked"}
    bounds : (2, 3) array
        The map's bounding box (``model.bounds_``; needed for the banked tiling).
    preset : str or CimConfig
        Hardware preset name or file (default ``fgcim45``), or a config to start from.
    vth_sigma_mV : float, optional
        Device-to-device sigma(V_TH), millivolts (default: the preset's).
    tile_m : float or None
        Banked mode: longest tile edge (m); ``None`` is one bank over the whole map.
    dac_bits : int, optional
        DAC resolution (default: the preset's in the paper's mode, :data:`BANK_DAC_BITS` banked).
    adc_bits, mean_bits : int, optional
        Log-ADC resolution and mean-programming precision (default: the preset's).
    n_components : int, optional
        Components of the map to program.  The column budget then defaults to
        ``max(preset columns, COLUMNS_PER_COMPONENT * n_components)``: the paper's 100-column
        array holds at most 100 components, and a map with more would silently lose the
        lighter ones.
    columns : int, optional
        Explicit column budget (overrides the default above; ``100`` is the paper's array).
        Whenever the budget is set here, every component gets at least one column if the
        budget allows it (``min_columns_per_component = 1``).
    """
    _check(cim_mode, CIM_MODES, "cim_mode")
    cfg = load_preset(preset) if isinstance(preset, str) else preset
    if not isinstance(cfg, CimConfig):
        raise ModeError(f"preset = {preset!r}; expected a preset name, a preset file or a CimConfig", field="preset")
    over: dict[str, Any] = {}
    if vth_sigma_mV is not None:
        if not (np.isfinite(vth_sigma_mV) and vth_sigma_mV >= 0):
            raise ModeError(f"vth_sigma_mV = {vth_sigma_mV!r}; expected >= 0 millivolts", field="vth_sigma_mV")
        over["variability.sigma_vth_V"] = float(vth_sigma_mV) * 1e-3
    if columns is None and n_components is not None:
        columns = max(cfg.columns, COLUMNS_PER_COMPONENT * int(n_components))
    if columns is not None:
        over["columns"] = int(columns)
        over["min_columns_per_component"] = 1 if columns >= (n_components or 0) else 0
    if adc_bits is not None:
        over["adc.bits"] = int(adc_bits)
    if mean_bits is not None:
        over["programming.mean_bits"] = int(mean_bits)
    if cim_mode == "paper":
        over.update({"width_mode": "metres", "banking.enabled": False})
        if dac_bits is not None:
            over["dac.bits"] = int(dac_bits)
        return cfg.with_overrides(over)
    if bounds is None:
        raise ModeError("the banked mode needs the map's bounds to tile it", field="bounds")
    overlap = 0.0 if tile_m is None else BANK_OVERLAP * float(tile_m)
    over.update(
        {
            "width_mode": "device",
            "dac.bits": BANK_DAC_BITS if dac_bits is None else int(dac_bits),
            "banking.enabled": True,
            "banking.tiles": banked_tiles(bounds, tile_m),
            "banking.overlap_m": (overlap,) * 3,
        }
    )
    return cfg.with_overrides(over)


def fit_map(
    points: np.ndarray,
    model: str = "hmgm",
    *,
    n_components: int = DEFAULT_COMPONENTS,
    cim_mode: str = "paper",
    sigma_m: float = PAPER_SIGMA_M,
    alpha_m: float = PAPER_ALPHA_M,
    preset: str | CimConfig = "fgcim45",
    tile_m: float | None = BANK_TILE_M,
    config: CimConfig | None = None,
    card=None,
    max_iter: int = 50,
    seed: int = 0,
    desc: str | None = None,
    likelihood_rtol: float = MAP_LIKELIHOOD_RTOL,
):
    """Fit the map of ``cim_mode`` on world-frame ``points (P, 3)``.

    ``model="gmm"`` fits the conventional full-covariance GMM baseline with the
    :data:`GMM_REG_COVAR_M2` floor.  ``model="hmgm"`` fits the HMGM with the widths of
    ``cim_mode``: ``sigma_m`` and ``alpha_m`` in metres (``"paper"``), or the device card's
    divided by the DAC scale the array will use for these points' box (``"banked"``): the
    scale of :func:`mode_config` for ``preset`` and ``tile_m``, or of ``config`` when given
    (any configuration, banked or not).  ``card`` defaults to the configuration's.  At most
    one component per 4 points.  An HMGM carries ``likelihood_rtol`` (:data:`MAP_LIKELIHOOD_RTOL`;
    0 for the exact sum); its fit is exact either way.
    """
    # Imported here: the mode's constants and configuration (the CLI's choices and defaults)
    # need no compiled kernels.
    from cimloc.cim.mapping import device_scale_V_per_m
    from cimloc.device.card import load_card
    from cimloc.maps.gmm import GMM
    from cimloc.maps.hmgm import HMGM

    _check(model, MODELS, "model")
    pts = np.asarray(points, dtype=np.float64)
    n = int(min(n_components, max(1, pts.shape[0] // 4)))
    if model == "gmm":
        gmm = GMM(
            n_components=n, covariance_type="full", max_iter=max_iter, reg_covar=GMM_REG_COVAR_M2, random_state=seed
        )
        return gmm.fit(pts, desc=desc)
    _check(cim_mode, CIM_MODES, "cim_mode")
    if cim_mode == "paper":
        hm = HMGM(n, sigma_m, alpha_m, max_iter=max_iter, random_state=seed, likelihood_rtol=likelihood_rtol)
        return hm.fit(pts, desc=desc)
    bounds = np.stack([pts.min(axis=0), pts.max(axis=0)])
    cfg = mode_config("banked", bounds, preset=preset, tile_m=tile_m) if config is None else config
    card = load_card(cfg.device_card) if card is None else card
    scale = device_scale_V_per_m(bounds, cfg)
    hm = HMGM.from_device_card(
        card, scale, n_components=n, max_iter=max_iter, random_state=seed, likelihood_rtol=likelihood_rtol
    )
    return hm.fit(pts, desc=desc)


def default_components(model: str, n_points: int, voxel_m: float) -> int:
    """``cimloc map``'s component count for a fused cloud of ``n_points`` voxels of ``voxel_m``.

    An HMGM's widths are fixed (by the device card in the banked mode, by the mode's metres
    in the paper's), so it covers a surface only with enough components: one per
    :data:`cimloc.maps.init.SURFACE_PER_COMPONENT_M2` of it
    (:func:`cimloc.maps.init.surface_components`).  A GMM stretches its components along
    the surfaces and keeps :data:`DEFAULT_COMPONENTS`.
    """
    from cimloc.maps.init import surface_components

    _check(model, MODELS, "model")
    return DEFAULT_COMPONENTS if model == "gmm" else surface_components(n_points, voxel_m)


def fit_map_cloud(cloud, model: str = "hmgm", *, voxel_m: float, n_components: int | None = None, **fit_kw):
    """Fit a map as ``cimloc map`` does on a fused cloud in the scene's own frame.

    ``cloud`` is a :class:`cimloc.datasets.fusion.MapCloud` voxelized at ``voxel_m``; the
    map is fitted on its points by :func:`fit_map` (``fit_kw``: ``cim_mode`` defaults to
    ``"banked"`` here, ``cimloc map``'s default) with :func:`default_components` unless
    ``n_components`` is given, and records the cloud's frame
    (:meth:`cimloc.maps.model.MixtureModel.set_frame`).
    """
    if n_components is None:
        n_components = default_components(model, len(cloud), voxel_m)
    fit_kw.setdefault("cim_mode", "banked")
    fitted = fit_map(cloud.points, model, n_components=n_components, **fit_kw)
    return fitted.set_frame(cloud.frame.T_map_world, cloud.frame.gravity_world, cloud.frame.note)


def cim_mode_of(model: Any) -> str:
    """The CIM mode an HMGM was fitted for: ``"banked"`` for device widths, else ``"paper"``."""
    return "banked" if getattr(model, "width_mode", "metres") == "device" else "paper"
