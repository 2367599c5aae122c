"""The scene's own frame, estimated from a fused cloud and its trajectory: gravity and a Manhattan frame.

Indoor scenes are mostly planes at right angles: floor, ceiling and table tops (normals
along gravity) and walls and cupboard fronts (normals horizontal, along two directions at
90 degrees).  Their normals estimate the frame of the room itself, which a map is then
fitted in, so that the map does not depend on how a dataset's world frame happens to be
rotated:

- the cloud's plane directions, :func:`cimloc.datasets.normals.point_normals` and
  :func:`~cimloc.datasets.normals.normal_modes`;
- :func:`camera_down_axis` -- the mean camera y axis in the world (cameras are x right,
  y down, z forward), the trajectory's idea of "down";
- :func:`estimate_gravity` -- the normal mode closest to the camera's down axis, used when
  the two agree within :data:`GRAVITY_AGREEMENT_DEG` and the mode holds at least
  :data:`MIN_PLANE_SUPPORT` of the flat normals; otherwise the down axis, and the result
  says which was used and why;
- :func:`manhattan_axis` -- the dominant direction of the vertical planes' normals about
  gravity (the normals' azimuths taken four times, so the four walls of a room add up);
- :func:`estimate_scene_frame` -- both, as a rigid ``T_map_world``: the map frame's z axis
  points up (against gravity), x along the dominant vertical-plane normal, the origin at
  the points' centroid.

Of the four horizontal axes that the vertical planes allow, x is the one along which the
points spread most, pointing to the side where the points' third moment is positive; the
choice only permutes or flips the map's axes (which leaves an HMGM's boxes boxes), but it
makes the frame the scene's own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cimloc.datasets.errors import SceneFrameError
from cimloc.datasets.normals import MAX_NORMAL_POINTS, MODE_CONE_DEG, normal_modes, point_normals, strided_index
from cimloc.errors import InputError

#: The planes' gravity and the camera's mean down axis agree within this angle (degrees).
#: A hand-held camera looks down at tables by tens of degrees, so the check is loose; a
#: plane family 90 degrees away (the walls) is never within it of the down axis while the
#: camera's mean tilt stays below 45 degrees.
GRAVITY_AGREEMENT_DEG = 45.0
#: A normal mode is a dominant plane direction if it holds at least this fraction of the
#: flat normals' weight within :data:`MODE_CONE_DEG`.
MIN_PLANE_SUPPORT = 0.05
#: Normals within this angle (degrees) of horizontal belong to vertical planes.
VERTICAL_PLANE_DEG = 15.0
#: The mean camera y axis is a usable down axis if its length (1 for a camera that never
#: tilts) is at least this.
MIN_DOWN_AXIS_LENGTH = 0.5


@dataclass(frozen=True)
class SceneFrame:
    """The map frame of a scene and how its gravity was chosen.

    Attributes
    ----------
    T_map_world : (4, 4) float64
        Rigid transform from the dataset's world frame to the map frame (z up).
    gravity_world : (3,) float64
        Unit gravity direction in the world frame (``T_map_world`` maps it to ``(0, 0, -1)``).
    gravity_source : {"planes", "trajectory", "given"}
        The planes' normals, the camera's mean down axis, or a direction given by the user.
    note : str
        One sentence saying which source was used and why (the map command logs it).
    """

    T_map_world: np.ndarray
    gravity_world: np.ndarray
    gravity_source: str
    note: str

    @property
    def gravity_map(self) -> np.ndarray:
        """Gravity in the map frame, ``R_map_world @ gravity_world``."""
        return self.T_map_world[:3, :3] @ self.gravity_world


def unit_vector(v, *, field: str = "gravity") -> np.ndarray:
    """``v`` as a finite unit 3-vector (float64), or :class:`SceneFrameError` naming ``field``."""
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    n = float(np.linalg.norm(a)) if a.shape == (3,) and np.all(np.isfinite(a)) else 0.0
    if not n > 1e-12:
        raise SceneFrameError(f"expected a finite non-zero 3-vector, got {np.asarray(v).tolist()}", field=field)
    return a / n


def parse_gravity(text: str, *, field: str = "--gravity") -> np.ndarray:
    """Parse ``"X,Y,Z"`` (a direction in the dataset's world frame) into a unit vector."""
    parts = str(text).replace(" ", "").split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3:
        raise InputError(f"{text!r}; expected three comma-separated numbers X,Y,Z", field=field)
    try:
        return unit_vector(values, field=field)
    except SceneFrameError:
        raise InputError(f"{text!r}; expected a finite non-zero direction", field=field) from None


def _angle_deg(a: np.ndarray, b: np.ndarray, axial: bool = False) -> float:
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(abs(c) if axial else c, -1.0, 1.0))))


