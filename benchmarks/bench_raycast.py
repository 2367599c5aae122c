"""Ray casting the procedural room: cimloc's compiled caster against Open3D's RaycastingScene (Embree).

16 frames of the demo's flight at 640x480 and at the demo's 160x120; the scene (and for
Open3D its BVH) is built once outside the timing, as the renderers reuse it per frame.
The baseline row is absent where Open3D is not installed.  Targets: no slower than Open3D,
and at 640x480 at least 100 frames/s with all 16 frames of the batch cast in one call.
"""

from __future__ import annotations

import numpy as np

from benchmarks.harness import compare, load_average
from cimloc.datasets import procedural_scene
from cimloc.datasets.rendering import MeshRaycaster, open3d_available
from cimloc.geometry import PinholeCamera


def rows() -> list[dict]:
    out = []
    for scale in (1.0, 0.25):
        cam = PinholeCamera.rgbd_scenes_v2().scaled(scale)
        scene = procedural_scene(0, n_frames=16, camera=cam)
        ours = MeshRaycaster(scene.mesh, cam, backend="numba")
        base = MeshRaycaster(scene.mesh, cam, backend="open3d") if open3d_available() else None
        if base is not None:
            a, b = ours.render(scene.poses), base.render(scene.poses)
            both = (a > 0) & (b > 0)
            assert np.array_equal(a > 0, b > 0) or np.mean((a > 0) != (b > 0)) < 1e-4
            assert np.max(np.abs(a[both] - b[both]) / b[both]) < 1e-5
        r = compare(
            f"mesh ray cast {cam.width}x{cam.height} x16 frames (numba)",
            lambda ours=ours, T=scene.poses: ours.render(T),
            "Open3D RaycastingScene",
            None if base is None else (lambda base=base, T=scene.poses: base.render(T)),
            repeats=5,
            warmup=1,
            triangles=int(scene.mesh.triangles.shape[0]),
            frames_per_call=len(scene.poses),
            target="ratio >= 1" + (" and frames_per_s >= 100" if scale == 1.0 else ""),
        )
        r["params"]["frames_per_s"] = len(scene.poses) / r["ours_s"]
        r["params"]["load_average_1min"] = load_average()
        out.append(r)
    return out
