"""cimloc.datasets.depth_png and intrinsics: 16-bit depth PNGs in metres, Open3D intrinsics JSON."""

import numpy as np
import pytest
from PIL import Image

from cimloc.datasets import (
    DatasetError,
    read_depth_png,
    read_open3d_intrinsics,
    write_depth_png,
    write_open3d_intrinsics,
)
from cimloc.geometry import PinholeCamera


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    return p


def test_tum_depth_png_decodes_to_metres(shared_data):
    d = read_depth_png(shared_data / "tum" / "TUM_depth.png", 5000)
    assert d.dtype == np.float32 and d.shape == (480, 640)
    assert d.max() == pytest.approx(9.33, abs=0.01)
    assert 0.5 < (d > 0).mean() < 1.0


def test_depth_png_round_trip_and_intrinsics(tmp_path):
    d = np.array([[0.0, 1.2345], [9.0, 20.0]], np.float32)
    write_depth_png(tmp_path / "d.png", d, 5000)
    back = read_depth_png(tmp_path / "d.png", 5000)
    assert back[0, 1] == pytest.approx(1.2345, abs=1e-4) and back[0, 0] == 0 and back[1, 1] == 0  # > 13.1 m
    cam = PinholeCamera.tum().scaled(0.5)
    write_open3d_intrinsics(tmp_path / "cam.json", cam)
    assert read_open3d_intrinsics(tmp_path / "cam.json", 5000.0) == cam


def test_depth_png_that_is_not_16_bit(tmp_path):
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(tmp_path / "d8.png")
    with pytest.raises(DatasetError, match="8-bit grayscale PNG; expected a 16-bit") as exc:
        read_depth_png(tmp_path / "d8.png", 1000)
    assert "d8.png" in str(exc.value)
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(tmp_path / "rgb.png")
    with pytest.raises(DatasetError, match="RGB PNG"):
        read_depth_png(tmp_path / "rgb.png", 1000)
    write(tmp_path, "fake.png", b"GIF89a" + b"\0" * 40)
    with pytest.raises(DatasetError, match="not a PNG"):
        read_depth_png(tmp_path / "fake.png", 1000)
