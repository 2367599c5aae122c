"""What the HMGM and the GMM share: their contract, input checks, the EM driver, the model score (eq. 13).

Contract.  :class:`MixtureMap` (a :class:`typing.Protocol`) is what the layers above read
from a fitted map; :class:`DensityMap`, its part a likelihood needs.  :class:`MixtureModel`
is the abstract base that implements the contract once (fitting, scoring, files) over
the hooks each mixture defines (its abstract methods); ``tests/test_maps_contract.py``
holds the tests every mixture model passes.

The EM driver does one compiled pass over the points per iteration (:mod:`cimloc.maps.kernels`):
the pass at the current parameters gives both the model score of those parameters and
the sufficient statistics of the next M-step.  So ``trace_[t]`` is the model score after
the M-step of iteration ``t + 1`` and the final parameters score exactly ``trace_[-1]``.

Convergence: EM stops when the model score changes by at most
``tol * max(1, |score|)`` between two iterations (relative change, with a floor of 1
because the model score, a mean log-density in log(1/m^3), can be close to zero).
Empty or collapsed components are re-seeded at points the model explains worst;
an iteration that re-seeds never counts as converged.

Map frame.  A map fitted in a scene's own frame (``cimloc map``) carries
``T_map_world_``, the rigid transform from the dataset's world frame to the frame its
points are in, and ``gravity_world_``, gravity in the world frame (``None`` when unknown);
:meth:`MixtureModel.set_frame` sets them and the file's metadata holds them
(``map_frame``); a map without them is in the world frame (identity).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from cimloc.errors import FormatError
from cimloc.fileio import load_npz, save_npz
from cimloc.maps.culling import ComponentGrid, cull_threshold
from cimloc.maps.errors import MapError
from cimloc.maps.frame import check_direction, check_rigid, frame_meta, read_frame_meta
from cimloc.maps.init import kmeans_pp_means
from cimloc.maps.kernels import threads_for
from cimloc.progress import progress

__all__ = ["check_points", "check_weights", "model_score", "DensityMap", "MixtureMap", "MixtureModel"]


@runtime_checkable
class DensityMap(Protocol):
    """What a likelihood reads from a fitted map: its log-density at points, per point and per particle."""

    means_: np.ndarray

    def score_samples(self, points) -> np.ndarray:
        """Per-point log-density ``(P,)`` (log(1/m^3)) of points ``(P, 3)``."""
        ...

    def log_likelihood_sum(self, points) -> np.ndarray:
        """Eq. 12 per particle: the summed log-densities ``(K,)`` of points ``(K, N, 3)``."""
        ...


@runtime_checkable
class MixtureMap(DensityMap, Protocol):
    """A fitted 3D mixture map (HMGM, GMM): parameters, fitting, scoring and files."""

    n_components: int
    weights_: np.ndarray
    bounds_: np.ndarray

    def fit(self, points, sample_weight=None, *, desc: str | None = None) -> MixtureMap:
        """Learn the mixture from points ``(P, 3)`` (m); returns the map."""
        ...

    def model_score(self, points, sample_weight=None) -> float:
        """Model score of eq. 13: the (weighted) mean log-density of ``points``."""
        ...

    def save(self, path: str | Path) -> None:
        """Write the fitted map (no pickle)."""
        ...

    @classmethod
    def load(cls, path: str | Path) -> MixtureMap:
        """Read a map written by :meth:`save`."""
        ...


def check_points(points, *, field: str = "points", min_points: int = 1) -> np.ndarray:
    """Return ``points`` as a C-contiguous (P, 3) float64 array or raise :class:`MapError`.

    Rejects non-(P, 3) shapes, NaN/inf values and fewer than ``min_points`` points, with a
    message carrying the shape, the first bad row or the counts.
    """
    try:
        X = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MapError(f"expected a (P, 3) array of floats ({exc})", field=field) from None
    if X.ndim != 2 or X.shape[1] != 3:
        raise MapError(f"expected a (P, 3) array of 3D points, got shape {X.shape}", field=field)
    if X.shape[0] < min_points:
        raise MapError(f"expected at least {min_points} points, got {X.shape[0]}", field=field)
    bad = ~np.isfinite(X).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise MapError(f"{int(bad.sum())} points are not finite (first: row {i} = {X[i].tolist()})", field=field)
    return np.ascontiguousarray(X)


def check_weights(sample_weight, n: int) -> np.ndarray:
    """Return sample weights as (n,) float64 (ones when None) or raise :class:`MapError`."""
    if sample_weight is None:
        return np.ones(n)
    w = np.asarray(sample_weight, dtype=np.float64)
    if w.shape != (n,):
        raise MapError(f"expected {n} weights, got shape {w.shape}", field="sample_weight")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise MapError("weights must be finite and >= 0", field="sample_weight")
    if not w.sum() > 0:
        raise MapError("weights sum to zero", field="sample_weight")
    return np.ascontiguousarray(w)


def model_score(log_density: np.ndarray, sample_weight: np.ndarray | None = None) -> float:
    """Model score of eq. 13 from per-point log-densities (log(1/m^3)): their (weighted) mean.

    The paper writes ``MS = -(1/N) sum_i ln sum_j lambda_j I_INV(d_i)`` but says that a
    higher model score is a better fit and plots it rising with EM iterations (Fig. 4b);
    we follow the text and the figure: ``MS = (1/N) sum_i ln p(d_i)``, the mean
    log-likelihood per point (scikit-learn's ``score``), higher is better.  With a proper
    density ``p`` it is comparable between HMGM and GMM.
    """
    if sample_weight is None:
        return float(np.mean(log_density))
    return float(np.dot(sample_weight, log_density) / sample_weight.sum())


class MixtureModel(ABC):
    """Base of :class:`~cimloc.maps.hmgm.HMGM` and :class:`~cimloc.maps.gmm.GMM` (scikit-learn style).

    Implements :class:`MixtureMap`.  Subclasses set ``_kind`` and ``_version`` (the file
    format) and define the abstract hooks below.
    """

    _kind = ""
    _version = 1
    #: Culling-grid cell side as a fraction of the median component box (:func:`~cimloc.maps.culling.build_grid`).
    _cell_fraction = 1.0

    def __init__(
        self,
        n_components: int,
        max_iter: int,
        tol: float,
        init: Any,
        random_state: int | np.random.Generator | None,
        cull_tol: float,
    ):
        if not isinstance(n_components, (int, np.integer)) or n_components < 1:
            raise MapError(f"n_components must be a positive integer, got {n_components!r}", field="n_components")
        if not isinstance(max_iter, (int, np.integer)) or max_iter < 0:
            raise MapError(f"max_iter must be a non-negative integer, got {max_iter!r}", field="max_iter")
        if not (np.isfinite(tol) and tol >= 0):
            raise MapError(f"tol must be >= 0, got {tol!r}", field="tol")
        if not (np.isfinite(cull_tol) and cull_tol >= 0):
            raise MapError(f"cull_tol must be >= 0, got {cull_tol!r}", field="cull_tol")
        self.n_components = int(n_components)
        self.max_iter = int(max_iter)
        self.tol = float(tol)
        self.init = init
        self.random_state = random_state
        self.cull_tol = float(cull_tol)
        self._grid: ComponentGrid | None = None
        self.T_map_world_ = np.eye(4)
        self.gravity_world_: np.ndarray | None = None
        self.frame_note_ = ""

    # ---------------------------------------------------------------- the map frame
    def set_frame(self, T_map_world, gravity_world=None, note: str = "") -> MixtureModel:
        """Record the frame the map's points are in: world-to-map ``T_map_world (4, 4)``, world gravity, a note."""
        self.T_map_world_ = check_rigid(T_map_world, "T_map_world")
        self.gravity_world_ = None if gravity_world is None else check_direction(gravity_world, "gravity_world")
        self.frame_note_ = str(note)
        return self

    # ---------------------------------------------------------------- the hooks of a mixture
    @abstractmethod
    def _init_from_means(self, X: np.ndarray, w: np.ndarray, means: np.ndarray) -> None:
        """Set the initial parameters from the initial means ``(M, 3)``."""

    @abstractmethod
    def _radii(self, tau: float) -> np.ndarray:
        """Per-component culling radii ``(M, 3)`` at the culling threshold ``tau``."""

    @abstractmethod
    def _em_pass(self, X: np.ndarray, w: np.ndarray, grid: ComponentGrid) -> tuple[np.ndarray, np.ndarray]:
        """One compiled pass: per-point log-densities ``(P,)`` and the M-step's statistics."""

    @abstractmethod
    def _m_step(self, stats: np.ndarray, mean_w: float, X: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Update the parameters from the statistics; returns the components to re-seed."""

    @abstractmethod
    def _reseed(self, bad: np.ndarray, X: np.ndarray, loglik: np.ndarray, rng: np.random.Generator) -> None:
        """Re-seed components ``bad`` (empty or collapsed)."""

    @abstractmethod
    def _score_kernel(self, X: np.ndarray, grid: ComponentGrid) -> np.ndarray:
        """Per-point log-densities ``(P,)`` of points ``(P, 3)``."""

    @abstractmethod
    def _llsum_kernel(self, P: np.ndarray, grid: ComponentGrid) -> np.ndarray:
        """Summed log-densities ``(K,)`` of points ``(K, N, 3)``."""

    @abstractmethod
    def _arrays(self) -> tuple[dict, dict]:
        """The arrays and metadata to save (beyond bounds and trace)."""

    @classmethod
    @abstractmethod
    def _from_arrays(cls, data: dict, meta: dict) -> MixtureModel:
        """A model with the saved hyper-parameters and mixture-specific arrays."""

    # ---------------------------------------------------------------- fitting
    def _initial_means(self, X: np.ndarray, w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if isinstance(self.init, str):
            if self.init != "k-means++":
                raise MapError(f"init must be 'k-means++' or an (M, 3) array of means, got {self.init!r}", field="init")
            return kmeans_pp_means(X, self.n_components, rng, w)
        means = np.array(self.init, dtype=np.float64)
        if means.shape != (self.n_components, 3) or not np.all(np.isfinite(means)):
            raise MapError(
                f"initial means must be a finite ({self.n_components}, 3) array, got shape {means.shape}", field="init"
            )
        return means

    def fit(self, points, sample_weight=None, *, desc: str | None = None) -> MixtureModel:
        """Learn the mixture from ``points`` (P, 3) in metres by EM; returns ``self``.

        Parameters
        ----------
        points : (P, 3) array, metres, ``P >= n_components``.
        sample_weight : (P,) array or None
            Non-negative weights; a weight of ``k`` counts a point ``k`` times.
        desc : str or None
            Label of the progress bar.

        Raises
        ------
        MapError
            Empty input, NaN/inf, fewer points than components, non-3D input, bad weights.
        """
        X = check_points(points, min_points=1)
        if X.shape[0] < self.n_components:
            raise MapError(f"{X.shape[0]} points are fewer than the {self.n_components} components", field="points")
        w = check_weights(sample_weight, X.shape[0])
        rng = np.random.default_rng(self.random_state)
        t0 = time.perf_counter()
        self.bounds_ = np.stack([X.min(axis=0), X.max(axis=0)])
        self._tau = cull_threshold(self.cull_tol, self.bounds_)
        with threads_for(X.shape[0] * self.n_components):
            self._init_from_means(X, w, self._initial_means(X, w, rng))
        mean_w = w.sum() / X.shape[0]
        loglik, stats = self._pass(X, w)
        score = model_score(loglik, w)
        self.initial_score_ = score
        trace, self.converged_, self.n_iter_, self.n_reseeded_ = [], False, 0, 0
        bar = progress(range(self.max_iter), desc=desc or f"EM {type(self).__name__}")
        for it in bar:
            bad = self._m_step(stats, mean_w, X, w)
            if bad.size:
                self._reseed(bad, X, loglik, rng)
                self.n_reseeded_ += int(bad.size)
            loglik, stats = self._pass(X, w)
            new = model_score(loglik, w)
            trace.append(new)
            self.n_iter_ = it + 1
            bar.set_postfix(score=f"{new:.4f}")
            if bad.size == 0 and abs(new - score) <= self.tol * max(1.0, abs(score)):
                self.converged_ = True
                score = new
                break
            score = new
        self.trace_ = np.asarray(trace, dtype=np.float64)
        self.fit_time_s_ = time.perf_counter() - t0
        return self

    def _pass(self, X, w):
        with threads_for(X.shape[0] * self.n_components):
            return self._em_pass(X, w, self._current_grid())

    def _build_grid(self) -> ComponentGrid:
        from cimloc.maps.culling import build_grid

        return build_grid(self.means_, self._radii(self._tau), self._tau, self._cell_fraction)

    def _reseed_means(self, bad: np.ndarray, X: np.ndarray, loglik: np.ndarray, rng: np.random.Generator) -> None:
        """Move the means of components ``bad`` onto distinct points drawn among the worst explained."""
        n_pool = min(X.shape[0], max(10 * bad.size, X.shape[0] // 100))
        pool = np.argpartition(loglik, n_pool - 1)[:n_pool]
        pick = rng.choice(pool, size=bad.size, replace=bad.size > pool.size)
        self.means_[bad] = X[pick]
        self.weights_[bad] = 1.0 / self.n_components
        self.weights_ /= self.weights_.sum()

    # ---------------------------------------------------------------- scoring
    def _check_fitted(self):
        if not hasattr(self, "means_"):
            raise MapError(f"this {type(self).__name__} is not fitted yet; call fit() or load()", field="means_")

    def _param_key(self):
        shape = [getattr(self, n) for n in ("precisions_cholesky_", "_sig", "_alp") if hasattr(self, n)]
        return (self._tau,) + tuple(hash(a.tobytes()) for a in [self.means_, self._logc, *shape])

    def _current_grid(self) -> ComponentGrid:
        """The culling grid of the current parameters (rebuilt when means, weights or tau changed)."""
        key = self._param_key()
        if self._grid is None or getattr(self, "_grid_key", None) != key:
            self._grid = self._build_grid()
            self._grid_key = key
        return self._grid

    def score_samples(self, points) -> np.ndarray:
        """Per-point log-density ``log sum_j lambda_j f_j(x_i)`` (the summand of eq. 12), (P,).

        A proper log-density in log(1/m^3), with the culling error of
        :mod:`cimloc.maps.culling` (``0 <= log p - result <= log1p(1e-8)``).
        """
        self._check_fitted()
        X = check_points(points, min_points=0)
        if X.shape[0] == 0:
            return np.zeros(0)
        with threads_for(X.shape[0] * self.n_components):
            return self._score_kernel(X, self._current_grid())

    def log_likelihood_sum(self, points) -> np.ndarray:
        """eq. 12 per particle: the sum over ``N`` points of :meth:`score_samples`, batched.

        Parameters
        ----------
        points : (K, N, 3) array, metres (K particles, N projected depth pixels each).

        Returns
        -------
        (K,) float64 log-likelihoods; compiled, parallel over particles, same culling.
        """
        self._check_fitted()
        P = np.asarray(points, dtype=np.float64)
        if P.ndim != 3 or P.shape[2] != 3:
            raise MapError(f"expected a (K, N, 3) array, got shape {P.shape}", field="points")
        if not np.all(np.isfinite(P)):
            raise MapError("points contain NaN or inf", field="points")
        with threads_for(P.shape[0] * P.shape[1] * self.n_components):
            return self._llsum_kernel(np.ascontiguousarray(P), self._current_grid())

    def model_score(self, points, sample_weight=None) -> float:
        """Model score (eq. 13, see :func:`model_score`): mean log-density of ``points``."""
        X = check_points(points)
        return model_score(
            self.score_samples(X), None if sample_weight is None else check_weights(sample_weight, X.shape[0])
        )

    def score(self, points, sample_weight=None) -> float:
        """Mean log-likelihood per point (scikit-learn's ``score``); equal to :meth:`model_score`."""
        return self.model_score(points, sample_weight)

    # ---------------------------------------------------------------- files
    def save(self, path) -> None:
        """Write the fitted model to ``path`` (``.npz`` + JSON metadata, format version, no pickle)."""
        self._check_fitted()
        arrays, meta = self._arrays()
        arrays.update(bounds=self.bounds_, trace=getattr(self, "trace_", np.zeros(0)))
        meta.update(
            n_components=self.n_components,
            max_iter=self.max_iter,
            tol=self.tol,
            cull_tol=self.cull_tol,
            converged=bool(getattr(self, "converged_", False)),
            n_iter=int(getattr(self, "n_iter_", 0)),
            random_state=self.random_state if isinstance(self.random_state, (int, type(None))) else None,
            map_frame=frame_meta(self.T_map_world_, self.gravity_world_, self.frame_note_),
        )
        save_npz(path, arrays, kind=self._kind, version=self._version, meta=meta)

    @classmethod
    def load(cls, path) -> MixtureModel:
        """Read a model written by :meth:`save`; :class:`~cimloc.errors.FormatError` if corrupt or mismatched."""
        data, meta = load_npz(
            path, kind=cls._kind, version=cls._version, required=("means", "weights", "bounds", "trace")
        )
        try:
            m = int(meta["n_components"])
            model = cls._from_arrays(data, meta)
        except (KeyError, TypeError, ValueError) as exc:
            raise FormatError(f"metadata incomplete or invalid ({exc})", path=path, field="meta") from None
        for name, arr in data.items():
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                raise FormatError("array holds NaN or inf", path=path, field=name)
        if data["means"].shape != (m, 3) or data["weights"].shape != (m,) or data["bounds"].shape != (2, 3):
            raise FormatError(
                f"array shapes {data['means'].shape}, {data['weights'].shape}, "
                f"{data['bounds'].shape} do not match {m} components",
                path=path,
                field="means",
            )
        if np.any(data["weights"] < 0) or abs(data["weights"].sum() - 1.0) > 1e-6:
            raise FormatError(
                f"weights must be >= 0 and sum to 1 (sum {data['weights'].sum()})", path=path, field="weights"
            )
        model.means_ = np.ascontiguousarray(data["means"], dtype=np.float64)
        model.weights_ = np.ascontiguousarray(data["weights"], dtype=np.float64)
        model.bounds_ = data["bounds"].astype(np.float64)
        model.trace_ = data["trace"].astype(np.float64)
        model.converged_ = bool(meta.get("converged", False))
        model.n_iter_ = int(meta.get("n_iter", 0))
        model._tau = cull_threshold(model.cull_tol, model.bounds_)
        try:
            model.set_frame(*read_frame_meta(meta))
        except MapError as exc:
            raise FormatError(str(exc), path=path) from None
        try:
            model._after_load(data, path)
        except MapError as exc:
            raise FormatError(str(exc), path=path) from None
        return model

    @abstractmethod
    def _after_load(self, data: dict, path) -> None:
        """Rebuild derived arrays after loading."""
