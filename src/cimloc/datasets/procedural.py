"""The embedded default scene: a procedural room with furniture and a drone flight, from a seed.

World frame: x along the room's length, y along its width, z up; the floor is z = 0 and the
room spans ``bounds = [[0, 0, 0], [L, W, H]]`` metres.  The room (floor, walls, ceiling)
and its furniture (boxes and vertical cylinders) form one triangle mesh; the map cloud is
sampled from its surfaces with normals pointing into the free space.  The drone flies a
closed, smooth loop (periodic cubic spline) through the free space at 0.25-0.95 m/s,
looking across the room with smoothly varying yaw and small roll and pitch.

Independent random streams (layout, flight, cloud) are spawned from the seed, so changing
the cloud size or the flight length does not move the furniture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from cimloc.datasets.errors import DatasetError
from cimloc.datasets.pointcloud import PointCloud, TriangleMesh
from cimloc.geometry.camera import PinholeCamera
from cimloc.geometry.poses import pose_from_rotmat_trans
from cimloc.geometry.rotations import euler_to_rotmat

#: Camera axes (x right, y down, z forward) in the body frame (x forward, y left, z up).
R_BODY_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
_PATH_CLEARANCE_M = 0.3  # distance of the flight path from walls and furniture
_WAYPOINT_CLEARANCE_M = 0.45


@dataclass(frozen=True)
class SceneObject:
    """One piece of furniture: an axis-aligned box or a vertical cylinder standing on the floor.

    ``size`` is the box's full extents (dx, dy, dz), or (2r, 2r, height) for a cylinder;
    ``center`` is the centre of its footprint on the floor (z = 0).
    """

    kind: str
    label: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Horizontal distance (m) from points ``(M, 2)`` to the object's footprint (negative inside)."""
        c = np.asarray(self.center[:2])
        if self.kind == "cylinder":
            return np.linalg.norm(xy - c, axis=1) - self.size[0] / 2
        q = np.abs(xy - c) - np.asarray(self.size[:2]) / 2
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)


@dataclass(frozen=True)
class ProceduralScene:
    """A generated room: mesh, map cloud, flight and camera (see :func:`procedural_scene`)."""

    seed: int
    bounds: np.ndarray
    objects: tuple[SceneObject, ...]
    mesh: TriangleMesh
    cloud: PointCloud
    timestamps: np.ndarray
    poses: np.ndarray
    camera: PinholeCamera

    @property
    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """``(timestamps (F,), T_wc (F, 4, 4))`` of the flight."""
        return self.timestamps, self.poses

    @property
    def room_size(self) -> np.ndarray:
        """Room length, width and height in metres."""
        return self.bounds[1] - self.bounds[0]

    def speeds(self) -> np.ndarray:
        """Camera speed between consecutive frames, m/s, shape (F - 1,)."""
        p = self.poses[:, :3, 3]
        return np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(self.timestamps)

    def sequence(self, frames: slice | None = None, noise=None, seed: int = 0, chunk: int = 16):
        """A lazily rendered (ray cast) :class:`~cimloc.datasets.rendering.RenderedSequence`."""
        from cimloc.datasets.rendering import MeshRaycaster, RenderedSequence

        sl = frames if frames is not None else slice(None)
        caster = MeshRaycaster(self.mesh, self.camera)
        return RenderedSequence(
            self.camera, self.timestamps[sl], self.poses[sl], caster.render, noise=noise, seed=seed, chunk=chunk
        )


# --------------------------------------------------------------------------- meshes

_BOX_FACES = {
    "+z": [[4, 5, 6], [4, 6, 7]],
    "-y": [[0, 1, 5], [0, 5, 4]],
    "+x": [[1, 2, 6], [1, 6, 5]],
    "+y": [[2, 3, 7], [2, 7, 6]],
    "-x": [[3, 0, 4], [3, 4, 7]],
    "-z": [[0, 2, 1], [0, 3, 2]],
}


