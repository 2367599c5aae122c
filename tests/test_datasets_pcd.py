"""cimloc.datasets.pcd: PCD clouds, ascii and binary."""

import numpy as np

from cimloc.datasets import (
    read_point_cloud,
)


def test_pcd_ascii_and_binary(tmp_path):
    head = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z normal_x normal_y normal_z\nSIZE 4 4 4 4 4 4\n"
        "TYPE F F F F F F\nCOUNT 1 1 1 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\n"
    )
    (tmp_path / "a.pcd").write_text(head + "DATA ascii\n0 0 1 0 0 1\n1 2 3 0 1 0\nnan nan nan 0 0 1\n")
    a = read_point_cloud(tmp_path / "a.pcd")
    assert len(a) == 2 and np.allclose(a.points[1], [1, 2, 3]) and np.allclose(a.normals[1], [0, 1, 0])
    rec = np.array([[0, 0, 1, 0, 0, 1], [1, 2, 3, 0, 1, 0], [4, 5, 6, 1, 0, 0]], "<f4")
    (tmp_path / "b.pcd").write_bytes((head + "DATA binary\n").encode() + rec.tobytes())
    b = read_point_cloud(tmp_path / "b.pcd")
    assert len(b) == 3 and np.allclose(b.points[2], [4, 5, 6])
