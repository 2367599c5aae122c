"""Global localization on the procedural scene in a randomly rotated world frame, with the defaults.

The target: converged (position error below 10 cm from some frame on, and staying there)
within 30 frames in at least 9 of 10 seeds, for the hmgm and cim backends.  The whole
dataset (mesh, cloud, flight) is moved by a random rigid transform with yaw and tilt
(:func:`rigidly_moved`), so gravity is along no axis of the world; the map is made as
``cimloc map`` makes it (the depth frames of a mapping pass along the same flight, with
sensor noise of their own, fused with their poses, gravity and the
Manhattan frame estimated from them, the HMGM fitted in that frame in the banked mode, as
``cimloc map`` fits it by default, with as many components as ``cimloc map`` gives the
fused surface, :func:`cimloc.maps.init.surface_components`), and the filter runs with the
defaults of ``cimloc localize --mode global`` (20,000 particles, 256 pixels, the search's
noisy odometry model fed by ICP on the depth, ``--odometry icp``, the hand-over to the
adaptive model once converged, the simulated IMU prior from the map's gravity).  The cim backend
is the map programmed in the mode it was fitted for at sigma(V_TH) = 20 mV, its V_TH draw
seeded with the run's seed.

``python -m cimloc.studies.rotated_global OUT [--seeds 10] [--frames 60] [--odometry none]`` writes
``summary.json`` (one row per backend and seed) under OUT and prints the counts.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np

#: Position error (m) below which a global run has converged, and the frames it may take.
TARGET_M = 0.10
TARGET_FRAMES = 30


def random_rigid(seed: int) -> np.ndarray:
    """A rigid transform (4, 4) from ``seed``: uniform yaw, a tilt of 20-40 degrees, a shift of up to 5 m."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng([int(seed), 12])
    A = np.eye(4)
    A[:3, :3] = Rotation.from_euler(
        "zyx", [rng.uniform(-np.pi, np.pi), rng.uniform(0.35, 0.7), rng.uniform(-0.7, 0.7)]
    ).as_matrix()
    A[:3, 3] = rng.uniform(-5.0, 5.0, 3)
    return A


def rigidly_moved(scene, A: np.ndarray):
    """The procedural ``scene`` with its whole world moved by ``A``: mesh, cloud (and normals) and flight."""
    from cimloc.datasets import PointCloud, TriangleMesh

    R, t = A[:3, :3], A[:3, 3]
    normals = None if scene.cloud.normals is None else scene.cloud.normals @ R.T
    return replace(
        scene,
        mesh=TriangleMesh(scene.mesh.vertices @ R.T + t, scene.mesh.triangles),
        cloud=PointCloud(scene.cloud.points @ R.T + t, normals),
        poses=A @ scene.poses,
    )


def rotated_world(
    world_seed: int = 0,
    *,
    scene_seed: int = 0,
    scale: float = 0.25,
    map_frames: int = 150,
    components: int | None = None,
):
    """The moved scene's sequence and its map made as ``cimloc map`` does: ``(sequence, hmgm, A)``.

    ``components`` defaults to ``cimloc map``'s: one per 16 cm square of the fused surface.
    """
    from cimloc.cim.modes import fit_map_cloud
    from cimloc.datasets import kinect_noise, procedural_scene
    from cimloc.datasets.fusion import MAP_VOXEL_M, fuse_map_cloud
    from cimloc.studies.scenes import MAP_NOISE_SEED_OFFSET

    scene = procedural_scene(scene_seed)
    scene = replace(scene, camera=scene.camera.scaled(scale))
    A = random_rigid(world_seed)
    moved = rigidly_moved(scene, A)
    seq = moved.sequence(noise=kinect_noise, seed=scene_seed)
    # the map from a mapping pass along the same flight with sensor noise of its own
    mapping = moved.sequence(noise=kinect_noise, seed=scene_seed + MAP_NOISE_SEED_OFFSET)
    mc = fuse_map_cloud(mapping, voxel_m=MAP_VOXEL_M, max_frames=map_frames)
    # the banked mode is ``cimloc map``'s default (the device card's widths over one tile)
    hm = fit_map_cloud(mc, "hmgm", voxel_m=MAP_VOXEL_M, n_components=components, seed=0, desc="fitting the map")
    return seq, hm, A


