"""The energy study's scene: the inputs of one localization step, for measuring what the array does.

:func:`localization_workload` builds, from a seed and nothing else, what one
particle-filter update on the chip sees: cimloc's procedural room, an HMGM fitted to its
cloud by :func:`cimloc.cim.modes.fit_map` (physically consistent widths from the device
card at the configuration's DAC scale, or the paper's widths in metres), programmed onto
the array, and one depth frame of the flight ray-cast at a ground-truth
pose, ``pixels`` of its non-zero pixels back-projected (eq. 5) for ``particles`` pose
hypotheses scattered around the true pose.  The array power of :mod:`cimloc.cim.energy`
is computed from the column currents these inputs draw (``cimloc energy``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cimloc.cim import CimConfig, CimError, ProgrammedArray, program_array
from cimloc.cim.modes import fit_map
from cimloc.device.card import load_card

__all__ = ["Workload", "localization_workload", "perturbed_poses", "workload_map"]

#: EM iterations and most points of the workload's map (a seeded subset that keeps the
#: extreme points, so the bounding box is the cloud's): a cheap map, enough for currents.
WORKLOAD_MAP_ITER = 8
WORKLOAD_MAX_POINTS = 3000


@dataclass
class Workload:
    """A programmed array and the points of one frame for K particles.

    Attributes
    ----------
    array : ProgrammedArray
    points : numpy.ndarray, shape (K, N, 3), float32
        Depth pixels in the map frame for each particle (m).
    true_pose : numpy.ndarray, shape (4, 4)
        Ground-truth ``T_wc`` of the frame.
    poses : numpy.ndarray, shape (K, 4, 4)
        Particle poses.
    hmgm
        The fitted map.
    """

    array: ProgrammedArray
    points: np.ndarray
    true_pose: np.ndarray
    poses: np.ndarray
    hmgm: object


def perturbed_poses(
    T_wc, n: int, rng: np.random.Generator, sigma_t_m: float = 0.05, sigma_rot_rad: float = np.deg2rad(2.0)
) -> np.ndarray:
    """``n`` poses around ``T_wc``: Gaussian translation (m) and rotation-vector (rad) noise, (n, 4, 4)."""
    from scipy.spatial.transform import Rotation

    T = np.repeat(np.asarray(T_wc, dtype=np.float64)[None], n, axis=0)
    dR = Rotation.from_rotvec(rng.normal(0.0, sigma_rot_rad, (n, 3))).as_matrix()
    T[:, :3, :3] = dR @ T[:, :3, :3]
    T[:, :3, 3] += rng.normal(0.0, sigma_t_m, (n, 3))
    return T


def workload_map(
    points,
    config: CimConfig,
    card,
    n_components: int,
    width_mode: str,
    seed: int,
    max_iter: int = WORKLOAD_MAP_ITER,
    max_points: int = WORKLOAD_MAX_POINTS,
):
    """The workload's map: :func:`cimloc.cim.modes.fit_map` on at most ``max_points`` of ``points``.

    ``width_mode = "device"``: the card's widths over ``config``'s DAC scale for the
    subset's bounding box (the banked mode's widths, with ``config``'s tiling);
    ``"metres"``: the paper's mode with its default widths.  The subset is seeded and keeps
    the extreme points, so the bounding box is the cloud's.
    """
    if width_mode not in ("device", "metres"):
        raise CimError(f"width mode must be 'device' or 'metres', got {width_mode!r}", field="width_mode")
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[0] > max_points:
        keep = np.unique(np.concatenate([pts.argmin(axis=0), pts.argmax(axis=0)]))
        rest = np.random.default_rng(seed).choice(pts.shape[0], max_points - keep.size, replace=False)
        pts = pts[np.unique(np.concatenate([keep, rest]))]
    mode = "banked" if width_mode == "device" else "paper"
    return fit_map(
        pts, "hmgm", n_components=n_components, cim_mode=mode, config=config, card=card, max_iter=max_iter, seed=seed
    )


def localization_workload(
    config: CimConfig,
    *,
    particles: int = 100,
    pixels: int = 185,
    n_components: int | None = None,
    width_mode: str | None = None,
    seed: int = 0,
    card=None,
    hmgm=None,
    frame: int = 30,
) -> Workload:
    """One particle-filter update's worth of chip inputs on cimloc's procedural scene.

    Parameters
    ----------
    config : CimConfig
    particles, pixels : int
        K pose hypotheses and N non-zero depth pixels per hypothesis.
    n_components : int, optional
        Components of the fitted map (default: the column budget).
    width_mode : str, optional
        Default ``config.width_mode``.
    seed : int
        Scene, fit, pixel choice, particle scatter and array programming.
    card : DeviceCard, optional
        Default: the config's card.
    hmgm : HMGM, optional
        A fitted map to use instead of fitting one (its frame must be the scene's).
    frame : int
        Frame of the flight to ray-cast.

    Returns
    -------
    Workload
    """
    from cimloc.datasets import procedural_scene, render_mesh_depth
    from cimloc.geometry import backproject, select_pixels, transform_points

    if particles < 1 or pixels < 1:
        raise CimError(f"particles and pixels must be >= 1, got {particles} and {pixels}", field="particles")
    card = load_card(config.device_card) if card is None else card
    mode = width_mode or config.width_mode
    rng = np.random.default_rng(seed)
    scene = procedural_scene(seed, n_frames=max(frame + 1, 2))
    if hmgm is None:
        hmgm = workload_map(scene.cloud.points, config, card, n_components or config.columns, mode, seed)
    array = program_array(hmgm, card, config, seed=seed, width_mode=mode)
    T_true = scene.poses[frame]
    depth = render_mesh_depth(scene.mesh, scene.camera, T_true[None])[0]
    v, u = select_pixels(depth, mode="count", n=pixels)
    pts_cam = backproject(depth, scene.camera, v, u)
    poses = perturbed_poses(T_true, particles, rng)
    points = transform_points(poses, pts_cam)
    return Workload(
        array=array, points=np.ascontiguousarray(points, dtype=np.float32), true_pose=T_true, poses=poses, hmgm=hmgm
    )
