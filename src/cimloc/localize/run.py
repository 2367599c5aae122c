"""Run the filter over a depth sequence: the settings, the loop and the per-frame result.

:func:`localize_sequence` is the callable the CLI, the demo, the benchmarks and the studies
share: a sequence (anything with ``camera``, ``len()``, ``seq[i] -> Frame(timestamp,
depth_m, T_wc)``), a likelihood backend, a mode (``"local"`` around the first
ground-truth pose, or ``"global"`` over the map's free space with a simulated IMU gravity
prior), and a seed.  A map fitted in the scene's own frame (``T_map_world``, see
:mod:`cimloc.maps.frame`) is localized in that frame: the ground truth that starts the
filter is left-multiplied by ``T_map_world`` once, the filter's particles live in the map
frame (so its motion noise, roughening and KLD bins do not depend on the dataset's world
frame either), and each frame's estimate is taken from the particles moved back to the
world frame; the per-pixel hot path is unchanged.  The run's files are written by
:func:`cimloc.localize.outputs.write_run`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from cimloc.errors import InputError
from cimloc.geometry.poses import pose_inverse
from cimloc.geometry.rotations import quat_multiply, rotmat_to_quat
from cimloc.localize.backends import LikelihoodBackend, PixelBackend
from cimloc.localize.config import MODES, FilterConfig
from cimloc.localize.estimates import estimate_pose
from cimloc.localize.filter import ParticleFilter
from cimloc.localize.initialization import FreeSpace, global_particles, local_particles, simulate_imu_gravity
from cimloc.localize.metrics import trajectory_metrics
from cimloc.localize.motion import MOTIONS, NoisyOdometry, RandomWalk, make_motion
from cimloc.localize.odometry import MAX_GAP_S, SOURCES, odometry_controls
from cimloc.localize.particles import ParticleSet
from cimloc.progress import progress


class RunError(InputError):
    """Bad run parameters (mode, particle count, a sequence without frames)."""


@dataclass(frozen=True)
class RunSettings:
    """How a localization run starts and moves.

    Parameters
    ----------
    mode : {"local", "global"}
    n_particles : int
        Particles at the start (global mode usually needs thousands, then KLD shrinks them).
    init_sigma_pos_m, init_sigma_rot_rad : float
        Spread of the local initialization around the first ground-truth pose.
    gravity_world : (3,) tuple
        Gravity direction in the dataset's world frame (``cimloc map`` estimates it and
        stores it in the map; the map frame's is ``R_map_world @ gravity_world``); ``None``
        when unknown (then only local mode without the IMU prior runs).
    imu_tilt_sigma_rad : float
        Tilt error of the simulated IMU gravity (global mode); ``None`` = no IMU, fully
        uniform 6-DoF initialization.
    clearance_m : float
        Free-space clearance of global particles from the map.
    odometry : str
        Where the control inputs ``u_t`` come from (:mod:`cimloc.localize.odometry`):
        ``"none"`` (default: the motion model alone), ``"icp"`` (from the depth),
        ``"recorded"`` (``sequence.odometry``, e.g. a ROS bag's odometry topic),
        ``"simulated"`` (the ground-truth increments corrupted once by noise), ``"auto"``
        (recorded where the sequence has it, else icp) or a TUM file path.  ``True`` /
        ``False`` stand for ``"auto"`` / ``"none"``.
    motion : {"adaptive", "random-walk"} or None
        The motion model (:func:`cimloc.localize.motion.make_motion`): the adaptive constant
        velocity (with a control input: Thrun's noisy odometry model on the frames that have
        one, its own velocity on the frames the odometry missed), or the paper's fixed-noise
        random walk (Thrun's model alone when there is a control input) with the spreads
        below.  None (default): adaptive in local mode, the random walk in global mode,
        where the filter's mean is no pose (the set spans the room) until it converges, so
        neither a velocity nor corrections can be taken from it; once it has converged the
        filter hands over to the adaptive model (``FilterConfig.handover``; not with odometry,
        whose increments move every particle already).
    odometry_max_gap_s : float
        Largest time between a depth frame and the odometry samples of a file.
    """

    mode: str = "local"
    n_particles: int = 100
    init_sigma_pos_m: float = 0.03
    init_sigma_rot_rad: float = 0.03
    gravity_world: tuple | None = (0.0, 1.0, 0.0)
    imu_tilt_sigma_rad: float | None = 0.02
    clearance_m: float = 0.25
    odometry: str = "none"
    random_walk_sigma_pos_m: float = 0.015
    random_walk_sigma_rot_rad: float = 0.015
    motion: str | None = None
    odometry_max_gap_s: float = MAX_GAP_S

    def __post_init__(self):
        if isinstance(self.odometry, (bool, np.bool_)):
            object.__setattr__(self, "odometry", "auto" if self.odometry else "none")
        if not isinstance(self.odometry, str) or not self.odometry:
            raise RunError(f"odometry = {self.odometry!r}; expected one of {SOURCES} or a file", field="odometry")
        if self.motion is None:
            object.__setattr__(self, "motion", "adaptive" if self.mode == "local" else "random-walk")
        if self.motion not in MOTIONS:
            raise RunError(f"motion = {self.motion!r}; expected one of {MOTIONS}", field="motion")
        if self.mode not in MODES:
            raise RunError(f"mode = {self.mode!r}; expected one of {MODES}", field="mode")
        if int(self.n_particles) != self.n_particles or self.n_particles < 1:
            raise RunError(f"n_particles = {self.n_particles!r}; expected a positive integer", field="particles")


@dataclass
class LocalizationRun:
    """Everything a run produced, frame by frame (F frames)."""

    timestamps: np.ndarray  # (F,) s
    T_est: np.ndarray  # (F, 4, 4) weighted mean pose
    T_best: np.ndarray  # (F, 4, 4) best particle
    T_gt: np.ndarray | None  # (F, 4, 4) ground truth
    lower: np.ndarray  # (F, 6) bounds of x, y, z, roll, pitch, yaw
    upper: np.ndarray  # (F, 6)
    covariance: np.ndarray  # (F, 6, 6)
    ess: np.ndarray  # (F,)
    n_particles: np.ndarray  # (F,) particles used in the frame
    n_pixels: np.ndarray  # (F,) pixels used (0 = update skipped)
    seconds: np.ndarray  # (F,) wall time of each filter step
    backend: str
    settings: dict
    config: dict
    seed: int
    chip: dict | None = None  # the emulated chip's frame time, power, energy (cim)
    extra: dict = field(default_factory=dict)

    def metrics(self) -> dict[str, Any]:
        """The content of ``metrics.json``."""
        m: dict[str, Any] = {"backend": self.backend, "mode": self.settings["mode"], "seed": self.seed}
        if self.T_gt is not None:
            m.update(trajectory_metrics(self.T_est, self.T_gt, timestamps=self.timestamps))
        m["ms_per_frame"] = float(1e3 * np.mean(self.seconds))
        m["ms_per_frame_median"] = float(1e3 * np.median(self.seconds))
        m["skipped_frames"] = int(np.sum(self.n_pixels == 0))
        m["particles_first"] = int(self.n_particles[0])
        m["particles_last"] = int(self.n_particles[-1])
        m["particles_mean"] = float(np.mean(self.n_particles))
        m["pixels_mean"] = float(np.mean(self.n_pixels[self.n_pixels > 0])) if np.any(self.n_pixels) else 0.0
        if self.chip is not None:
            m["chip"] = self.chip
        m["settings"] = self.settings
        m["filter"] = self.config
        m.update(self.extra)
        return m


def chip_summary(backend: LikelihoodBackend, n_particles: np.ndarray, n_pixels: np.ndarray) -> dict | None:
    """The emulated chip's cost of the run, if the backend has a chip model (:class:`PixelBackend`'s ``chip_report``).

    ``chip_report(n_particles, n_pixels) -> dict`` with ``frame_time_s``, ``power_W`` and
    ``energy_J`` for one frame; reported for the mean and the largest frame of the run.
    """
    used = n_pixels > 0
    if not isinstance(backend, PixelBackend) or not np.any(used):
        return None
    k, n = n_particles[used], n_pixels[used]
    report = backend.chip_report
    if report(int(k[0]), int(n[0])) is None:
        return None
    per_frame = [report(int(a), int(b)) for a, b in zip(k, n)]
    t = np.array([r["frame_time_s"] for r in per_frame])
    e = np.array([r["energy_J"] for r in per_frame])
    first = report(int(k[0]), int(n[0]))
    last = report(int(k[-1]), int(n[-1]))
    return {
        "frame_time_ms_mean": float(1e3 * t.mean()),
        "frame_time_ms_max": float(1e3 * t.max()),
        "energy_uJ_per_frame_mean": float(1e6 * e.mean()),
        "energy_mJ_total": float(1e3 * e.sum()),
        "power_uW": float(1e6 * last["power_W"]),
        "first_frame": first,
        "last_frame": last,
    }


def localize_sequence(
    sequence,
    backend: LikelihoodBackend,
    *,
    settings: RunSettings | None = None,
    config: FilterConfig | None = None,
    seed: int = 0,
    free_space: FreeSpace | None = None,
    frames: int | None = None,
    desc: str = "localize",
    on_frame: Callable | None = None,
    T_map_world: np.ndarray | None = None,
    controls: tuple[list, str] | None = None,
) -> LocalizationRun:
    """Run the particle filter along ``sequence`` and collect the per-frame estimates.

    Parameters
    ----------
    sequence : cimloc.datasets.Sequence-like
        ``camera``, ``len()``, ``seq[i] -> Frame``; frames whose ``depth_m`` is ``None``
        or all zero only predict.
    backend : LikelihoodBackend
    settings : RunSettings
    config : FilterConfig
    seed : int
        Seeds the filter (pixel draws, motion, resampling) and the initialization; the
        same seed gives the same trajectory.
    free_space : FreeSpace
        Required in global mode (and for recovery): where global particles are drawn.
    frames : int, optional
        Only the first ``frames`` frames.
    on_frame : callable, optional
        Called after each frame's step as ``on_frame(i, frame, filter, estimate)`` (e.g.
        :meth:`cimloc.localize.rerun_log.RerunLog.on_frame`); ``filter.info.weighted`` holds the
        particles weighted by the frame, before resampling.  The frame and the estimate are
        in the world frame, the filter's particles in the map's (``T_map_world``).
    T_map_world : (4, 4) array, optional
        The rigid transform from the sequence's world frame to the map's (the map's
        ``T_map_world_``); default identity.  Trajectories and metrics stay in the world frame.
    controls : (list, str), optional
        Control inputs already computed from ``settings.odometry`` for this sequence and their
        label (:func:`cimloc.localize.odometry.odometry_controls`' result, at least the run's
        frames long), so that runs over one sequence share one ICP pass.
    """
    settings = settings or RunSettings()
    config = config or FilterConfig()
    F = len(sequence) if frames is None else min(int(frames), len(sequence))
    if F < 1:
        raise RunError("the sequence has no frames", field="dataset")
    rng_init = np.random.default_rng([int(seed), 1])
    frame = _MapFrame(T_map_world)
    first = sequence[0]
    gt0 = None if first.T_wc is None else frame.to_map(first.T_wc)
    gravity_map = frame.direction_to_map(settings.gravity_world)
    gravity_c = None
    if settings.mode == "global" or config.recovery.enabled:
        if free_space is None:
            raise RunError("global localization and recovery need the map's free space", field="free_space")
        if settings.imu_tilt_sigma_rad is not None:
            if gravity_map is None:
                raise RunError("the simulated IMU gravity prior needs the gravity direction", field="gravity_world")
            if gt0 is None:
                raise RunError("the simulated IMU gravity prior needs the first ground-truth pose", field="imu")
            gravity_c = simulate_imu_gravity(gt0, gravity_map, settings.imu_tilt_sigma_rad, rng_init)

    def injector(n, rng):
        return global_particles(
            n,
            rng,
            free_space,
            gravity_camera=gravity_c,
            gravity_world=gravity_map,
            tilt_sigma_rad=settings.imu_tilt_sigma_rad or 0.0,
        )

    if settings.mode == "local":
        if gt0 is None:
            raise RunError("local mode needs the initial pose (the first frame's ground truth)", field="mode")
        particles = local_particles(
            settings.n_particles,
            rng_init,
            gt0,
            sigma_pos_m=settings.init_sigma_pos_m,
            sigma_rot_rad=settings.init_sigma_rot_rad,
        )
    else:
        particles = injector(settings.n_particles, rng_init)
    if controls is None:
        controls = odometry_controls(settings.odometry, sequence, F, seed=seed, max_gap_s=settings.odometry_max_gap_s)
    controls, odometry_source = controls
    if controls is not None and config.handover.enabled:  # odometry moves the set: nothing to hand over
        # (handing over to the adaptive model on the same increments tracked worse once converged:
        # 0.107 m against under 0.06 m after frame 15 in test_map_frame's global run)
        config = config.with_overrides({"handover.enabled": False})
    motion = _motion_model(settings, controls is not None)
    pf = ParticleFilter(
        backend,
        sequence.camera,
        motion=motion,
        config=config,
        rng=np.random.default_rng([int(seed), 0]),
        injector=injector if config.recovery.enabled else None,
        tracking_motion=make_motion("adaptive"),
    )
    pf.initialize(particles)
    out = {k: [] for k in ("t", "T_est", "T_best", "lo", "hi", "cov", "ess", "K", "N", "sec")}
    have_gt = gt0 is not None
    T_gt = []
    for i in progress(range(F), desc=desc, total=F):
        fr = first if i == 0 else sequence[i]
        K = len(pf.particles)
        u = None if controls is None else controls[i]
        if u is None and i > 0 and isinstance(motion, NoisyOdometry):
            u = np.eye(4)  # a frame the odometry missed: the fixed-noise model adds only its floor noise
        est = frame.estimate_to_world(pf.step(fr.depth_m, u), pf.info.weighted)
        if on_frame is not None:
            on_frame(i, fr, pf, est)
        out["t"].append(fr.timestamp)
        out["T_est"].append(est.T_mean)
        out["T_best"].append(est.T_best)
        out["lo"].append(est.lower)
        out["hi"].append(est.upper)
        out["cov"].append(est.covariance)
        out["ess"].append(est.ess)
        out["K"].append(K)
        out["N"].append(pf.info.n_pixels)
        out["sec"].append(pf.info.seconds)
        if have_gt:
            T_gt.append(fr.T_wc)
    K = np.array(out["K"])
    N = np.array(out["N"])
    return LocalizationRun(
        timestamps=np.array(out["t"], dtype=np.float64),
        T_est=np.array(out["T_est"]),
        T_best=np.array(out["T_best"]),
        T_gt=np.array(T_gt) if have_gt else None,
        lower=np.array(out["lo"]),
        upper=np.array(out["hi"]),
        covariance=np.array(out["cov"]),
        ess=np.array(out["ess"]),
        n_particles=K,
        n_pixels=N,
        seconds=np.array(out["sec"]),
        backend=backend.name,
        settings=_jsonable(asdict(settings)),
        config=config.to_dict(),
        seed=int(seed),
        chip=chip_summary(backend, K, N),
        extra={
            "odometry_source": odometry_source,
            "odometry_missed_frames": None if controls is None else sum(u is None for u in controls[1:F]),
            "motion": type(motion).__name__,
            "handover_frame": pf.handover_frame,
        },
    )


class _MapFrame:
    """Moves poses, directions, frames and estimates between the world frame and a map's frame."""

    def __init__(self, T_map_world):
        self.T_mw = np.eye(4) if T_map_world is None else np.asarray(T_map_world, dtype=np.float64)
        self.identity = bool(np.array_equal(self.T_mw, np.eye(4)))
        self.T_wm = pose_inverse(self.T_mw)
        self.q_wm = rotmat_to_quat(self.T_wm[:3, :3])

    def to_map(self, T_wc) -> np.ndarray:
        T = np.asarray(T_wc, dtype=np.float64)
        return T if self.identity else self.T_mw @ T

    def direction_to_map(self, v) -> np.ndarray | None:
        return None if v is None else self.T_mw[:3, :3] @ np.asarray(v, dtype=np.float64)

    def estimate_to_world(self, est, particles: ParticleSet):
        """The estimate of ``particles`` (map frame) moved to the world frame: mean, best, bounds, covariance."""
        if self.identity:
            return est
        R, t = self.T_wm[:3, :3], self.T_wm[:3, 3]
        q = quat_multiply(self.q_wm[None, :], particles.quaternions)
        world = ParticleSet(particles.positions @ R.T + t, q, particles.log_weights)
        return estimate_pose(world, updated=est.updated)


def _motion_model(settings: RunSettings, odometry: bool):
    """The run's motion model: :class:`AdaptiveMotion`, or the fixed-noise random walk / noisy odometry."""
    if settings.motion == "random-walk" and not odometry:
        return RandomWalk(settings.random_walk_sigma_pos_m, settings.random_walk_sigma_rot_rad)
    return make_motion(settings.motion, odometry=odometry)


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, (np.floating, np.integer)):
            v = v.item()
        elif isinstance(v, tuple):
            v = list(v)
        out[k] = v
    return out


__all__ = [
    "MODES",
    "RunError",
    "RunSettings",
    "LocalizationRun",
    "localize_sequence",
    "chip_summary",
]
