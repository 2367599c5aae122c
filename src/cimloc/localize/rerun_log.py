"""A localization run in the rerun viewer: an ``.rrd`` file, or a viewer spawned live.

:class:`RerunLog` logs, under ``world/``:

- ``map/means`` and ``map/components`` (static): the map's component means and one
  ellipsoid per component at its ``e^-2`` level (a GMM: the covariance's principal axes at
  two standard deviations; an HMGM: eq. 10's per-axis half-width where ``g = 2``, axis
  aligned), and ``map/samples``: points drawn from the map;
- per frame, on the timelines ``frame`` (index) and ``time`` (the frame's timestamp, s):
  ``depth`` (the frame's depth points placed by the estimate), ``particles`` (the weighted
  particles before resampling, coloured by weight, with a ``weight`` component),
  ``estimate/pose`` (the weighted mean, with the camera's frustum), ``estimate/covariance``
  (the position covariance's ellipsoid at two standard deviations), ``estimate/trajectory``,
  ``ground_truth/pose`` and ``ground_truth/trajectory``;

and the scalars ``metrics/position_error_m``, ``metrics/ess`` and ``metrics/particles``.
:meth:`RerunLog.on_frame` is the frame callback of
:func:`cimloc.localize.run.localize_sequence`.  A file is written beside its target and
moved into place by :meth:`RerunLog.close`; on an error nothing is left.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cimloc.errors import InputError
from cimloc.fileio import atomic_path
from cimloc.geometry import backproject, rotmat_to_quat, select_pixels

#: Trajectory vertices logged per frame at most (the history is thinned beyond it).
MAX_TRAJECTORY_POINTS = 512
#: The e^-2 level of a component (two standard deviations of a Gaussian).
LEVEL_EXPONENT = 2.0


class RerunError(InputError):
    """rerun is not installed, or the recording cannot be written."""


def _rr():
    try:
        import rerun as rr
    except ImportError:
        raise RerunError(
            "the 3D view needs rerun-sdk; install it with `pip install cimloc[viz]`", field="--rerun"
        ) from None
    return rr


def _xyzw(R: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` (x, y, z, w) of rotations ``(..., 3, 3)``, as rerun takes them."""
    q = rotmat_to_quat(R)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def covariance_ellipsoids(cov: np.ndarray, n_std: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Half sizes ``(M, 3)`` and rotations ``(M, 3, 3)`` of the ``n_std``-sigma ellipsoids of covariances ``(M, 3, 3)``.

    The columns of each rotation are the principal axes (eigenvectors, right-handed).
    """
    cov = np.asarray(cov, dtype=np.float64).reshape(-1, 3, 3)
    w, V = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, 1, 2)))
    V[:, :, 2] *= np.sign(np.linalg.det(V))[:, None]  # a rotation, not a reflection
    return n_std * np.sqrt(np.maximum(w, 0.0)), V


def map_ellipsoids(model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres ``(M, 3)``, half sizes ``(M, 3)`` and rotations ``(M, 3, 3)`` of a map's components at ``e^-2``."""
    from cimloc.localize.pipeline import map_kind
    from cimloc.maps.normalizer import hmg_inverse_exponent

    means = np.asarray(model.means_, dtype=np.float64)
    M = means.shape[0]
    if map_kind(model) == "gmm":
        half, R = covariance_ellipsoids(model.covariances_, np.sqrt(2.0 * LEVEL_EXPONENT))
        return means, half, R
    sig = np.broadcast_to(model.sigma_, (M, 3))
    alp = np.broadcast_to(model.alpha_, (M, 3))
    half = hmg_inverse_exponent(LEVEL_EXPONENT, sig, alp)
    return means, np.asarray(half, dtype=np.float64), np.broadcast_to(np.eye(3), (M, 3, 3))


def map_samples(model, n: int, seed: int = 0) -> np.ndarray:
    """``n`` points drawn from a map (an HMGM by its exact sampler, a GMM from its Gaussians)."""
    from cimloc.localize.pipeline import map_kind

    rng = np.random.default_rng(seed)
    if map_kind(model) == "hmgm":
        return model.sample(n, rng)[0]
    labels = rng.choice(model.means_.shape[0], size=n, p=model.weights_)
    L = np.linalg.cholesky(model.covariances_[labels])
    return model.means_[labels] + np.einsum("nij,nj->ni", L, rng.standard_normal((n, 3)))


#: Colour ramp of the weights, low to high (viridis' ends and middle, sRGB).
_RAMP = np.array([[68, 1, 84], [33, 145, 140], [253, 231, 37]], dtype=np.float64)


def _weight_colors(w: np.ndarray) -> np.ndarray:
    """RGB ``(n, 3)`` uint8 of weights ``w`` relative to the largest."""
    x = w / w.max() if w.size and w.max() > 0 else np.zeros_like(w)
    pos = np.linspace(0.0, 1.0, len(_RAMP))
    return np.stack([np.interp(x, pos, _RAMP[:, c]) for c in range(3)], axis=1).round().astype(np.uint8)


def _thin(points: list) -> np.ndarray:
    p = np.asarray(points)
    if len(p) <= MAX_TRAJECTORY_POINTS:
        return p
    idx = np.unique(np.linspace(0, len(p) - 1, MAX_TRAJECTORY_POINTS).round().astype(int))
    return p[idx]


class RerunLog:
    """Logs a run to an ``.rrd`` file (``path``) and/or a spawned viewer (``spawn``); see the module docstring.

    Parameters
    ----------
    path : path-like, optional
        The ``.rrd`` file to write.
    spawn : bool
        Start a rerun viewer and stream to it as the run goes.
    camera : PinholeCamera, optional
        Intrinsics for the frustum at the estimate.
    gravity_world : (3,) array, optional
        Gravity in the map frame; an axis-aligned one sets the view's up axis.
    max_depth_points, map_points : int
        Depth points per frame (a pixel grid) and samples of the map.
    """

    def __init__(
        self,
        path: str | os.PathLike | None = None,
        *,
        spawn: bool = False,
        camera=None,
        gravity_world=None,
        max_depth_points: int = 4096,
        map_points: int = 20000,
        application_id: str = "cimloc",
    ):
        rr = _rr()
        if path is None and not spawn:
            raise RerunError("give an .rrd file or spawn a viewer", field="--rerun")
        self.path = None if path is None else Path(path)
        if self.path is not None and self.path.suffix != ".rrd":
            raise RerunError("expected an .rrd file name", path=self.path, field="--rerun")
        self.camera = camera
        self.max_depth_points = int(max_depth_points)
        self.map_points = int(map_points)
        self._est: list[np.ndarray] = []
        self._gt: list[np.ndarray] = []
        self._tmp: Path | None = None
        self.rec = rr.RecordingStream(application_id)
        self.rec.set_log_time_enabled(False)  # the recording holds the run's times only
        self._stack = contextlib.ExitStack()
        if self.path is not None:  # written beside the target, renamed onto it by close()
            self._tmp = self._stack.enter_context(atomic_path(self.path))
        if spawn and self._tmp is not None:  # the viewer and the file side by side
            self.rec.spawn(connect=False)
            self.rec.set_sinks(rr.GrpcSink(), rr.FileSink(str(self._tmp)))
        elif spawn:
            self.rec.spawn()
        else:
            self.rec.save(self._tmp)
        self._log_view(gravity_world)

    def _log_view(self, gravity_world) -> None:
        rr = _rr()
        if gravity_world is None:
            return
        g = np.asarray(gravity_world, dtype=np.float64)
        views = {
            (0, 0, -1): rr.ViewCoordinates.RIGHT_HAND_Z_UP,
            (0, 0, 1): rr.ViewCoordinates.RIGHT_HAND_Z_DOWN,
            (0, 1, 0): rr.ViewCoordinates.RIGHT_HAND_Y_DOWN,
            (0, -1, 0): rr.ViewCoordinates.RIGHT_HAND_Y_UP,
        }
        key = tuple(int(v) for v in np.round(g / np.linalg.norm(g)))
        if key in views and np.allclose(g / np.linalg.norm(g), key):
            self.rec.log("world", views[key], static=True)

    def log_map(self, model, seed: int = 0) -> None:
        """The map's means, component ellipsoids and samples (static), moved from the map's frame to the world."""
        rr = _rr()
        centers, half, R = map_ellipsoids(model)
        self._T_wm = np.linalg.inv(
            getattr(model, "T_map_world_", np.eye(4))
        )  # the filter's particles live in the map frame
        Rw, tw = self._T_wm[:3, :3], self._T_wm[:3, 3]
        centers, R = centers @ Rw.T + tw, Rw @ R
        w = np.asarray(model.weights_, dtype=np.float64)
        self.rec.log("world/map/means", rr.Points3D(centers, radii=0.01, colors=[200, 200, 200]), static=True)
        self.rec.log(
            "world/map/components",
            rr.Ellipsoids3D(
                centers=centers, half_sizes=half, quaternions=_xyzw(R), colors=_weight_colors(w), line_radii=0.002
            ),
            rr.AnyValues(weight=w),
            static=True,
        )
        if self.map_points > 0:
            pts = map_samples(model, self.map_points, seed) @ Rw.T + tw
            self.rec.log("world/map/samples", rr.Points3D(pts, radii=0.005, colors=[150, 150, 150]), static=True)

    def on_frame(self, i: int, frame, pf, est) -> None:
        """Log frame ``i``: depth in the world, the weighted particles, the estimate and the ground truth."""
        rr = _rr()
        rec = self.rec
        rec.set_time("frame", sequence=int(i))
        rec.set_time("time", timestamp=float(frame.timestamp))
        T = np.asarray(est.T_mean, dtype=np.float64)
        if frame.depth_m is not None and np.any(frame.depth_m > 0):
            d = frame.depth_m
            stride = max(1, int(np.ceil(np.sqrt(d.size / self.max_depth_points))))
            v, u = select_pixels(d, mode="stride", stride=stride)
            pts = backproject(d, pf.camera, v, u) @ T[:3, :3].T + T[:3, 3]
            rec.log("world/depth", rr.Points3D(pts, radii=0.008, colors=[230, 120, 40]))
        else:
            rec.log("world/depth", rr.Clear(recursive=False))
        parts = pf.info.weighted if pf.info.weighted is not None else pf.particles
        w = np.exp(parts.log_weights - parts.log_weights.max())
        w /= w.sum()
        T_wm = getattr(self, "_T_wm", np.eye(4))
        rec.log(
            "world/particles",
            rr.Points3D(
                parts.positions @ T_wm[:3, :3].T + T_wm[:3, 3],
                radii=0.004 + 0.02 * np.sqrt(w / w.max()),
                colors=_weight_colors(w),
            ),
            rr.AnyValues(weight=w),
        )
        rec.log("world/estimate/pose", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        if self.camera is not None:
            rec.log(
                "world/estimate/pose/camera",
                rr.Pinhole(
                    image_from_camera=self.camera.K,
                    resolution=[self.camera.width, self.camera.height],
                    image_plane_distance=0.2,
                ),
            )
        half, R = covariance_ellipsoids(np.asarray(est.covariance)[:3, :3])
        rec.log(
            "world/estimate/covariance",
            rr.Ellipsoids3D(centers=T[None, :3, 3], half_sizes=half, quaternions=_xyzw(R), colors=[40, 160, 255]),
        )
        self._est.append(T[:3, 3].copy())
        rec.log("world/estimate/trajectory", rr.LineStrips3D([_thin(self._est)], colors=[40, 160, 255], radii=0.005))
        if frame.T_wc is not None:
            G = np.asarray(frame.T_wc, dtype=np.float64)
            rec.log("world/ground_truth/pose", rr.Transform3D(translation=G[:3, 3], mat3x3=G[:3, :3]))
            self._gt.append(G[:3, 3].copy())
            rec.log(
                "world/ground_truth/trajectory", rr.LineStrips3D([_thin(self._gt)], colors=[60, 200, 60], radii=0.005)
            )
            rec.log("metrics/position_error_m", rr.Scalars(float(np.linalg.norm(T[:3, 3] - G[:3, 3]))))
        rec.log("metrics/ess", rr.Scalars(float(est.ess)))
        rec.log("metrics/particles", rr.Scalars(float(len(parts.positions))))

    def close(self) -> Path | None:
        """Flush the recording and move the file into place; returns its path."""
        self.rec.flush()
        self.rec.disconnect()
        self._stack.close()
        self._tmp = None
        return self.path

    def abort(self) -> None:
        """Drop the recording: the temporary file is removed, the target left as it was."""
        with contextlib.suppress(Exception):
            self.rec.disconnect()
        self._stack.__exit__(RerunError, RerunError("aborted"), None)
        self._tmp = None

    def __enter__(self) -> RerunLog:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


@dataclass
class Recording:
    """What :func:`read_recording` gets back from a recording: the map and, per logged frame, the run.

    ``frames`` (F,) are the frame indices; ``particles`` and ``weights`` hold one array per
    frame (``(K_t, 3)``, ``(K_t,)``), ``depth`` one ``(N_t, 3)`` array (empty on a frame
    without depth); ``estimate`` and ``ground_truth`` are ``(F, 3)`` positions (``None``
    without ground truth).
    """

    map_means: np.ndarray
    map_half_sizes: np.ndarray
    map_weights: np.ndarray
    map_samples: np.ndarray
    frames: np.ndarray
    particles: list[np.ndarray]
    weights: list[np.ndarray]
    depth: list[np.ndarray]
    estimate: np.ndarray
    ground_truth: np.ndarray | None


def read_recording(path: str | os.PathLike) -> Recording:
    """Read a recording written by :class:`RerunLog` back with rerun's own reader."""
    try:
        from rerun.chunk import RrdReader
    except ImportError:
        raise RerunError("reading a recording needs rerun-sdk; install cimloc[viz]", path=path) from None
    path = Path(path)
    try:
        chunks = RrdReader(path).stream().to_chunks()
    except Exception as exc:  # rerun's reader raises its own errors on a damaged or foreign file
        raise RerunError(f"cannot read the recording ({type(exc).__name__}: {exc})", path=path) from None
    cols: dict[str, dict[str, list]] = {}
    for c in chunks:
        b = c.to_record_batch()
        frames = b.column("frame").to_pylist() if "frame" in b.schema.names else [-1] * b.num_rows
        ent = cols.setdefault(c.entity_path, {})
        for name in b.schema.names:
            ent.setdefault(name, []).extend(zip(frames, b.column(name).to_pylist()))

    def rows(entity: str, column: str) -> list:
        got = cols.get(entity, {}).get(column)
        if got is None:
            raise RerunError(f"no {column} of {entity} in the recording; not one of cimloc localize --rerun", path=path)
        return [v for _, v in sorted(got, key=lambda r: r[0])]

    def arr(v) -> np.ndarray:
        return np.asarray(v if v is not None else [], dtype=np.float64).reshape(-1, 3)

    frames = np.array(sorted(f for f, _ in cols.get("/world/particles", {}).get("frame", [])), dtype=np.int64)
    gt = cols.get("/world/ground_truth/pose")
    return Recording(
        map_means=arr(rows("/world/map/means", "Points3D:positions")[0]),
        map_half_sizes=arr(rows("/world/map/components", "Ellipsoids3D:half_sizes")[0]),
        map_weights=np.asarray(rows("/world/map/components", "weight")[0], dtype=np.float64),
        map_samples=arr(cols.get("/world/map/samples", {}).get("Points3D:positions", [(0, None)])[0][1]),
        frames=frames,
        particles=[arr(v) for v in rows("/world/particles", "Points3D:positions")],
        weights=[np.asarray(v, dtype=np.float64) for v in rows("/world/particles", "weight")],
        depth=_per_frame(cols.get("/world/depth", {}), frames, arr),
        estimate=arr(rows("/world/estimate/pose", "Transform3D:translation")),
        ground_truth=None if gt is None else arr(rows("/world/ground_truth/pose", "Transform3D:translation")),
    )


def _per_frame(ent: dict, frames: np.ndarray, arr) -> list[np.ndarray]:
    """One array per frame of ``frames`` from an entity's points (empty where it was cleared or not logged)."""
    by_frame = {f: arr(v) for f, v in ent.get("Points3D:positions", [])}
    return [by_frame.get(int(f), np.zeros((0, 3))) for f in frames]


__all__ = [
    "RerunLog",
    "RerunError",
    "Recording",
    "read_recording",
    "covariance_ellipsoids",
    "map_ellipsoids",
    "map_samples",
]
