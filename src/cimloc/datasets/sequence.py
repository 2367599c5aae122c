"""Depth sequences: frames ``(timestamp, depth_m, T_wc)`` loaded lazily, on disk or in memory."""

from __future__ import annotations

import abc
from collections.abc import Iterator
from collections.abc import Sequence as _Seq
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cimloc.datasets.depth_png import read_depth_png
from cimloc.datasets.errors import DatasetError
from cimloc.geometry import PinholeCamera, pose_validate


@dataclass(frozen=True)
class Frame:
    """One depth frame.

    Attributes
    ----------
    timestamp : float
        Seconds.
    depth_m : numpy.ndarray, float32, shape (H, W)
        Depth in metres, 0 = no return.
    T_wc : numpy.ndarray, float64, shape (4, 4)
        Ground-truth camera-to-world pose.
    """

    timestamp: float
    depth_m: np.ndarray
    T_wc: np.ndarray


class Sequence(abc.ABC):
    """A depth sequence with ground truth: ``len(seq)`` frames, ``seq[i]`` loads frame ``i``.

    Subclasses implement :meth:`_load_depth`; timestamps and poses are held in memory.
    """

    def __init__(self, camera: PinholeCamera, timestamps, poses):
        self.camera = camera
        self.timestamps = np.asarray(timestamps, dtype=np.float64).reshape(-1)
        self.poses = pose_validate(poses, where="poses").reshape(-1, 4, 4)
        if self.timestamps.shape[0] != self.poses.shape[0]:
            raise DatasetError(
                f"{self.timestamps.shape[0]} timestamps for {self.poses.shape[0]} poses; expected one pose per frame",
                field="poses",
            )

    @property
    def depth_scale(self) -> float:
        """PNG units per metre of the source (``camera.depth_scale``)."""
        return self.camera.depth_scale

    def __len__(self) -> int:
        return self.timestamps.shape[0]

    def _index(self, i: int) -> int:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"frame {i} out of range for a sequence of {n} frames")
        return i % n

    def __getitem__(self, i: int) -> Frame:
        i = self._index(int(i))
        return Frame(float(self.timestamps[i]), self._load_depth(i), self.poses[i])

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self[i]

    @abc.abstractmethod
    def _load_depth(self, i: int) -> np.ndarray:
        """Depth of frame ``i`` (0 <= i < len) in metres, float32 (H, W)."""


class FileSequence(Sequence):
    """Frames stored as 16-bit depth PNGs (one path per frame), read on access."""

    def __init__(self, camera: PinholeCamera, timestamps, poses, depth_paths: _Seq[str | Path]):
        super().__init__(camera, timestamps, poses)
        self.depth_paths = [Path(p) for p in depth_paths]
        if len(self.depth_paths) != len(self):
            raise DatasetError(
                f"{len(self.depth_paths)} depth images for {len(self)} poses; expected equal counts", field="depth"
            )

    def _load_depth(self, i: int) -> np.ndarray:
        d = read_depth_png(self.depth_paths[i], self.camera.depth_scale)
        if d.shape != self.camera.shape:
            raise DatasetError(
                f"depth image of {d.shape[1]}x{d.shape[0]} px; expected the camera's "
                f"{self.camera.width}x{self.camera.height}",
                path=self.depth_paths[i],
            )
        return d


class MemorySequence(Sequence):
    """Frames held in memory, e.g. rendered ones: ``depths_m`` float32 ``(F, H, W)``."""

    def __init__(self, camera: PinholeCamera, timestamps, poses, depths_m):
        super().__init__(camera, timestamps, poses)
        d = np.asarray(depths_m, dtype=np.float32)
        if d.ndim != 3 or d.shape[0] != len(self) or d.shape[1:] != camera.shape:
            raise DatasetError(
                f"depths of shape {d.shape}; expected ({len(self)}, {camera.height}, {camera.width})", field="depths_m"
            )
        self.depths_m = d

    def _load_depth(self, i: int) -> np.ndarray:
        return self.depths_m[i]
