"""The data converters around the array: input DACs, the TIA and the logarithmic ADC (eq. 14).

Each converter is one scalar ``@njit`` kernel (called from the compiled evaluation paths,
so the direct path and the lookup-table path share the very same arithmetic and agree bit
for bit) plus a NumPy wrapper for callers outside compiled code.

DAC (per axis).  The coordinate range ``[lo, lo + n_tiles * tile_m]`` is cut into
``n_tiles`` tiles (one tile when the array is not banked); the tile index is the coarse
part of the coordinate, and the position inside the tile is rounded to one of
``2^b`` codes, code ``c`` driving ``V = v_lo + c * lsb``.  Coordinates outside the range
are clipped to its edge and counted.

Log-ADC (eq. 14).  The TIA turns the summed column current into ``V_IN = R I_LL``; the
N-bit log-ADC outputs the code whose bits ``b_{N-1} .. b_0`` satisfy
``log_C(V_IN / V_range * C) = sum_i b_i 2^(i - N)``, i.e. the fraction
``1 + ln(V_IN / V_range) / ln C`` of full scale, floored to N bits.  Inputs below
``V_range / C`` read as code 0, inputs at or above ``V_range`` as ``2^N - 1``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "dac_locate",
    "dac_voltage",
    "log_adc_code",
    "log_adc_level",
    "tia_voltage",
    "dac_locate_nb",
    "dac_code_nb",
    "dac_voltage_nb",
    "log_adc_code_nb",
    "nonfinite3_nb",
]


@njit(cache=True, inline="always", error_model="numpy")
def dac_locate_nb(x, lo, inv_tile, n_tiles, max_code):
    """Compiled DAC quantizer of one coordinate: ``(tile, code, clipped)``.

    Branch-free so the lookup loop vectorizes: ``r = (x - lo) / tile`` (in tiles),
    ``u = clip(r, 0, n_tiles)``, ``tile = min(floor(u), n_tiles - 1)``,
    ``code = floor((u - tile) * max_code + 1/2)``.  A non-finite ``x`` gives a valid
    code (never an out-of-range index) and counts as clipped.

    Parameters
    ----------
    x : float
        Coordinate (m), finite.
    lo : float
        Lower edge of the mapped range (m).
    inv_tile : float
        Inverse tile size (1/m); the whole range is ``n_tiles`` tiles.
    n_tiles : int
        Number of tiles along this axis (1 when not banked).
    max_code : int
        ``2^b - 1``.

    Returns
    -------
    tile : int
        Tile index in ``[0, n_tiles)`` (the coarse part).
    code : int
        DAC code in ``[0, max_code]`` (the fine part), rounded to nearest.
    clipped : bool
        Whether ``x`` lay outside the range and was clipped to its edge.
    """
    r = (x - lo) * inv_tile
    ntf = float(n_tiles)
    u = r if r > 0.0 else 0.0
    u = u if u < ntf else ntf
    t = min(np.int64(u), n_tiles - 1)
    code = np.int64((u - t) * max_code + 0.5)
    return t, code, (r < 0.0) | (r > ntf) | (r != r)


@njit(cache=True, inline="always", error_model="numpy")
def dac_code_nb(x, lo, inv_tile, max_code):
    """Compiled DAC quantizer of one coordinate over a single tile: ``(code, clipped)``.

    The same arithmetic as :func:`dac_locate_nb` with ``n_tiles = 1`` (the tile index is
    then 0 and ``u - 0`` is ``u`` exactly), without the tile bookkeeping.
    """
    r = (x - lo) * inv_tile
    u = r if r > 0.0 else 0.0
    u = u if u < 1.0 else 1.0
    return np.int64(u * max_code + 0.5), (r < 0.0) | (r > 1.0) | (r != r)


@njit(cache=True, inline="always", error_model="numpy")
def nonfinite3_nb(x, y, z):
    """Whether a point has a non-finite coordinate: ``v - v`` is 0 exactly for finite ``v``
    and NaN otherwise, so the test is a few vector operations inside the quantizing loop."""
    return ((x - x) + (y - y) + (z - z)) != 0.0


@njit(cache=True, inline="always", error_model="numpy")
def dac_voltage_nb(code, v_lo, lsb):
    """Compiled DAC output voltage (V) of ``code``: ``v_lo + code * lsb``."""
    return v_lo + code * lsb


@njit(cache=True, inline="always", error_model="numpy")
def log_adc_code_nb(v_in, v_range, inv_ln_c, levels):
    """Compiled N-bit logarithmic ADC of eq. 14: the code of input voltage ``v_in``.

    ``code = floor(2^N (1 + ln(v_in / v_range) / ln C))`` clipped to ``[0, 2^N - 1]``
    (``inv_ln_c = 1 / ln C``, ``levels = 2^N``); ``v_in <= 0`` reads as code 0.
    """
    if not v_in > 0.0:
        return 0
    f = 1.0 + math.log(v_in / v_range) * inv_ln_c
    q = math.floor(f * levels)
    if q < 0.0:
        return 0
    if q > levels - 1:
        return levels - 1
    return int(q)


def dac_locate(x, lo, tile_m, n_tiles, bits):
    """Quantize coordinates for the DAC (NumPy); same arithmetic as :func:`dac_locate_nb`.

    Parameters
    ----------
    x : array_like
        Coordinates (m) along one axis.
    lo, tile_m : float
        Lower edge and tile size (m).
    n_tiles : int
        Tiles along the axis.
    bits : int
        DAC resolution.

    Returns
    -------
    tile, code : numpy.ndarray of int64
    clipped : numpy.ndarray of bool
    """
    x = np.asarray(x, dtype=np.float64)
    max_code = (1 << int(bits)) - 1
    r = (x - lo) * (1.0 / tile_m)
    u = np.where(r > 0.0, r, 0.0)
    u = np.where(u < n_tiles, u, float(n_tiles))
    t = np.minimum(u.astype(np.int64), n_tiles - 1)
    code = ((u - t) * max_code + 0.5).astype(np.int64)
    return t, code, (r < 0) | (r > n_tiles) | np.isnan(r)


def dac_voltage(code, v_lo, lsb):
    """DAC output voltage (V) for integer ``code`` (NumPy): ``v_lo + code * lsb``."""
    return v_lo + np.asarray(code, dtype=np.float64) * lsb


def tia_voltage(i_A, gain_ohm):
    """TIA output voltage (V) for the summed column current ``i_A`` (A): ``V_IN = R I_LL``."""
    return np.asarray(i_A, dtype=np.float64) * gain_ohm


def log_adc_code(v_in, v_range, code_efficiency, bits):
    """N-bit logarithmic ADC of eq. 14 (NumPy): the codes of input voltages ``v_in`` (V).

    ``code = floor(2^N (1 + ln(v_in / V_range) / ln C))``, clipped to ``[0, 2^N - 1]``.

    Parameters
    ----------
    v_in : array_like
        ADC input voltages (V).
    v_range : float
        Full scale ``V_range`` (V).
    code_efficiency : float
        ``C`` of eq. 14 (> 1).
    bits : int
        Resolution N.

    Returns
    -------
    numpy.ndarray of int64
    """
    v = np.asarray(v_in, dtype=np.float64)
    levels = 1 << int(bits)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = 1.0 + np.log(np.where(v > 0, v, np.nan) / v_range) * (1.0 / math.log(code_efficiency))
    q = np.floor(f * levels)
    q = np.where(np.isnan(q), 0.0, q)
    return np.clip(q, 0, levels - 1).astype(np.int64)


def log_adc_level(code, v_range, code_efficiency, bits):
    """Natural log of the ADC input (ln V) that a code stands for: the middle of its bin (eq. 14).

    ``ln V = ln V_range + ((code + 1/2) / 2^N - 1) ln C`` -- affine in the code, so sums
    of codes convert to sums of log-likelihoods exactly.
    """
    levels = 1 << int(bits)
    ln_c = math.log(code_efficiency)
    return math.log(v_range) + ((np.asarray(code, dtype=np.float64) + 0.5) / levels - 1.0) * ln_c
