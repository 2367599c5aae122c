"""16-bit depth PNGs (Kinect convention): uint16 units, ``depth_scale`` units per metre, 0 = no return."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
from PIL import Image

from cimloc.datasets.errors import DatasetError
from cimloc.fileio import atomic_path

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_COLOR_TYPES = {0: "grayscale", 2: "RGB", 3: "palette", 4: "grayscale+alpha", 6: "RGBA"}


def png_bit_depth(path: Path) -> tuple[int, int]:
    """(bit depth, colour type) from a PNG's IHDR chunk; raises DatasetError if not a PNG."""
    with open(path, "rb") as fh:
        head = fh.read(33)
    if len(head) < 33 or not head.startswith(_PNG_MAGIC) or head[12:16] != b"IHDR":
        raise DatasetError(f"not a PNG file (starts with {head[:8]!r}); expected a 16-bit depth PNG", path=path)
    bit_depth, color_type = struct.unpack(">BB", head[24:26])
    return bit_depth, color_type


def read_depth_png(path: str | os.PathLike, depth_scale: float) -> np.ndarray:
    """Read a 16-bit single-channel depth PNG as metres.

    Parameters
    ----------
    path : path-like
    depth_scale : float
        PNG units per metre (1000 for RGB-D Scenes v2 / Redwood, 5000 for TUM).

    Returns
    -------
    numpy.ndarray, float32, shape (H, W)
        Depth in metres; 0 where the sensor had no return.

    Raises
    ------
    DatasetError
        Missing file, not a PNG, or not 16-bit grayscale (the message gives what was found).
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError("file not found; expected a 16-bit depth PNG", path=path)
    bits, ctype = png_bit_depth(path)
    if bits != 16 or ctype != 0:
        raise DatasetError(
            f"{bits}-bit {_COLOR_TYPES.get(ctype, ctype)} PNG; expected a 16-bit grayscale depth PNG",
            path=path,
            field="bit depth",
        )
    with Image.open(path) as im:
        raw = np.asarray(im).astype(np.uint16, copy=False)
    return (raw.astype(np.float32) / np.float32(depth_scale)).astype(np.float32)


def depth_to_units(depth_m, depth_scale: float) -> np.ndarray:
    """Quantize metres to uint16 sensor units (round to nearest; 0, non-finite or out of range -> 0)."""
    d = np.asarray(depth_m, dtype=np.float64)
    units = np.rint(np.where(np.isfinite(d), d, 0.0) * depth_scale)
    units[(units < 0) | (units > 65535)] = 0
    return units.astype(np.uint16)


def write_depth_png(path: str | os.PathLike, depth_m, depth_scale: float, *, compress_level: int = 1) -> Path:
    """Write depth in metres as a 16-bit PNG of ``depth_scale`` units per metre, atomically.

    Depths beyond ``65535 / depth_scale`` metres cannot be stored and become 0 (no return).
    """
    units = depth_to_units(depth_m, depth_scale)
    if units.ndim != 2:
        raise DatasetError(f"depth image of shape {units.shape}; expected (H, W)", path=path)
    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(units).save(tmp, format="PNG", compress_level=compress_level)
    return Path(path)