def global_run(
    seq,
    hm,
    backend: str,
    seed: int,
    *,
    frames: int = 60,
    particles: int = 20000,
    odometry: str = "icp",
    controls=None,
) -> dict:
    """One global run with the defaults; its convergence to :data:`TARGET_M` and its errors.

    ``odometry`` is the control source (``cimloc localize``'s default ``"icp"``; ``"none"``
    leaves the search to the random walk until the hand-over); ``controls`` are its
    increments already computed for ``seq`` (:func:`cimloc.localize.odometry.odometry_controls`),
    so that the seeds share one ICP pass.
    """
    from cimloc.localize.config import FilterConfig
    from cimloc.localize.initialization import FreeSpace
    from cimloc.localize.metrics import convergence_frame, position_errors, trajectory_metrics
    from cimloc.localize.pipeline import build_backend
    from cimloc.localize.run import RunSettings, localize_sequence

    be = build_backend(backend, hm, vth_sigma_mV=20.0 if backend == "cim" else 0.0, seed=seed)
    run = localize_sequence(
        seq,
        be,
        settings=RunSettings(
            mode="global", n_particles=particles, gravity_world=tuple(hm.gravity_world_), odometry=odometry
        ),
        config=FilterConfig.for_global(particles),
        seed=seed,
        free_space=FreeSpace(hm.bounds_, hm.means_),
        frames=frames,
        desc=f"global {backend} seed {seed}",
        T_map_world=hm.T_map_world_,
        controls=controls,
    )
    err = position_errors(run.T_est, run.T_gt)
    conv = convergence_frame(err, TARGET_M)
    m = trajectory_metrics(run.T_est, run.T_gt, timestamps=run.timestamps)
    return {
        "backend": backend,
        "seed": int(seed),
        "odometry": run.extra["odometry_source"],
        "frames": int(len(err)),
        "converged_frame": conv,
        "target_met": conv is not None and conv < TARGET_FRAMES,
        "final_error_m": float(err[-1]),
        "ate_after_convergence_m": None if conv is None else float(np.sqrt(np.mean(err[conv:] ** 2))),
        "time_to_converge_s": m["time_to_converge_s"],
        "recall_5cm_5deg": m["recall_5cm_5deg"],
        "median_position_error_m": m["median_position_error_m"],
        "median_rotation_error_deg": m["median_rotation_error_deg"],
        "handover_frame": run.extra["handover_frame"],
        "ms_per_frame": float(1e3 * np.mean(run.seconds)),
        "load_average": os.getloadavg()[0],
    }


def summarize(rows: list[dict]) -> str:
    """One line of a backend's rows: the target's count, the median frame of convergence, recall and errors."""
    met = sum(r["target_met"] for r in rows)
    conv = [r["converged_frame"] for r in rows if r["converged_frame"] is not None]

    def med(key):
        return float(np.median([r[key] for r in rows])) if rows else float("nan")

    return (
        f"converged below {TARGET_M} m within {TARGET_FRAMES} frames in {met} of {len(rows)} seeds "
        f"(converged at all: {len(conv)}, median frame {np.median(conv) if conv else None}); "
        f"median recall at 5 cm / 5 deg {med('recall_5cm_5deg'):.2f}, median errors "
        f"{med('median_position_error_m'):.3f} m / {med('median_rotation_error_deg'):.1f} deg"
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m cimloc.studies.rotated_global OUT``: the global target in a rotated world."""
    import argparse
    import json

    from cimloc.fileio import write_json

    ap = argparse.ArgumentParser(prog="python -m cimloc.studies.rotated_global")
    ap.add_argument("out", type=Path)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--particles", type=int, default=20000)
    ap.add_argument("--world-seed", type=int, default=0)
    ap.add_argument("--backends", default="hmgm,cim")
    ap.add_argument("--odometry", default="icp", help="control source (default icp, as cimloc localize's)")
    a = ap.parse_args(argv)
    path = a.out / "summary.json"
    rows = json.loads(path.read_text())["runs"] if path.is_file() else []
    done = {(r["backend"], r["seed"]) for r in rows}
    from cimloc.localize.odometry import odometry_controls

    seq, hm, A = rotated_world(a.world_seed)
    controls = odometry_controls(a.odometry, seq, min(a.frames, len(seq)))
    for backend in a.backends.split(","):
        for seed in range(a.seeds):
            if (backend, seed) in done:
                continue
            rows.append(
                global_run(
                    seq,
                    hm,
                    backend,
                    seed,
                    frames=a.frames,
                    particles=a.particles,
                    odometry=a.odometry,
                    controls=controls,
                )
            )
            meta = {"world": A.tolist(), "map_frame_note": hm.frame_note_, "map_components": hm.n_components}
            write_json(path, {**meta, "runs": rows})
            print(json.dumps(rows[-1]), flush=True)
    for backend in a.backends.split(","):
        mine = [r for r in rows if r["backend"] == backend]
        print(f"{backend}: {summarize(mine)}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


__all__ = [
    "TARGET_M",
    "TARGET_FRAMES",
    "random_rigid",
    "rigidly_moved",
    "rotated_world",
    "global_run",
    "summarize",
    "main",
]
