"""A ROS transform tree (``/tf`` and ``/tf_static``) evaluated at given times.

Each edge ``parent -> child`` holds the samples of ``T_parent_child`` (4x4, the child's
pose in the parent frame) with their header stamps; a static edge holds one sample valid
at all times.  :meth:`TfTree.lookup` composes the edges along the path between two frames
(up the tree from one, down to the other) at each query time, taking on every dynamic
edge the sample nearest in time within ``max_diff_s``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from cimloc.datasets.errors import DatasetError
from cimloc.geometry import pose_compose, pose_inverse


def nearest_samples(t_ref, t_query, max_diff_s: float) -> tuple[np.ndarray, np.ndarray]:
    """For each query time the index of the nearest reference time, and whether it is within ``max_diff_s``.

    Unlike :func:`~cimloc.datasets.trajectories.associate_timestamps` (one-to-one), a
    reference sample may serve several queries (a transform or odometry stream sampled
    more slowly than the camera).
    """
    t_ref = np.asarray(t_ref, dtype=np.float64)
    t_query = np.asarray(t_query, dtype=np.float64)
    order = np.argsort(t_ref, kind="stable")
    t_s = t_ref[order]
    pos = np.searchsorted(t_s, t_query)
    lo = np.clip(pos - 1, 0, t_s.size - 1)
    hi = np.clip(pos, 0, t_s.size - 1)
    j = np.where(np.abs(t_s[lo] - t_query) <= np.abs(t_s[hi] - t_query), lo, hi)
    return np.abs(t_s[j] - t_query) <= max_diff_s, order[j]


@dataclass
class _Edge:
    static: bool
    times: list[float] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)


class TfTree:
    """Transforms between frames, from ``TransformStamped`` samples (see the module docstring)."""

    def __init__(self):
        self._edges: dict[tuple[str, str], _Edge] = {}
        self._parent: dict[str, str] = {}

    def add(self, parent: str, child: str, t: float, T_parent_child: np.ndarray, static: bool) -> None:
        """Add one sample of the edge ``parent -> child`` (``static``: valid at every time)."""
        parent, child = parent.lstrip("/"), child.lstrip("/")
        edge = self._edges.get((parent, child))
        if edge is None:
            edge = self._edges[(parent, child)] = _Edge(static)
            self._parent[child] = parent
        if edge.static and static:
            edge.times, edge.poses = [t], [T_parent_child]
            return
        edge.static = False
        edge.times.append(t)
        edge.poses.append(T_parent_child)

    @property
    def frames(self) -> list[str]:
        """Every frame named by an edge, sorted."""
        return sorted({f for e in self._edges for f in e})

    def root(self, frame: str) -> str:
        """The top of the tree that holds ``frame`` (the frame with no parent above it)."""
        frame = frame.lstrip("/")
        seen = {frame}
        while frame in self._parent:
            frame = self._parent[frame]
            if frame in seen:
                break
            seen.add(frame)
        return frame

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        while chain[-1] in self._parent and self._parent[chain[-1]] not in chain:
            chain.append(self._parent[chain[-1]])
        return chain

    def is_static_path(self, source: str, target: str) -> bool:
        """Whether every edge between ``source`` and ``target`` is static (False if unconnected)."""
        path = self._path(source.lstrip("/"), target.lstrip("/"))
        return path is not None and all(self._edges[e].static for e, _ in path)

    def _path(self, source: str, target: str) -> list[tuple[tuple[str, str], bool]] | None:
        """Edges from ``source`` to ``target``: ``((parent, child), forward)``; ``None`` if unconnected."""
        up_s, up_t = self._chain(source), self._chain(target)
        common = next((f for f in up_s if f in up_t), None)
        if common is None:
            return None
        # T_source_target = inv(T_common_source) @ T_common_target
        path = [((self._parent[f], f), False) for f in up_s[: up_s.index(common)]]
        path += [((self._parent[f], f), True) for f in reversed(up_t[: up_t.index(common)])]
        return path

    def lookup(
        self,
        source: str,
        target: str,
        times: np.ndarray,
        *,
        max_diff_s: float,
        what: str,
        path: str | os.PathLike | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``T_source_target`` at ``times``: the target frame's pose in the source frame.

        Returns ``(ok (N,) bool, T (N, 4, 4))``; ``ok`` is False where a dynamic edge has no
        sample within ``max_diff_s`` of the time (``T`` is then the identity).  Raises
        :class:`DatasetError` naming ``what`` (and the file ``path``) when the two frames are not connected.
        """
        source, target = source.lstrip("/"), target.lstrip("/")
        times = np.asarray(times, dtype=np.float64)
        edges = self._path(source, target)
        if edges is None:
            raise DatasetError(
                f"no transform from frame {source!r} to frame {target!r}; the tree holds {self.frames}",
                path=path,
                field=what,
            )
        ok = np.ones(times.shape[0], dtype=bool)
        T = np.broadcast_to(np.eye(4), (times.shape[0], 4, 4)).copy()
        for key, forward in edges:
            edge = self._edges[key]
            if edge.static:
                E = np.broadcast_to(edge.poses[-1], T.shape)
            else:
                found, j = nearest_samples(edge.times, times, max_diff_s)
                ok &= found
                E = np.asarray(edge.poses)[j]
            T = pose_compose(T, E if forward else pose_inverse(E))
        return ok, T


__all__ = ["TfTree", "nearest_samples"]
