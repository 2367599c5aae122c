"""From world coordinates to gate voltages: the DAC mapping and the consistency of widths.

The DACs map ``V = V_lo + s (x - x_lo)`` per axis, with the scale ``s`` (V/m) chosen so
that the map's bounding box -- or, when banked, one tile of it -- fills the DAC range
``[V_lo, V_hi]``.  Substituting ``d_V = s d_m`` in eq. 10 shows that a component of the
array has the world widths ``sigma_V / s`` and ``alpha_V / s``
(:func:`cimloc.maps.hmg.widths_from_device`).  Two width modes:

- ``"device"`` (physically consistent): the map must have been fitted with exactly those
  widths; any other map is refused with a message that gives the widths to refit with.
- ``"metres"`` (the paper's mode): the widths were chosen in metres; the array is given
  ``sigma_m * s`` and ``alpha_m * s`` volts, which the shipped device does not have -- the
  device's physics then only shapes the curve (eq. 10), and the array is labelled so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cimloc.cim.config import CimConfig
from cimloc.cim.errors import CimError
from cimloc.maps.hmg import widths_from_device

__all__ = ["DacMapping", "dac_mapping", "device_scale_V_per_m", "device_widths_m", "array_widths_V"]


@dataclass(frozen=True)
class DacMapping:
    """How world coordinates reach the gates.

    Attributes
    ----------
    lo_m : numpy.ndarray, shape (3,)
        Lower corner of the mapped box (m).
    tile_m : numpy.ndarray, shape (3,)
        Tile size per axis (m); the box is ``tiles * tile_m``.
    tiles : numpy.ndarray of int64, shape (3,)
        Tiles per axis (1, 1, 1 when not banked).
    v_lo_V, v_hi_V : float
        DAC range (V).
    bits : int
        DAC resolution.
    """

    lo_m: np.ndarray
    tile_m: np.ndarray
    tiles: np.ndarray
    v_lo_V: float
    v_hi_V: float
    bits: int

    @property
    def scale_V_per_m(self) -> np.ndarray:
        """DAC scale ``s`` per axis (V/m)."""
        return (self.v_hi_V - self.v_lo_V) / self.tile_m

    @property
    def hi_m(self) -> np.ndarray:
        """Upper corner of the mapped box (m)."""
        return self.lo_m + self.tiles * self.tile_m

    @property
    def n_banks(self) -> int:
        return int(np.prod(self.tiles))

    @property
    def lsb_V(self) -> float:
        return (self.v_hi_V - self.v_lo_V) / ((1 << self.bits) - 1)

    def bank_index(self, tile_idx) -> np.ndarray:
        """Flat bank index of tile indices ``(..., 3)``: ``(tx * Ty + ty) * Tz + tz``."""
        t = np.asarray(tile_idx, dtype=np.int64)
        return (t[..., 0] * self.tiles[1] + t[..., 1]) * self.tiles[2] + t[..., 2]

    def tile_of_bank(self, bank: int) -> np.ndarray:
        """Tile indices (3,) of flat bank index ``bank``."""
        return np.array(np.unravel_index(int(bank), tuple(self.tiles)), dtype=np.int64)

    def tile_lo_m(self, bank: int) -> np.ndarray:
        """Lower corner (m) of the tile of ``bank``."""
        return self.lo_m + self.tile_of_bank(bank) * self.tile_m

    def to_voltage(self, x_m, bank: int = 0) -> np.ndarray:
        """Gate voltage (V) of world points ``x_m (..., 3)`` in the frame of ``bank``'s tile (unclipped)."""
        return self.v_lo_V + self.scale_V_per_m * (np.asarray(x_m, dtype=np.float64) - self.tile_lo_m(bank))


def _check_bounds(bounds) -> np.ndarray:
    b = np.asarray(bounds, dtype=np.float64)
    if b.shape != (2, 3) or not np.all(np.isfinite(b)):
        raise CimError(f"map bounds must be a finite (2, 3) array, got shape {b.shape}", field="bounds_")
    ext = b[1] - b[0]
    if np.any(ext <= 0):
        raise CimError(
            f"map bounding box must have positive extent on every axis, got extents {ext.tolist()} m", field="bounds_"
        )
    return b


