"""cimloc.datasets.layouts: the one table of dataset layouts (recognition, reader, intrinsics)."""

from __future__ import annotations

import numpy as np
import pytest

from cimloc.datasets import DatasetError, MemorySequence, open_sequence, write_tum_sequence
from cimloc.datasets.folders import open_open3d, open_tum
from cimloc.datasets.layouts import FOLDER_LAYOUTS, LAYOUTS, detect_layout, layout
from cimloc.geometry import PinholeCamera


def _tum_folder(path):
    cam = PinholeCamera(60.0, 60.0, 31.5, 23.5, 64, 48, 5000.0)
    seq = MemorySequence(cam, np.arange(2) / 30.0, np.repeat(np.eye(4)[None], 2, 0), np.full((2, 48, 64), 2.0))
    return write_tum_sequence(path, seq)


def test_each_folder_is_recognised_by_its_files(tmp_path):
    tum = _tum_folder(tmp_path / "tum")
    assert detect_layout(tum) == "tum" and len(open_sequence(tum)) == 2
    o3d = tmp_path / "o3d"
    o3d.mkdir()
    (o3d / "trajectory.log").write_text("")
    assert detect_layout(o3d) == "open3d"
    rgbd = tmp_path / "rgbd"
    (rgbd / "pc").mkdir(parents=True)
    (rgbd / "imgs").mkdir()
    assert detect_layout(rgbd) == "rgbd-scenes"
    with pytest.raises(DatasetError, match="needs scene") as e:
        open_sequence(rgbd)
    assert e.value.field == "scene"
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("")  # a ROS 2 bag folder; a ROS 1 bag is one file
    assert detect_layout(bag) == "rosbag" and detect_layout(tmp_path / "x.bag") == "rosbag"
    assert layout("rosbag").single_file and not layout("tum").single_file
    with pytest.raises(DatasetError, match="cannot tell the layout"):
        detect_layout(tmp_path)
    with pytest.raises(DatasetError, match="folder not found"):
        open_sequence(tmp_path / "nothing-here")


def test_the_table_holds_reader_and_intrinsics_of_every_layout(tmp_path):
    assert FOLDER_LAYOUTS == ("rosbag", "tum", "open3d", "rgbd-scenes")
    # each row's reader is its layout's (imported when first opened)
    tum = _tum_folder(tmp_path / "tum")
    a, b = layout("tum").open(tum), open_tum(tum)
    assert np.array_equal(a.timestamps, b.timestamps) and np.array_equal(a.poses, b.poses) and a.camera == b.camera
    (tmp_path / "o3d").mkdir()
    errors = []
    for reader in (layout("open3d").open, open_open3d):
        with pytest.raises(DatasetError) as e:
            reader(tmp_path / "o3d")
        errors.append((str(e.value), e.value.path))
    assert errors[0] == errors[1] and "trajectory.log" in errors[0][0]
    assert all(row.intrinsics for row in LAYOUTS.values())
    # the procedural scene is no folder: no reader
    assert layout("synthetic").open is None and "synthetic" not in FOLDER_LAYOUTS
    for bad in ("synthetic", "kinect-dump"):
        with pytest.raises(DatasetError, match="unknown format") as e:
            open_sequence(tum, format=bad)
        assert e.value.field == "format"
    with pytest.raises(DatasetError, match="unknown format"):
        layout("kinect-dump")