def camera_down_axis(poses) -> tuple[np.ndarray, float]:
    """The mean camera y axis (down) of camera-to-world ``poses (F, 4, 4)``: ``(unit vector, mean length)``.

    The length of the mean (1 when the camera never tilts, near 0 when it tumbles) says
    how much the direction can be trusted.
    """
    T = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    if T.shape[0] == 0:
        raise SceneFrameError("no poses; the camera's down axis needs the trajectory", field="poses")
    m = T[:, :3, 1].mean(axis=0)
    length = float(np.linalg.norm(m))
    return (m / length if length > 1e-12 else np.array([0.0, 0.0, 0.0])), length


def estimate_gravity(normals, weights, poses) -> tuple[np.ndarray, str, str]:
    """Gravity in the world from the planes' normals, checked against the trajectory's down axis.

    Returns ``(unit gravity, source, note)``; ``source`` is ``"planes"`` (the normal mode
    nearest the camera's mean down axis, signed along it: they agree within
    :data:`GRAVITY_AGREEMENT_DEG`) or ``"trajectory"`` (the down axis itself, when no
    dominant plane direction agrees with it); ``note`` says which and why.
    """
    down, length = camera_down_axis(poses)
    if length < MIN_DOWN_AXIS_LENGTH:
        raise SceneFrameError(
            f"the camera's mean down axis has length {length:.2f} (it tilts every way), so it cannot say which "
            "plane family is horizontal nor which way is down; give the gravity direction (--gravity X,Y,Z)",
            field="poses",
        )
    dirs, support = normal_modes(normals, weights)
    ok = support >= MIN_PLANE_SUPPORT
    dirs, support = dirs[ok], support[ok]
    if dirs.shape[0] == 0:
        return down, "trajectory", "no dominant plane direction in the cloud; gravity is the camera's mean down axis"
    ang = np.array([_angle_deg(d, down, axial=True) for d in dirs])
    j = int(np.argmin(ang))
    if ang[j] > GRAVITY_AGREEMENT_DEG:
        return (
            down,
            "trajectory",
            f"no dominant plane normal within {GRAVITY_AGREEMENT_DEG:g} deg of the camera's mean down axis "
            f"(nearest {ang[j]:.1f} deg off); gravity is the camera's mean down axis",
        )
    g = dirs[j] * np.sign(float(dirs[j] @ down))
    return (
        g,
        "planes",
        f"gravity from the horizontal planes' normals ({100 * support[j]:.0f} % of the flat points), "
        f"{ang[j]:.1f} deg from the camera's mean down axis (they agree within {GRAVITY_AGREEMENT_DEG:g} deg)",
    )


