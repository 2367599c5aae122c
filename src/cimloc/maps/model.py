"""The base of the HMGM and the GMM: one implementation of the mixture-map contract.

:class:`MixtureModel` is the abstract base that implements
:class:`~cimloc.maps.contract.MixtureMap` once (fitting by :func:`~cimloc.maps.em.run_em`,
scoring, files) over the hooks each mixture defines (its abstract methods).

Map frame.  A map fitted in a scene's own frame (``cimloc map``) carries
``T_map_world_``, the rigid transform from the dataset's world frame to the frame its
points are in, and ``gravity_world_``, gravity in the world frame (``None`` when unknown);
:meth:`MixtureModel.set_frame` sets them and the file's metadata holds them
(``map_frame``); a map without them is in the world frame (identity).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from cimloc.errors import FormatError
from cimloc.fileio import load_npz, save_npz
from cimloc.maps.checks import check_points, check_weights
from cimloc.maps.culling import ComponentGrid, cull_threshold
from cimloc.maps.em import model_score, run_em
from cimloc.maps.errors import MapError
from cimloc.maps.frame import check_direction, check_rigid, frame_meta, read_frame_meta
from cimloc.maps.init import kmeans_pp_means
from cimloc.maps.kernels import threads_for

__all__ = ["MixtureModel"]


class MixtureModel(ABC):
    """Base of :class:`~cimloc.maps.hmgm.HMGM` and :class:`~cimloc.maps.gmm.GMM` (scikit-learn style).

    Implements :class:`~cimloc.maps.contract.MixtureMap`.  Subclasses set ``_kind`` and ``_version`` (the file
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
        result = run_em(
            lambda: self._pass(X, w),
            lambda stats: self._m_step(stats, mean_w, X, w),
            lambda bad, loglik: self._reseed(bad, X, loglik, rng),
            w,
            self.max_iter,
            self.tol,
            desc or f"EM {type(self).__name__}",
        )
        self.initial_score_, self.trace_ = result.initial_score, result.trace
        self.converged_, self.n_iter_, self.n_reseeded_ = result.converged, result.n_iter, result.n_reseeded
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
