"""cimloc.datasets.clouds: the reader of a cloud file picked by its extension."""

import numpy as np
import pytest

from cimloc.datasets import (
    DatasetError,
    PointCloud,
    read_point_cloud,
    write_ply,
)


def test_point_cloud_extension_picks_the_reader(tmp_path):
    from cimloc.datasets.clouds import CLOUD_READERS

    assert set(CLOUD_READERS) == {".ply", ".pcd"}
    pts = np.arange(12, dtype=np.float64).reshape(4, 3)
    write_ply(tmp_path / "c.PLY", PointCloud(pts))
    assert np.array_equal(read_point_cloud(tmp_path / "c.PLY").points, pts)
    with pytest.raises(DatasetError, match="unknown point cloud extension '.xyz'") as exc:
        read_point_cloud(tmp_path / "c.xyz")
    assert "c.xyz" in str(exc.value)
