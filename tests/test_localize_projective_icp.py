"""Projective point-to-plane ICP: normals of a plane by hand, the recovered increment of a rendered depth pair
against its known transform, a bare wall's free directions kept at the initial guess, full-rank steps
against NumPy's solve, and the same bits on every run."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cimloc.datasets import procedural_scene
from cimloc.geometry import PinholeCamera, backproject
from cimloc.geometry.poses import pose_inverse
from cimloc.localize.projective_icp import damped_step, depth_maps, register, smooth_depth

CAM = PinholeCamera(80.0, 80.0, 39.5, 29.5, 80, 60, 5000.0)


def _plane_depth(n, d, cam=CAM):
    """Depth of the plane ``n . X = d`` (camera frame) at every pixel: ``z = d / (n . ((u-cx)/fx, (v-cy)/fy, 1))``."""
    v, u = np.mgrid[0 : cam.height, 0 : cam.width]
    ray = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(u.shape)], -1)
    return (d / (ray @ np.asarray(n, float))).astype(np.float32)


def test_vertex_and_normal_maps_of_a_tilted_plane_by_hand():
    n = np.array([0.3, -0.2, 1.0])
    n /= np.linalg.norm(n)
    depth = _plane_depth(n, 2.0)
    V, N, ok = depth_maps(depth, CAM, smooth=0)
    assert ok[2:-2, 2:-2].all()
    v, u = np.nonzero(ok)
    np.testing.assert_allclose(V[v, u], backproject(depth, CAM, v, u), rtol=1e-6)
    np.testing.assert_allclose(N[v, u], np.tile(-n, (v.size, 1)), atol=1e-4)  # towards the camera: -n


def test_the_depth_filter_averages_within_a_surface_and_keeps_its_edges():
    d = np.full((4, 5), 2.0)
    d[:, 3:] = 3.0  # a step of 1 m: beyond the 5 % jump, never mixed
    d[1, 1] = 2.09  # within 5 %: averaged with its 8 neighbours at 2.0 (the step's 3.0 is beyond)
    d[3, 0] = 0.0  # no depth: stays none, and is no neighbour
    out = smooth_depth(d, 1, 0.05)
    assert out[3, 0] == 0.0
    np.testing.assert_allclose(out[:, 3:], 3.0)
    assert out[1, 1] == pytest.approx((8 * 2.0 + 2.09) / 9)
    assert out[0, 0] == pytest.approx((3 * 2.0 + 2.09) / 4)
    assert out[3, 1] == pytest.approx(5 * 2.0 / 5)  # its window: (2,0), (2,1), (2,2), (3,1), (3,2); (3,0) has no depth


def _rendered_pair(step):
    scene = procedural_scene(0, n_frames=8, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.25))
    seq = scene.sequence(slice(0, 8, step))
    truth = pose_inverse(seq.poses[0]) @ seq.poses[1]
    return seq, truth


def _errors(T, truth):
    E = pose_inverse(truth) @ T
    return np.linalg.norm(E[:3, 3]), np.rad2deg(Rotation.from_matrix(E[:3, :3]).magnitude())


def test_a_rendered_depth_pair_gives_its_known_relative_pose_the_same_bits_every_run():
    seq, truth = _rendered_pair(6)  # frames 0 and 6 of the flight: about 10 cm apart
    assert np.linalg.norm(truth[:3, 3]) > 0.05
    src, dst = depth_maps(seq[1].depth_m, seq.camera), depth_maps(seq[0].depth_m, seq.camera)
    T, fitness, points, normals = register(src, dst, seq.camera, np.eye(4))
    dt, dr = _errors(T, truth)
    assert dt < 0.005 and dr < 0.3 and fitness > 0.5
    assert points.shape == normals.shape and points.shape[0] > 100
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    again, *_ = register(src, dst, seq.camera, np.eye(4))
    assert np.array_equal(T, again)


def test_a_bare_wall_fixes_distance_and_tilt_and_keeps_the_slide_at_the_initial_guess():
    # the camera moves (3, 2, 5) cm towards a wall facing it: only the 5 cm towards it is seen
    d0 = _plane_depth([0, 0, 1.0], 2.0)
    d1 = _plane_depth([0, 0, 1.0], 1.95)
    init = np.eye(4)
    init[:3, 3] = [0.01, -0.01, 0.0]  # the guess slides 1 cm right and 1 cm up
    T, fitness, *_ = register(depth_maps(d1, CAM), depth_maps(d0, CAM), CAM, init)
    assert fitness > 0.9
    np.testing.assert_allclose(T[:3, 3], [0.01, -0.01, 0.05], atol=1e-5)  # float32 depth
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-5)


def test_an_undamped_step_is_the_gauss_newton_solve_and_a_direction_of_no_information_takes_none():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(200, 6))
    A, g = J.T @ J, J.T @ rng.normal(size=200)
    pts = rng.normal(size=(50, 3)) + [0, 0, 3]
    mom = np.concatenate([pts.sum(0), [np.sum(pts * pts)], [0.0]])
    np.testing.assert_allclose(damped_step(A, g, mom, 50, 0.0), np.linalg.solve(A, -g), rtol=1e-8)
    J[:, 3] = 0.0  # no match constrains the x translation
    A, g = J.T @ J, J.T @ rng.normal(size=200)
    half = rng.normal(size=(25, 3))  # matches centred on the camera: the centred parameters are the plain ones, scaled
    mom = np.concatenate([np.zeros(3), [2 * np.sum(half * half)], [0.0]])
    x = damped_step(A, g, mom, 50, 0.01)
    assert x[3] == pytest.approx(0.0, abs=1e-12)
    # damping shrinks the step: lambda = share * trace in the centred, scaled parameters
    assert np.linalg.norm(damped_step(A, g, mom, 50, 0.5)) < np.linalg.norm(x)
