"""The compiled mesh ray caster: against planes worked out by hand and against Open3D's RaycastingScene."""

from __future__ import annotations

import numpy as np
import pytest

from cimloc.datasets import TriangleMesh, procedural_scene
from cimloc.datasets.errors import DatasetError
from cimloc.datasets.raycast import cast_depth
from cimloc.datasets.rendering import MeshRaycaster, open3d_available
from cimloc.geometry import PinholeCamera, pose_from_rotmat_trans

CAM = PinholeCamera(fx=100.0, fy=110.0, cx=31.5, cy=23.0, width=64, height=48)


def _rays(cam: PinholeCamera) -> np.ndarray:
    return cam.ray_directions()  # (H, W, 3), z = 1


def test_plane_facing_the_camera_is_at_its_distance():
    big = 10.0
    mesh = TriangleMesh(
        np.array([[-big, -big, 2.0], [big, -big, 2.0], [big, big, 2.0], [-big, big, 2.0]]), [[0, 1, 2], [0, 2, 3]]
    )
    d = cast_depth(mesh.vertices, mesh.triangles, CAM, np.eye(4))
    assert d.shape == (1, 48, 64) and d.dtype == np.float32
    np.testing.assert_array_equal(d, 2.0)


def test_tilted_plane_depth_is_d_over_n_dot_ray():
    """Plane n . X = h: the ray t d meets it at t = h / (n . d), which is the depth (d_z = 1)."""
    n = np.array([0.3, -0.2, 1.0])
    n /= np.linalg.norm(n)
    h = 1.7
    # a big square in that plane around its closest point
    e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    c = n * h
    V = np.array([c + 20 * (a * e1 + b * e2) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    d = cast_depth(V, np.array([[0, 1, 2], [0, 2, 3]]), CAM, np.eye(4))[0]
    want = h / (_rays(CAM) @ n)
    np.testing.assert_allclose(d, want, rtol=1e-6)


def test_floor_reaching_behind_the_camera_is_clipped_not_lost():
    """A floor y = 0.5 (y down) from 30 m behind to 30 m ahead: rows below the horizon see it at z = 0.5 / y_ray."""
    V = np.array([[-30.0, 0.5, -30.0], [30.0, 0.5, -30.0], [30.0, 0.5, 30.0], [-30.0, 0.5, 30.0]])
    d = cast_depth(V, np.array([[0, 1, 2], [0, 2, 3]]), CAM, np.eye(4))[0]
    y = _rays(CAM)[..., 1]
    x = _rays(CAM)[..., 0]
    z = np.where(y > 0, 0.5 / np.where(y > 0, y, 1.0), 0.0)
    inside = (y > 0) & (z <= 30.0) & (np.abs(x * z) <= 30.0)
    np.testing.assert_allclose(d[inside], z[inside], rtol=1e-6)
    assert (d[y <= 0] == 0).all()  # above the horizon: nothing


def test_nearest_surface_wins_and_a_moved_camera_sees_it_moved():
    quad = np.array([[-5.0, -5.0, 0.0], [5.0, -5.0, 0.0], [5.0, 5.0, 0.0], [-5.0, 5.0, 0.0]])
    V = np.concatenate([quad + [0, 0, 3.0], quad + [0, 0, 1.5]])  # the nearer one second
    T = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    T_wc = pose_from_rotmat_trans(np.eye(3), [0.0, 0.0, -0.5])  # camera 0.5 m further back
    d = cast_depth(V, T, CAM, np.stack([np.eye(4), T_wc]))
    np.testing.assert_array_equal(d[0], 1.5)
    np.testing.assert_allclose(d[1], 2.0, rtol=1e-7)


def test_rays_missing_everything_are_zero():
    V = np.array([[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.0, 0.1, 1.0]])
    d = cast_depth(V, np.array([[0, 1, 2]]), CAM, np.eye(4))[0]
    hit = d > 0
    assert 0 < hit.sum() < d.size
    np.testing.assert_array_equal(d[hit], 1.0)
    # the hit pixels are those whose ray passes inside the triangle (barycentric test by hand)
    r = _rays(CAM)
    a, b, c = V[:, :2]
    p = r[..., :2]  # the ray meets z = 1 at (x, y)

    def side(p0, p1):
        return (p1[0] - p0[0]) * (p[..., 1] - p0[1]) - (p1[1] - p0[1]) * (p[..., 0] - p0[0])

    s1, s2, s3 = side(a, b), side(b, c), side(c, a)
    inside = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
    np.testing.assert_array_equal(hit, inside)


@pytest.fixture(scope="module")
def room():
    cam = PinholeCamera.rgbd_scenes_v2().scaled(0.5)
    return procedural_scene(0, n_frames=90, camera=cam)


def _compare(mesh, cam, T):
    o3d = MeshRaycaster(mesh, cam, backend="open3d").render(T)
    ours = MeshRaycaster(mesh, cam, backend="numba").render(T)
    both = (o3d > 0) & (ours > 0)
    return o3d, ours, both


def _close(ours, o3d):
    """Equal to float32 precision: 2e-6 relative for nearly every pixel; Open3D casts float32 rays in
    world coordinates, whose error grows as 1 / cos(incidence), so at grazing angles up to 1e-5."""
    rel = np.abs(ours - o3d) / o3d
    assert np.mean(rel < 2e-6) > 0.9999, np.sort(rel)[-10:]
    assert rel.max() < 1e-5, rel.max()


def test_equals_open3d_on_the_procedural_room(room):
    o3d, ours, both = _compare(room.mesh, room.camera, room.poses[::6])
    assert (o3d > 0).mean() > 0.99  # a closed room: almost every ray hits
    assert ((o3d > 0) != (ours > 0)).mean() < 1e-4  # at most a grazing edge pixel differs
    _close(ours[both], o3d[both])


def test_equals_open3d_on_an_open_mesh_with_misses(room):
    keep = np.random.default_rng(0).random(room.mesh.triangles.shape[0]) < 0.5
    mesh = TriangleMesh(room.mesh.vertices, room.mesh.triangles[keep])
    o3d, ours, both = _compare(mesh, room.camera, room.poses[::10])
    assert 0.05 < (o3d == 0).mean() < 0.95
    assert ((o3d > 0) != (ours > 0)).mean() < 1e-4
    _close(ours[both], o3d[both])


def test_backend_choice():
    mesh = TriangleMesh(np.eye(3), [[0, 1, 2]])
    assert MeshRaycaster(mesh, CAM).backend == ("open3d" if open3d_available() else "numba")
    assert MeshRaycaster(mesh, CAM, backend="numba").backend == "numba"
    with pytest.raises(DatasetError, match="backend"):
        MeshRaycaster(mesh, CAM, backend="embree")
