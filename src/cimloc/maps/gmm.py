"""The conventional Gaussian mixture map (the paper's baseline), full or diagonal covariance, by EM.

Same estimator API as :class:`~cimloc.maps.hmgm.HMGM` and scikit-learn's
``GaussianMixture`` (whose updates it reproduces: ``reg_covar`` is added to the diagonal
of every covariance after each M-step), plus sample weights (a point of weight ``k``
counts ``k`` times; scikit-learn issue 15647), grid culling of the E-step
(:mod:`cimloc.maps.culling`) and compiled, threaded passes (:mod:`cimloc.maps.kernels`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cimloc.maps import kernels
from cimloc.maps.errors import MapError
from cimloc.maps.model import MixtureModel

__all__ = ["GMM", "parameters_from_means"]

_LOG_2PI = np.log(2.0 * np.pi)
_TINY = 1e-300


def _covariances_from_stats(
    stats: np.ndarray, n_j: np.ndarray, reg_covar: float, covariance_type: str
) -> tuple[np.ndarray, np.ndarray]:
    """Mean shift ``delta`` (M, 3) and covariances from moments about the old means."""
    nn = np.maximum(n_j, _TINY)[:, None]
    delta = stats[:, 1:4] / nn
    S = np.empty((stats.shape[0], 3, 3))
    S[:, 0, 0], S[:, 1, 1], S[:, 2, 2] = stats[:, 4], stats[:, 5], stats[:, 6]
    S[:, 0, 1] = S[:, 1, 0] = stats[:, 7]
    S[:, 0, 2] = S[:, 2, 0] = stats[:, 8]
    S[:, 1, 2] = S[:, 2, 1] = stats[:, 9]
    S = S / nn[..., None] - delta[:, :, None] * delta[:, None, :]
    if covariance_type == "diag":
        return delta, np.diagonal(S, axis1=1, axis2=2) + reg_covar
    return delta, S + reg_covar * np.eye(3)


def parameters_from_means(
    points: np.ndarray,
    means: np.ndarray,
    sample_weight: np.ndarray,
    reg_covar: float = 1e-6,
    covariance_type: str = "full",
):
    """Initial GMM parameters from initial means: hard assignment to the nearest mean.

    Weights are the (weighted) shares of the clusters, covariances their (weighted)
    scatter plus ``reg_covar``; a cluster with fewer than two points of weight gets the
    weighted mean covariance of the others.

    Returns
    -------
    weights (M,), means (M, 3), covariances (M, 3, 3) or (M, 3)
    """
    X = np.ascontiguousarray(points, dtype=np.float64)
    means = np.ascontiguousarray(means, dtype=np.float64)
    m = means.shape[0]
    labels = kernels.nearest_labels(X, means)
    w = sample_weight
    n_j = np.bincount(labels, weights=w, minlength=m)
    d = X - means[labels]
    stats = np.zeros((m, kernels.N_STATS))
    stats[:, 0] = n_j
    cols = [
        d[:, 0],
        d[:, 1],
        d[:, 2],
        d[:, 0] ** 2,
        d[:, 1] ** 2,
        d[:, 2] ** 2,
        d[:, 0] * d[:, 1],
        d[:, 0] * d[:, 2],
        d[:, 1] * d[:, 2],
    ]
    for k, col in enumerate(cols, start=1):
        stats[:, k] = np.bincount(labels, weights=w * col, minlength=m)
    delta, cov = _covariances_from_stats(stats, n_j, reg_covar, covariance_type)
    mean_w = w.sum() / X.shape[0]
    small = n_j < 2.0 * mean_w
    if small.any():
        if (~small).any():
            fill = np.tensordot(n_j[~small], cov[~small], axes=1) / n_j[~small].sum()
        else:
            c = np.cov(X.T, aweights=w) / m ** (2.0 / 3.0)
            fill = (np.diag(c) if covariance_type == "diag" else c) + reg_covar * (
                1.0 if covariance_type == "diag" else np.eye(3)
            )
        cov[small] = fill
    weights = np.maximum(n_j, 1e-3 * mean_w)
    return weights / weights.sum(), means.copy(), cov


class GMM(MixtureModel):
    """Gaussian mixture map learned by EM (full or diagonal covariance).

    Parameters
    ----------
    n_components : int
    covariance_type : "full" or "diag"
    max_iter, tol, init, random_state, cull_tol
        As for :class:`~cimloc.maps.hmgm.HMGM`.
    reg_covar : float
        Added to the diagonal of every covariance (m^2), as in scikit-learn.

    Attributes
    ----------
    means_ (M, 3) m;  weights_ (M,);  covariances_ (M, 3, 3) or (M, 3) m^2;
    precisions_cholesky_ (M, 3, 3) upper triangular, ``precision = U U^T`` (1/m);
    bounds_, converged_, n_iter_, trace_, initial_score_, n_reseeded_, fit_time_s_.
    """

    _kind = "cimloc.maps.GMM"
    _version = 2  # 2: the map frame (map_frame metadata)
    # Cells of a quarter box list about half as many components per point as cells of a
    # whole one (the boxes bound the ellipsoids per axis, wide along a surface).
    _cell_fraction = 0.25

    def __init__(
        self,
        n_components: int = 256,
        covariance_type: str = "full",
        max_iter: int = 100,
        tol: float = 1e-5,
        reg_covar: float = 1e-6,
        init: Any = "k-means++",
        random_state=None,
        cull_tol: float = 1e-15,
    ):
        super().__init__(n_components, max_iter, tol, init, random_state, cull_tol)
        if covariance_type not in ("full", "diag"):
            raise MapError(
                f"covariance_type must be 'full' or 'diag', got {covariance_type!r}", field="covariance_type"
            )
        if not (np.isfinite(reg_covar) and reg_covar >= 0):
            raise MapError(f"reg_covar must be >= 0, got {reg_covar!r}", field="reg_covar")
        self.covariance_type = covariance_type
        self.reg_covar = float(reg_covar)

    # ------------------------------------------------------------- parameters
    def _full_covariances(self) -> np.ndarray:
        if self.covariance_type == "diag":
            return self.covariances_[:, :, None] * np.eye(3)[None]
        return self.covariances_

    def _set_covariances(self, cov: np.ndarray) -> None:
        self.covariances_ = np.ascontiguousarray(cov, dtype=np.float64)
        full = self._full_covariances()
        try:
            L = np.linalg.cholesky(full)
        except np.linalg.LinAlgError:
            raise MapError("a covariance is not positive definite; increase reg_covar", field="covariances_") from None
        self.precisions_cholesky_ = np.ascontiguousarray(np.swapaxes(np.linalg.inv(L), 1, 2))
        self._update_logc()

    def _update_logc(self) -> None:
        log_det_u = np.log(np.diagonal(self.precisions_cholesky_, axis1=1, axis2=2)).sum(axis=1)
        self._logc = np.log(np.maximum(self.weights_, _TINY)) + log_det_u - 1.5 * _LOG_2PI

    def _init_from_means(self, X, w, means) -> None:
        weights, means, cov = parameters_from_means(X, means, w, self.reg_covar, self.covariance_type)
        self.weights_ = weights
        self.means_ = np.ascontiguousarray(means)
        self._set_covariances(cov)

    def _radii(self, tau: float) -> np.ndarray:
        if tau <= 0:
            return np.full((self.n_components, 3), np.inf)
        G = np.maximum(self._logc - np.log(tau), 0.0)
        var = np.diagonal(self._full_covariances(), axis1=1, axis2=2)
        return np.sqrt(2.0 * G[:, None] * var)

    # ------------------------------------------------------------------ EM
    def _em_pass(self, X, w, grid):
        return kernels.gmm_em_pass(
            X, w, self.means_, self.precisions_cholesky_, self._logc, *grid.arrays, kernels.n_chunks_for(X.shape[0])
        )

    def _m_step(self, stats: np.ndarray, mean_w: float, X: np.ndarray, w: np.ndarray) -> np.ndarray:
        n_j = stats[:, 0]
        bad = np.flatnonzero(n_j < 2.0 * mean_w)
        delta, cov = _covariances_from_stats(stats, n_j, self.reg_covar, self.covariance_type)
        good = np.ones(self.n_components, bool)
        good[bad] = False
        self.means_[good] += delta[good]
        if bad.size:
            cov[bad] = np.tensordot(n_j[good], cov[good], axes=1) / n_j[good].sum()
        self.weights_ = np.where(good, n_j, 0.0) / n_j[good].sum()
        self._set_covariances(cov)
        return bad

    def _reseed(self, bad, X, loglik, rng) -> None:
        self._reseed_means(bad, X, loglik, rng)
        self._update_logc()

    # ------------------------------------------------------------- scoring
    def _score_kernel(self, X, grid):
        return kernels.gmm_score_samples(X, self.means_, self.precisions_cholesky_, self._logc, *grid.arrays)

    def _llsum_kernel(self, P, grid):
        return kernels.gmm_log_likelihood_sum(P, self.means_, self.precisions_cholesky_, self._logc, *grid.arrays)

    # --------------------------------------------------------------- files
    def _arrays(self):
        return (
            {"means": self.means_, "weights": self.weights_, "covariances": self.covariances_},
            {"covariance_type": self.covariance_type, "reg_covar": self.reg_covar},
        )

    @classmethod
    def _from_arrays(cls, data, meta):
        if "covariances" not in data:
            raise KeyError("covariances")
        model = cls(
            int(meta["n_components"]),
            meta["covariance_type"],
            max_iter=int(meta["max_iter"]),
            tol=float(meta["tol"]),
            reg_covar=float(meta["reg_covar"]),
            random_state=meta.get("random_state"),
            cull_tol=float(meta["cull_tol"]),
        )
        m = model.n_components
        want = (m, 3, 3) if model.covariance_type == "full" else (m, 3)
        if data["covariances"].shape != want:
            raise ValueError(f"covariances have shape {data['covariances'].shape}, expected {want}")
        return model

    def _after_load(self, data, path) -> None:
        self._set_covariances(data["covariances"])
        self._grid = None
