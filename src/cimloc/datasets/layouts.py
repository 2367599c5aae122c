"""Dataset layouts: RGB-D Scenes v2, TUM RGB-D, Open3D/Redwood and ROS bags.

:data:`LAYOUTS` is the one table of layouts: each row knows how a folder of that layout is
recognised, its reader and where its camera intrinsics come from.  Adding a layout is
adding one row.  Gravity is no property of a layout: ``cimloc map`` estimates it from the
data (:mod:`cimloc.datasets.scene_frame`).  The readers live in
:mod:`cimloc.datasets.folders` and :mod:`cimloc.datasets.rosbag`; each is imported when a
sequence is opened, so that the table (and the CLI's ``--format`` choices) loads without
them.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from cimloc.datasets.errors import DatasetError

if TYPE_CHECKING:
    from cimloc.datasets.sequence import Sequence


def _folders():
    """The folder layouts' readers (imported on first use)."""
    from cimloc.datasets import folders

    return folders


def _rosbag():
    """The ROS bag reader (imported on first use: it needs the ``rosbags`` library)."""
    from cimloc.datasets import rosbag

    return rosbag


@dataclass(frozen=True)
class Layout:
    """One dataset layout (a row of :data:`LAYOUTS`).

    Attributes
    ----------
    name : str
        The ``format`` name (``--format`` on the CLI).
    intrinsics : str
        Where the camera intrinsics come from.
    recognise : callable or None
        ``recognise(path) -> bool``: whether a path has this layout's files; ``None`` for a
        source that is no path (the procedural scene).
    open : callable or None
        ``open(path, **kw) -> Sequence``: the reader.
    needs : tuple of str
        Keyword arguments the reader cannot do without (``scene`` for RGB-D Scenes v2).
    single_file : bool
        Whether the source may be one file rather than a folder (a ROS bag).
    """

    name: str
    intrinsics: str
    recognise: Callable[[Path], bool] | None = None
    open: Callable[..., Sequence] | None = None
    needs: tuple[str, ...] = ()
    single_file: bool = False


#: The dataset layouts, in the order a path is tried against them.
LAYOUTS: dict[str, Layout] = {
    row.name: row
    for row in (
        Layout(
            "rosbag",
            "the bag's sensor_msgs/CameraInfo topic",
            recognise=lambda p: _rosbag().is_rosbag(p),
            open=lambda p, **kw: _rosbag().open_rosbag(p, **kw),
            single_file=True,
        ),
        Layout(
            "tum",
            "intrinsics.json in the folder when present, else TUM's default (f = 525 px, 5000 units/m)",
            recognise=lambda p: (p / "depth.txt").is_file(),
            open=lambda p, **kw: _folders().open_tum(p, **kw),
        ),
        Layout(
            "open3d",
            "the Open3D intrinsics JSON in the folder (1000 units/m)",
            recognise=lambda p: (p / "trajectory.log").is_file(),
            open=lambda p, **kw: _folders().open_open3d(p, **kw),
        ),
        Layout(
            "rgbd-scenes",
            "the RGB-D Scenes v2 Kinect (f = 570.3 px, 1000 units/m)",
            recognise=lambda p: (p / "pc").is_dir() and (p / "imgs").is_dir(),
            open=lambda p, **kw: _folders().open_rgbd_scenes(p, **kw),
            needs=("scene",),
        ),
        Layout(
            "synthetic",
            "the procedural scene's camera (the RGB-D Scenes v2 Kinect, scaled)",
        ),
    )
}
#: The layouts read from a path (``open_sequence``'s formats).
FOLDER_LAYOUTS = tuple(name for name, row in LAYOUTS.items() if row.open is not None)


def layout(name: str) -> Layout:
    """The row of :data:`LAYOUTS` called ``name``."""
    if name not in LAYOUTS:
        raise DatasetError(f"unknown format {name!r}; expected one of {list(LAYOUTS)}", field="format")
    return LAYOUTS[name]


def _recognised(path: Path) -> str | None:
    return next((row.name for row in LAYOUTS.values() if row.recognise is not None and row.recognise(path)), None)


def detect_layout(path: str | os.PathLike) -> str:
    """The name of the layout whose files ``path`` has (the first row of :data:`LAYOUTS` that matches)."""
    path = Path(path)
    name = _recognised(path)
    if name is None:
        raise DatasetError(
            "cannot tell the layout: no depth.txt (TUM), trajectory.log (Open3D), pc/ + imgs/ (RGB-D Scenes v2) "
            "or ROS bag",
            path=path,
        )
    return name


def open_sequence(path: str | os.PathLike, format: str | None = None, **kw) -> Sequence:
    """Open a depth sequence as ``format`` (a name in :data:`FOLDER_LAYOUTS`; ``"rgbd-scenes"`` needs ``scene=``).

    Without ``format`` the layout is recognised by its files (:func:`detect_layout`: a
    ``.bag`` / ``.db3`` / ``.mcap`` file or a folder with ``metadata.yaml`` -> ``"rosbag"``,
    read by :func:`cimloc.datasets.rosbag.open_rosbag` with the topic keywords ``kw``;
    ``depth.txt`` -> TUM, ``trajectory.log`` -> Open3D, ``pc/`` + ``imgs/`` -> RGB-D Scenes v2).
    """
    path = Path(path)
    if format is not None and format not in FOLDER_LAYOUTS:
        raise DatasetError(f"unknown format {format!r}; expected one of {list(FOLDER_LAYOUTS)}", field="format")
    name = format if format is not None else _recognised(path)
    if (name is None or not LAYOUTS[name].single_file) and not path.is_dir():
        raise DatasetError("folder not found; expected a dataset folder", path=path)
    row = LAYOUTS[name if name is not None else detect_layout(path)]
    for arg in row.needs:
        if arg not in kw:
            raise DatasetError(f"the {row.name} layout needs {arg}=", path=path, field=arg)
    return row.open(path, **kw)