def _box_mesh(lo, hi, inward: bool, faces=tuple(_BOX_FACES)) -> tuple[np.ndarray, np.ndarray]:
    """Box ``lo``-``hi`` with the named faces (outward normals, or inward for the room)."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = np.array(
        [
            [x0, y0, z0],
            [x1, y0, z0],
            [x1, y1, z0],
            [x0, y1, z0],
            [x0, y0, z1],
            [x1, y0, z1],
            [x1, y1, z1],
            [x0, y1, z1],
        ],
        dtype=np.float64,
    )
    t = np.array([tri for name in faces for tri in _BOX_FACES[name]], dtype=np.int64)
    return v, (t[:, ::-1] if inward else t)


def _cylinder_mesh(center, radius: float, height: float, cap: bool, n_seg: int = 32) -> tuple[np.ndarray, np.ndarray]:
    ang = np.linspace(0.0, 2 * np.pi, n_seg, endpoint=False)
    ring = np.stack([center[0] + radius * np.cos(ang), center[1] + radius * np.sin(ang)], axis=1)
    bottom = np.concatenate([ring, np.zeros((n_seg, 1))], axis=1)
    top = np.concatenate([ring, np.full((n_seg, 1), height)], axis=1)
    v = np.concatenate([bottom, top, [[center[0], center[1], height]]])
    i = np.arange(n_seg)
    j = (i + 1) % n_seg
    side = np.concatenate([np.stack([i, j, n_seg + j], 1), np.stack([i, n_seg + j, n_seg + i], 1)])
    cap_tris = np.stack([n_seg + i, n_seg + j, np.full(n_seg, 2 * n_seg)], 1)
    return v, (np.concatenate([side, cap_tris]) if cap else side)


def _scene_mesh(size: np.ndarray, objects: tuple[SceneObject, ...]) -> TriangleMesh:
    """Room (inward faces) and furniture; faces no sensor can see are left out.

    Hidden faces are the bottoms (on the floor), sides within 5 cm of a wall and facing it,
    and tops touching the ceiling, so the sampled map cloud holds only visible surfaces.
    """
    parts = [_box_mesh((0.0, 0.0, 0.0), size, inward=True)]
    gap = 0.05
    for ob in objects:
        c, s = np.asarray(ob.center), np.asarray(ob.size)
        lo = (c[0] - s[0] / 2, c[1] - s[1] / 2, 0.0)
        hi = (c[0] + s[0] / 2, c[1] + s[1] / 2, s[2])
        if ob.kind == "box":
            hidden = {"-z"}
            hidden |= {"-x"} if lo[0] < gap else set()
            hidden |= {"+x"} if hi[0] > size[0] - gap else set()
            hidden |= {"-y"} if lo[1] < gap else set()
            hidden |= {"+y"} if hi[1] > size[1] - gap else set()
            hidden |= {"+z"} if hi[2] > size[2] - gap else set()
            parts.append(_box_mesh(lo, hi, inward=False, faces=[f for f in _BOX_FACES if f not in hidden]))
        else:
            parts.append(_cylinder_mesh(ob.center, s[0] / 2, s[2], cap=s[2] < size[2] - gap))
    verts, tris, off = [], [], 0
    for v, t in parts:
        verts.append(v)
        tris.append(t + off)
        off += v.shape[0]
    return TriangleMesh(np.concatenate(verts), np.concatenate(tris))


def sample_mesh_surface(mesh: TriangleMesh, n_points: int, rng: np.random.Generator) -> PointCloud:
    """``n_points`` points uniform over the mesh's area, with the triangles' normals."""
    areas = mesh.triangle_areas()
    tri = rng.choice(areas.size, size=n_points, p=areas / areas.sum())
    r1 = np.sqrt(rng.random(n_points))
    r2 = rng.random(n_points)
    a, b, c = (mesh.vertices[mesh.triangles[tri, k]] for k in range(3))
    pts = (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c
    return PointCloud(pts, mesh.triangle_normals()[tri])


def _sample_visible(mesh: TriangleMesh, objects, n_points: int, rng: np.random.Generator) -> PointCloud:
    """Surface samples that a sensor can see: a sample is dropped when the point 5 cm off the
    surface along its normal lies inside furniture (the floor under it, the wall behind it,
    the ceiling above a pillar)."""
    pts, nrm, have = [], [], 0
    while have < n_points:
        c = sample_mesh_surface(mesh, int(1.1 * (n_points - have)) + 16, rng)
        probe = c.points + 0.05 * c.normals
        hidden = np.zeros(len(c), dtype=bool)
        for ob in objects:
            hidden |= (ob.clearance(probe[:, :2]) < 0) & (probe[:, 2] < ob.size[2])
        pts.append(c.points[~hidden])
        nrm.append(c.normals[~hidden])
        have += int((~hidden).sum())
    return PointCloud(np.concatenate(pts)[:n_points], np.concatenate(nrm)[:n_points])


# --------------------------------------------------------------------------- layout


def _place(rng, size, objects, kind, label, dims, against_wall: bool, tries: int = 200):
    L, W = size[0], size[1]
    for _ in range(tries):
        d = np.array(dims, dtype=np.float64)
        if kind == "box" and rng.random() < 0.5:
            d[[0, 1]] = d[[1, 0]]
        hx, hy = d[0] / 2, d[1] / 2
        if against_wall:
            wall = rng.integers(4)
            if wall in (0, 1):  # walls y = 0 / y = W: the long side along the wall
                if d[0] < d[1]:
                    d[[0, 1]] = d[[1, 0]]
                hx, hy = d[0] / 2, d[1] / 2
                cx = rng.uniform(hx, L - hx)
                cy = hy + 0.02 if wall == 0 else W - hy - 0.02
            else:
                if d[1] < d[0]:
                    d[[0, 1]] = d[[1, 0]]
                hx, hy = d[0] / 2, d[1] / 2
                cy = rng.uniform(hy, W - hy)
                cx = hx + 0.02 if wall == 2 else L - hx - 0.02
        else:
            cx, cy = rng.uniform(hx + 0.3, L - hx - 0.3), rng.uniform(hy + 0.3, W - hy - 0.3)
        cand = SceneObject(kind, label, (float(cx), float(cy), 0.0), (float(d[0]), float(d[1]), float(d[2])))
        corners = np.array([[cx - hx, cy - hy], [cx + hx, cy - hy], [cx + hx, cy + hy], [cx - hx, cy + hy], [cx, cy]])
        if all(
            o.clearance(corners).min() > 0.15 and cand.clearance(np.array([o.center[:2]])).min() > 0.15 for o in objects
        ):
            return cand
    return None


def _layout(rng: np.random.Generator, size: np.ndarray) -> tuple[SceneObject, ...]:
    L, W, H = size
    objects: list[SceneObject] = []
    table = SceneObject(
        "box",
        "table",
        (float(L / 2 + rng.uniform(-0.3, 0.3)), float(W / 2 + rng.uniform(-0.25, 0.25)), 0.0),
        (float(rng.uniform(1.0, 1.4)), float(rng.uniform(0.6, 0.85)), float(rng.uniform(0.72, 0.78))),
    )
    objects.append(table)
    specs = [
        ("box", "cabinet", lambda: (rng.uniform(0.8, 1.4), rng.uniform(0.35, 0.5), rng.uniform(0.8, 1.2)), True),
        ("box", "shelf", lambda: (rng.uniform(0.6, 1.0), rng.uniform(0.3, 0.4), rng.uniform(1.6, 2.0)), True),
        ("box", "crate", lambda: (rng.uniform(0.35, 0.55),) * 2 + (rng.uniform(0.3, 0.55),), True),
        ("cylinder", "bin", lambda: (2 * rng.uniform(0.15, 0.22),) * 2 + (rng.uniform(0.45, 0.9),), True),
        ("cylinder", "pillar", lambda: (2 * rng.uniform(0.12, 0.18),) * 2 + (H,), True),
    ]
    extra = [specs[int(k)] for k in rng.choice([0, 2, 3], size=int(rng.integers(1, 3)), replace=False)]
    for kind, label, dims, wall in specs + extra:
        ob = _place(rng, size, objects, kind, label, dims(), wall)
        if ob is not None:
            objects.append(ob)
    return tuple(objects)


def _clearance(xy: np.ndarray, size: np.ndarray, objects) -> np.ndarray:
    d = np.minimum.reduce([xy[:, 0], size[0] - xy[:, 0], xy[:, 1], size[1] - xy[:, 1]])
    for ob in objects:
        d = np.minimum(d, ob.clearance(xy))
    return d


# --------------------------------------------------------------------------- flight


def _loop_spline(rng, size, objects, n_way: int = 7, tries: int = 300) -> CubicSpline | None:
    g = np.stack(np.meshgrid(np.arange(0.1, size[0], 0.1), np.arange(0.1, size[1], 0.1), indexing="ij"), -1)
    g = g.reshape(-1, 2)
    free = g[_clearance(g, size, objects) >= _WAYPOINT_CLEARANCE_M]
    if free.shape[0] < n_way:
        return None
    centre = np.array([size[0] / 2, size[1] / 2])
    for _ in range(tries):
        # one waypoint per angular sector around the room centre, so the loop goes round once
        ang = np.arctan2(free[:, 1] - centre[1], free[:, 0] - centre[0])
        off = rng.uniform(0, 2 * np.pi / n_way)
        sector = np.floor(((ang - off) % (2 * np.pi)) / (2 * np.pi / n_way)).astype(int)
        way = []
        for k in range(n_way):
            cand = free[sector == k]
            if cand.shape[0] == 0:
                break
            rad = np.linalg.norm(cand - centre, axis=1)
            pick = cand[rng.choice(cand.shape[0], p=rad / rad.sum())] if rad.sum() > 0 else cand[0]
            way.append(pick)
        if len(way) < n_way:
            continue
        way = np.array(way)
        z = rng.uniform(0.9, 1.7, size=n_way)
        pts = np.concatenate([way, z[:, None]], axis=1)
        pts = np.concatenate([pts, pts[:1]])
        chord = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        knots = np.concatenate([[0.0], np.cumsum(chord)])
        spl = CubicSpline(knots, pts, bc_type="periodic")
        dense = spl(np.linspace(0.0, knots[-1], 2000))
        if (
            _clearance(dense[:, :2], size, objects).min() >= _PATH_CLEARANCE_M
            and dense[:, 2].min() > 0.5
            and dense[:, 2].max() < size[2] - 0.4
        ):
            return spl
    return None


def _flight(rng, spline: CubicSpline, size: np.ndarray, n_frames: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    period = spline.x[-1]
    u = np.linspace(0.0, period, 20001)
    seg = np.linalg.norm(np.diff(spline(u), axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    length = arc[-1]
    t = np.arange(n_frames) / fps
    # speed 0.6 +- 0.35 m/s, integrated in closed form for the arc length
    T_v, phase = rng.uniform(6.0, 10.0), rng.uniform(0, 2 * np.pi)
    w = 2 * np.pi / T_v
    s = 0.6 * t - 0.35 / w * (np.cos(w * t + phase) - np.cos(phase))
    pos = spline(np.interp(s % length, arc, u))
    centre = np.array([size[0] / 2, size[1] / 2])
    yaw = np.arctan2(centre[1] - pos[:, 1], centre[0] - pos[:, 0])
    yaw = np.unwrap(yaw) + 0.5 * np.sin(2 * np.pi * t / rng.uniform(9.0, 13.0) + rng.uniform(0, 2 * np.pi))
    pitch = 0.15 + 0.06 * np.sin(2 * np.pi * t / rng.uniform(5.0, 8.0) + rng.uniform(0, 2 * np.pi))  # nose down
    roll = 0.05 * np.sin(2 * np.pi * t / rng.uniform(4.0, 7.0) + rng.uniform(0, 2 * np.pi))
    return t, pose_from_rotmat_trans(euler_to_rotmat(roll, pitch, yaw) @ R_BODY_CAM, pos)


def procedural_scene(
    seed: int = 0, *, n_frames: int = 900, fps: float = 30.0, n_points: int = 20000, camera: PinholeCamera | None = None
) -> ProceduralScene:
    """Generate the default scene from ``seed``: room, furniture, map cloud and flight.

    Parameters
    ----------
    seed : int
        Same seed, same scene.
    n_frames : int
        Frames of the flight (default 900 = 30 s at 30 frames/s).
    fps : float
        Frame rate, frames per second.
    n_points : int
        Points of the map cloud sampled from the surfaces.
    camera : PinholeCamera, optional
        Default: the RGB-D Scenes v2 Kinect (640x480, f = 570.3 px).

    Returns
    -------
    ProceduralScene
        Room of 4-6 x 4-5 x 2.5-3 m, a table, wall furniture and cylinders.
    """
    if int(n_frames) != n_frames or n_frames < 2:
        raise DatasetError(f"n_frames = {n_frames!r}; expected an integer >= 2", field="n_frames")
    if int(n_points) != n_points or n_points < 1:
        raise DatasetError(f"n_points = {n_points!r}; expected a positive integer", field="n_points")
    if not fps > 0:
        raise DatasetError(f"fps = {fps!r}; expected a positive frame rate", field="fps")
    ss_layout, ss_path, ss_motion, ss_cloud = np.random.SeedSequence(int(seed)).spawn(4)
    rng = np.random.default_rng(ss_layout)
    rng_path = np.random.default_rng(ss_path)
    for _ in range(50):
        size = np.array([rng.uniform(4.0, 6.0), rng.uniform(4.0, 5.0), rng.uniform(2.5, 3.0)])
        objects = _layout(rng, size)
        spline = _loop_spline(rng_path, size, objects)
        if spline is not None:
            break
    else:  # pragma: no cover - every seed tried so far finds a layout within a few attempts
        raise DatasetError(f"seed {seed}: no room layout with a free flight loop found in 50 attempts", field="seed")
    t, T = _flight(np.random.default_rng(ss_motion), spline, size, int(n_frames), float(fps))
    mesh = _scene_mesh(size, objects)
    cloud = _sample_visible(mesh, objects, int(n_points), np.random.default_rng(ss_cloud))
    return ProceduralScene(
        int(seed), np.stack([np.zeros(3), size]), objects, mesh, cloud, t, T, camera or PinholeCamera.rgbd_scenes_v2()
    )
