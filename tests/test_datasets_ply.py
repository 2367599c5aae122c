"""cimloc.datasets.ply: PLY clouds and meshes, ascii and binary, round trips and malformed files."""

import numpy as np
import pytest

from cimloc.datasets import (
    DatasetError,
    PointCloud,
    read_point_cloud,
    write_ply,
)


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    return p


PLY_HEAD = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n"


@pytest.mark.parametrize("ascii", [True, False])
def test_ply_round_trip(tmp_path, ascii):
    rng = np.random.default_rng(0)
    n = rng.normal(size=(100, 3))
    cloud = PointCloud(rng.normal(size=(100, 3)), n / np.linalg.norm(n, axis=1, keepdims=True))
    path = write_ply(tmp_path / "c.ply", cloud, ascii=ascii)
    back = read_point_cloud(path)
    assert np.allclose(back.points, cloud.points) and np.allclose(back.normals, cloud.normals)


def test_binary_ply_float32_big_endian_without_normals(tmp_path):
    pts = np.arange(12, dtype=">f4").reshape(4, 3)
    head = (
        b"ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
        b"property float z\nend_header\n"
    )
    (tmp_path / "b.ply").write_bytes(head + pts.tobytes())
    c = read_point_cloud(tmp_path / "b.ply")
    assert c.normals is None and np.array_equal(c.points, pts.astype(np.float64))


@pytest.mark.parametrize(
    "text, match",
    [
        ("plx\n", "not a PLY file"),
        ("ply\nformat ascii 1.0\nelement vertex 2\n", "end_header"),
        ("ply\nformat weird 1.0\nend_header\n", "line 2.*format"),
        (PLY_HEAD + "0 0 0\n", "line 9.*file ends after 1 of 2 vertex lines"),
        (PLY_HEAD + "0 0 0\n1 2\n", "line 9.*2 values; expected 3"),
        (PLY_HEAD + "0 0 0\n1 2 zz\n", "line 9.*non-numeric"),
        (PLY_HEAD + "0 0 0\n1 2 inf\n", "line 9.*non-finite"),
        ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n", "lacks properties"),
    ],
)
def test_malformed_ply(tmp_path, text, match):
    p = write(tmp_path, "bad.ply", text)
    with pytest.raises(DatasetError, match=match) as exc:
        read_point_cloud(p)
    assert str(p) in str(exc.value)


def test_truncated_binary_ply(tmp_path):
    head = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
        b"property float z\nend_header\n"
    )
    p = write(tmp_path, "t.ply", head + b"\0" * 20)
    with pytest.raises(DatasetError, match="20 bytes; expected 48"):
        read_point_cloud(p)
