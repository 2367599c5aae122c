"""cimloc.geometry.camera: the pinhole camera, pixel selection, eq. 5a and eq. 5 end to end."""

import numpy as np
import pytest

from cimloc.geometry.camera import PinholeCamera, backproject, depth_to_world, project_points, select_pixels
from cimloc.geometry.errors import GeometryError


def test_camera_presets_and_scaling():
    c = PinholeCamera.rgbd_scenes_v2()
    assert (c.fx, c.cx, c.cy, c.width, c.height, c.depth_scale) == (570.3, 320, 240, 640, 480, 1000)
    t = PinholeCamera.tum()
    assert (t.fx, t.cx, t.depth_scale) == (525.0, 319.5, 5000)
    h = t.scaled(0.5)
    assert (h.width, h.height) == (320, 240) and h.fx == pytest.approx(262.5) and h.cx == pytest.approx(159.5)
    # a pixel centre keeps its ray: the centre of the 2x2 block (0..1) maps to pixel 0 of the half image
    assert (0.5 - t.cx) / t.fx == pytest.approx((0 - h.cx) / h.fx)
    with pytest.raises(GeometryError, match="fx"):
        PinholeCamera(-1, 1, 0, 0, 10, 10, 1000)


def test_ray_directions_project_back_onto_their_pixels():
    cam = PinholeCamera.tum().scaled(0.125)
    d = cam.ray_directions()
    assert d.shape == (cam.height, cam.width, 3) and np.all(d[..., 2] == 1.0)
    u, v, z = project_points(d.reshape(-1, 3), cam)
    vv, uu = np.mgrid[0 : cam.height, 0 : cam.width]
    assert np.allclose(u, uu.ravel()) and np.allclose(v, vv.ravel()) and np.all(z == 1.0)
    assert np.allclose(cam.K @ d[3, 5], [5, 3, 1])


def test_select_pixels_modes():
    d = np.zeros((6, 8), np.float32)
    d[1:5, 2:7] = 2.0
    d[3, 3] = np.nan
    v, u = select_pixels(d)
    assert v.size == 19 and np.all(d[v, u] > 0)
    v, u = select_pixels(d, mode="stride", stride=2)
    assert np.all(v % 2 == 0) and np.all(u % 2 == 0) and np.all(d[v, u] > 0)
    a = select_pixels(d, mode="random", n=5, rng=3)
    b = select_pixels(d, mode="random", n=5, rng=np.random.default_rng(3))
    assert np.array_equal(a[0], b[0]) and a[0].size == 5 and len(set(zip(*a))) == 5
    v, u = select_pixels(d, mode="count", n=40)
    assert v.size == 40 and np.all(d[v, u] > 0)
    with pytest.raises(GeometryError, match="rng"):
        select_pixels(d, mode="random", n=3)
    with pytest.raises(GeometryError, match="no valid pixel"):
        select_pixels(np.zeros((3, 3)), mode="count", n=3)
    with pytest.raises(GeometryError, match="mode"):
        select_pixels(d, mode="bogus")


def test_backproject_inverts_projection():
    cam = PinholeCamera.tum()
    rng = np.random.default_rng(0)
    d = rng.uniform(0.5, 5.0, size=cam.shape).astype(np.float32)
    v, u = select_pixels(d, mode="random", n=500, rng=rng)
    p = backproject(d, cam, v, u)
    assert p.dtype == np.float32 and p.shape == (500, 3)
    uu, vv, zz = project_points(p, cam)
    assert np.allclose(uu, u, atol=1e-3) and np.allclose(vv, v, atol=1e-3) and np.allclose(zz, d[v, u])


def test_project_points_behind_the_camera_is_nan():
    u, v, z = project_points(np.array([[0.1, 0.2, -1.0], [0.0, 0.0, 0.0], [0.5, -0.5, 2.0]]), PinholeCamera.tum())
    assert np.isnan(u[:2]).all() and np.isnan(v[:2]).all()
    assert u[2] == pytest.approx(319.5 + 525 * 0.25) and v[2] == pytest.approx(239.5 - 525 * 0.25)


def test_depth_of_a_plane_back_projects_onto_the_plane():
    """A fronto-parallel plane seen by a tilted camera: every world point lies on it."""
    cam = PinholeCamera.rgbd_scenes_v2().scaled(0.25)
    # camera 2 m above the floor z = 0, looking straight down (camera z = world -z)
    R = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [0.3, -0.2, 2.0]
    depth = np.full(cam.shape, 2.0, np.float32)
    pts = depth_to_world(depth, cam, T[None])
    assert pts.shape == (1, cam.width * cam.height, 3)
    assert np.allclose(pts[0, :, 2], 0.0, atol=1e-5)
