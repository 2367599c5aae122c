"""The procedural default scene: size, furniture, free flight, cloud on the surfaces, determinism."""

import numpy as np
import pytest

from cimloc.datasets import DatasetError, procedural_scene
from cimloc.datasets.procedural import _clearance


@pytest.fixture(scope="module")
def scene():
    return procedural_scene(0)


def test_room_and_objects(scene):
    L, W, H = scene.room_size
    assert 4.0 <= L <= 6.0 and 4.0 <= W <= 5.0 and 2.5 <= H <= 3.0
    kinds = {o.kind for o in scene.objects}
    assert kinds == {"box", "cylinder"} and 4 <= len(scene.objects) <= 10
    assert np.all(scene.mesh.vertices >= scene.bounds[0] - 1e-9) and np.all(
        scene.mesh.vertices <= scene.bounds[1] + 1e-9
    )


def test_flight_is_smooth_free_and_within_speed(scene):
    ts, T = scene.trajectory
    assert T.shape == (900, 4, 4) and np.allclose(np.diff(ts), 1 / 30)
    sp = scene.speeds()
    assert sp.min() >= 0.2 and sp.max() <= 1.0
    pos = T[:, :3, 3]
    assert _clearance(pos[:, :2], scene.room_size, scene.objects).min() >= 0.29
    assert pos[:, 2].min() > 0.5 and pos[:, 2].max() < scene.room_size[2] - 0.4
    # rotations: orthonormal, and no jump between frames (< 5 degrees per frame)
    R = T[:, :3, :3]
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-9)
    rel = np.einsum("fji,fjk->fik", R[:-1], R[1:])
    ang = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert ang.max() < np.radians(5)
    # camera y (down) stays close to world -z: small roll and pitch
    assert np.all(R[:, 2, 1] < -0.9)


def test_cloud_lies_on_the_surfaces_with_inward_normals(scene):
    c = scene.cloud
    assert len(c) == 20000 and c.normals is not None
    inside = np.all((c.points >= -1e-9) & (c.points <= scene.room_size + 1e-9), axis=1)
    assert inside.all()
    # normals point into free space: a small step along the normal stays in the room and leaves no object
    probe = c.points + 0.02 * c.normals
    assert np.all((probe > 0) & (probe < scene.room_size))
    for ob in scene.objects:
        inside = (ob.clearance(probe[:, :2]) < 0) & (probe[:, 2] < ob.size[2])
        assert not inside.any(), ob.label
    on_floor = np.isclose(c.points[:, 2], 0.0)
    assert np.allclose(c.normals[on_floor], [0, 0, 1])


def test_seeded_and_length_parameter():
    a, b = procedural_scene(3, n_frames=60), procedural_scene(3, n_frames=60)
    assert np.array_equal(a.poses, b.poses) and np.array_equal(a.cloud.points, b.cloud.points)
    c = procedural_scene(4, n_frames=60)
    assert not np.allclose(a.room_size, c.room_size)
    longer = procedural_scene(3, n_frames=120, n_points=500)
    assert np.allclose(longer.poses[:60], a.poses) and a.objects == longer.objects
    with pytest.raises(DatasetError, match="n_frames"):
        procedural_scene(0, n_frames=1)