def _horizontal_basis(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.eye(3)[int(np.argmin(np.abs(g)))]
    a = a - (a @ g) * g
    a /= np.linalg.norm(a)
    return a, np.cross(g, a)


def manhattan_axis(normals, weights, gravity) -> np.ndarray | None:
    """The dominant horizontal direction of the vertical planes' normals, or ``None`` if there are none.

    The normals within :data:`VERTICAL_PLANE_DEG` of horizontal are projected on the plane
    normal to ``gravity``; their azimuths ``theta`` are averaged as ``4 theta`` (so normals
    90 degrees apart or opposite add up), starting from the fullest 2-degree bin and moving
    to the weighted circular mean of the azimuths within :data:`MODE_CONE_DEG` of it until
    it stays put.  Returns a unit vector normal to ``gravity`` (defined up to quarter turns).
    """
    g = unit_vector(gravity)
    n = np.asarray(normals, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    vertical = np.abs(n @ g) < np.sin(np.radians(VERTICAL_PLANE_DEG))
    if not np.any(w[vertical] > 0):
        return None
    a, b = _horizontal_basis(g)
    h, wv = n[vertical], w[vertical]
    phi = np.mod(4.0 * np.arctan2(h @ b, h @ a), 2 * np.pi)
    hist, edges = np.histogram(phi, bins=180, range=(0, 2 * np.pi), weights=wv)
    hist = hist + 0.5 * (np.roll(hist, 1) + np.roll(hist, -1))
    centre = float(edges[int(np.argmax(hist))] + np.pi / 180)
    half = 4.0 * np.radians(MODE_CONE_DEG)
    for _ in range(100):
        near = np.abs(np.angle(np.exp(1j * (phi - centre)))) < half
        new = float(np.angle(np.sum(wv[near] * np.exp(1j * phi[near]))))
        moved = abs(float(np.angle(np.exp(1j * (new - centre)))))
        centre = new
        if moved < 1e-13:
            break
    theta = centre / 4.0
    return np.cos(theta) * a + np.sin(theta) * b


def _frame_axes(points: np.ndarray, up: np.ndarray, wall: np.ndarray) -> np.ndarray:
    """Rows x, y, z of the map frame: z = up; x the horizontal axis of larger spread, sign by third moment."""
    side = np.cross(up, wall)
    c = points - points.mean(axis=0)
    u, v = c @ wall, c @ side
    x = wall if np.dot(u, u) >= np.dot(v, v) else side
    t = c @ x
    if np.sum(t**3) < 0:
        x = -x
    return np.stack([x, np.cross(up, x), up])


def estimate_scene_frame(points, poses=None, *, gravity=None, normals=None, origin=None) -> SceneFrame:
    """The map frame of a fused cloud: gravity and the dominant vertical-plane direction.

    Parameters
    ----------
    points : (P, 3) array
        The fused cloud in the dataset's world frame (metres).
    poses : (F, 4, 4) array, optional
        Camera-to-world poses of the frames fused (the down axis that checks and signs the
        planes' gravity); needed unless ``gravity`` is given.
    gravity : (3,) array, optional
        Gravity in the world frame given by the user (overrides the estimate; the note
        still says how far the planes' estimate is from it).
    normals : (P, 3) array, optional
        The cloud's own normals (a procedural cloud has exact ones); default PCA normals
        (:func:`point_normals`) with flatness weights.
    origin : (3,) array, optional
        Map origin in the world (default: the points' centroid).

    Returns
    -------
    SceneFrame
        ``T_map_world`` (rotation rows: the map's x, y, z axes in world coordinates; z up),
        the world gravity, its source and a note.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 3:
        raise SceneFrameError(f"expected a (P, 3) cloud of at least 3 points, got shape {P.shape}", field="points")
    if normals is None:
        idx, n, w = point_normals(P)
    else:
        idx = strided_index(P.shape[0], MAX_NORMAL_POINTS)
        n = np.asarray(normals, dtype=np.float64)[idx]
        n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        w = np.ones(idx.size)
    if gravity is not None:
        g = unit_vector(gravity)
        source = "given"
        dirs, support = normal_modes(n, w)
        near = [_angle_deg(d, g, axial=True) for d in dirs[support >= MIN_PLANE_SUPPORT]]
        note = "gravity given" + (f" ({min(near):.1f} deg from the nearest plane normal)" if near else "")
    else:
        if poses is None:
            raise SceneFrameError("estimating gravity needs the camera trajectory or a given gravity", field="poses")
        g, source, note = estimate_gravity(n, w, poses)
    wall = manhattan_axis(n, w, g)
    if wall is None:
        wall = _horizontal_basis(g)[0]
        note += "; no vertical planes, so the map's x axis is an arbitrary horizontal one"
    R = _frame_axes(P[idx], -g, wall)
    o = P.mean(axis=0) if origin is None else np.asarray(origin, dtype=np.float64).reshape(3)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ o
    return SceneFrame(T, g, source, note)


__all__ = [
    "GRAVITY_AGREEMENT_DEG",
    "MIN_PLANE_SUPPORT",
    "SceneFrame",
    "SceneFrameError",
    "camera_down_axis",
    "estimate_gravity",
    "estimate_scene_frame",
    "manhattan_axis",
    "parse_gravity",
    "unit_vector",
]