def dac_mapping(bounds, config: CimConfig) -> DacMapping:
    """The DAC mapping of a map with bounding box ``bounds (2, 3)`` under ``config``.

    Without banking the box fills the DAC range; with banking each of the
    ``config.banking.tiles`` tiles does.
    """
    b = _check_bounds(bounds)
    tiles = np.array(config.banking.tiles if config.banking.enabled else (1, 1, 1), dtype=np.int64)
    return DacMapping(
        lo_m=b[0].copy(),
        tile_m=(b[1] - b[0]) / tiles,
        tiles=tiles,
        v_lo_V=float(config.dac.v_lo_V),
        v_hi_V=float(config.dac.v_hi_V),
        bits=int(config.dac.bits),
    )


def device_scale_V_per_m(bounds, config: CimConfig) -> np.ndarray:
    """DAC scale ``s`` (V/m, per axis) the array will use for a map with these bounds.

    Fit a physically consistent map with ``sigma_m = card.sigma_V / s``, ``alpha_m =
    card.alpha_V / s`` (``HMGM.from_device_card(card, scale_V_per_m=s)``).
    """
    return dac_mapping(bounds, config).scale_V_per_m


def device_widths_m(card, bounds, config: CimConfig):
    """The map widths (m) a physically consistent map needs: ``card widths / s`` per axis."""
    return widths_from_device(card.sigma_V, card.alpha_V, device_scale_V_per_m(bounds, config))


def array_widths_V(
    map_sigma_m, map_alpha_m, card, mapping: DacMapping, width_mode: str, n_components: int, rtol: float = 1e-6
):
    """Per-component widths in volts, shape (M, 3) each, checked against the width mode.

    Parameters
    ----------
    map_sigma_m, map_alpha_m : array_like, shape (3,) or (M, 3)
        The map's widths (m).
    card
        Device card (``sigma_V``, ``alpha_V``).
    mapping : DacMapping
    width_mode : str
        ``"device"`` or ``"metres"`` (see the module docstring).
    n_components : int
    rtol : float
        Relative tolerance of the consistency check in device mode.

    Returns
    -------
    sigma_V, alpha_V : numpy.ndarray, shape (M, 3)

    Raises
    ------
    CimError
        In device mode, when the map's widths are not the card's divided by the DAC scale;
        the message gives the widths and the scale to refit with.
    """
    s = mapping.scale_V_per_m
    sig = np.broadcast_to(np.asarray(map_sigma_m, dtype=np.float64), (n_components, 3))
    alp = np.broadcast_to(np.asarray(map_alpha_m, dtype=np.float64), (n_components, 3))
    if width_mode == "metres":
        return sig * s, alp * s
    if width_mode != "device":
        raise CimError(f"width mode must be 'device' or 'metres', got {width_mode!r}", field="width_mode")
    want_s, want_a = widths_from_device(card.sigma_V, card.alpha_V, s)
    ok = np.allclose(sig, want_s[None, :], rtol=rtol, atol=0.0) and np.allclose(
        alp, want_a[None, :], rtol=rtol, atol=0.0
    )
    if not ok:
        got_s = np.unique(np.round(sig, 9), axis=0).tolist()[:3]
        got_a = np.unique(np.round(alp, 9), axis=0).tolist()[:3]
        raise CimError(
            f"the map's widths sigma={got_s} m, alpha={got_a} m are not the device-consistent "
            f"widths card.sigma_V/s = {np.round(want_s, 9).tolist()} m, card.alpha_V/s = "
            f"{np.round(want_a, 9).tolist()} m for the DAC scale s = {np.round(s, 6).tolist()} V/m "
            f"(DAC range [{mapping.v_lo_V}, {mapping.v_hi_V}] V over tiles of "
            f"{np.round(mapping.tile_m, 6).tolist()} m); refit the map with "
            f"HMGM.from_device_card(card, scale_V_per_m={np.round(s, 9).tolist()}) "
            f"(cimloc fit --device-card CARD), bank it (banking.tiles) for narrower components, "
            f"or program it in the paper's mode (width_mode='metres')",
            field="width_mode",
        )
    return np.broadcast_to(np.asarray(card.sigma_V, dtype=np.float64), (n_components, 3)).copy(), np.broadcast_to(
        np.asarray(card.alpha_V, dtype=np.float64), (n_components, 3)
    ).copy()
