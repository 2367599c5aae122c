"""The harmonic mean of Gaussian-like mixture (HMGM) of the paper, learned by EM (Sec. III-B).

Component density (eq. 11 normalized to a proper density on R^3):

    f_j(x) = exp(log_hmg(x, mu_j, sigma_j, alpha_j)) / Z_j,   Z_j from :mod:`cimloc.maps.normalizer`

and the map density ``p(x) = sum_j lambda_j f_j(x)`` whose log summed over points is
eq. 12.  Widths are either tied (``sigma``, ``alpha`` scalars or per-axis (3,) arrays,
shared by all components: the paper's implementation, where the inverter sets them) or
per component ((M, 3) arrays: "full programmability"), each component then with its
own ``Z_j``.  Because ``Z_j`` is exact, the responsibilities ``r_ij ∝ lambda_j f_j(x_i)``
are exact and EM is proper EM in both cases.

The M-step (weights in closed form, means by Newton):

- ``lambda_j = sum_i w_i r_ij / sum_i w_i``;
- ``mu_j`` maximizes ``Q_j(mu) = sum_i w_i r_ij log f_j(x_i; mu)``, which is concave in ``mu``
  (``g`` of eq. 10 is convex and a log-sum-exp of convex functions is convex), by one
  damped Newton step per EM iteration from the current mean (the EM-gradient algorithm,
  Lange 1995), with the step clipped to twice the component's e^-2 half-width per axis
  (a trust region for points in the linear tails, where the curvature vanishes) and the
  mean kept inside the bounding box of the points, followed by a line search over the
  (point, component) pairs with responsibility ``>= 1e-8`` kept by the E-step
  (:func:`~cimloc.maps.kernels.hmgm_q_pairs`): ``Q_j`` at the full step is compared with
  ``Q_j`` at the current mean (summed by the E-step over the same pairs), and only where
  the full step lowers it are the fractions 1/2, 1/4, 1/8 of the step evaluated and the
  best of them and of the current mean kept.  So no ``Q_j`` decreases (up to the pairs
  below 1e-8 and float rounding), this is a generalized EM and the model score does not
  decrease (except at re-seeding).  The E-step with these statistics is
  :func:`cimloc.maps.hmgm_em.hmgm_em_pass`, on the points sorted by their culling cell.

Width modes (``width_mode``): ``"metres"`` (the paper's mode: widths chosen in metres)
and ``"device"`` (physically consistent: widths from a device card's ``sigma_V``,
``alpha_V`` divided by the DAC scale in V/m, see :meth:`HMGM.from_device_card`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cimloc.maps import hmgm_em, hmgm_likelihood, kernels
from cimloc.maps.checks import check_widths
from cimloc.maps.errors import MapError
from cimloc.maps.hmg import gaussian_like_exponent, log_hmg, widths_from_device
from cimloc.maps.model import MixtureModel
from cimloc.maps.normalizer import hmg_inverse_exponent, log_hmg_normalizer
from cimloc.maps.tail_culling import TailGrid, build_tail_grid, tail_off

__all__ = ["HMGM"]

_TINY = 1e-300
_BACKOFF = np.array([0.5, 0.25, 0.125])  # fractions of the Newton step tried when the full step fails


class HMGM(MixtureModel):
    """Harmonic mean of Gaussian-like mixture (eq. 11-12) with means and weights learned by EM.

    Parameters
    ----------
    n_components : int
        Number of components ``M``.
    sigma, alpha : float, (3,) or (M, 3) array, metres
        Widths of eq. 10 per axis; (M, 3) gives every component its own widths.
    max_iter : int
        Maximum EM iterations.
    tol : float
        Convergence on the relative change of the model score (see :mod:`cimloc.maps.em`).
    init : "k-means++" or (M, 3) array
        Initial means (seeded k-means++ D^2 sampling, or given).
    random_state : int, Generator or None
        Seed of the initialization and of re-seeding.
    cull_tol : float
        E-step culling tolerance, dimensionless (see :mod:`cimloc.maps.culling`); 0 = exhaustive.
        It sets how far the component boxes reach (the error bound is relative, 1e-8,
        whatever its value); 1e-22 suits the linear tails of eq. 10 (GMM: 1e-15).
    likelihood_rtol : float
        Tolerance of the likelihood paths (:meth:`score_samples`, :meth:`log_likelihood_sum`),
        in ``[0, 0.01]``: 0 (default) is the exact sum; ``rtol > 0`` drops the terms whose
        share is provably below it (:func:`~cimloc.maps.kernels.skip_for_rtol`), so each
        density is at most ``rtol`` relative below the exact one's (``log p`` at most
        ``-log(1 - rtol)`` below) and never above it.
    fit_rtol : float
        The same tolerance for the E-step of :meth:`fit` (default 0, the exact E-step): each
        point's density and so the model score at most ``rtol`` relative low, every
        responsibility within ``rtol / (1 - rtol)`` of the exact one.

    Attributes
    ----------
    means_ : (M, 3) metres;  weights_ : (M,);  sigma_, alpha_ : (3,) or (M, 3) metres;
    log_norm_ : (M,) log Z_j (log m^3);  bounds_ : (2, 3) bounding box of the training points;
    width_mode : "metres" or "device";  device_ : dict with ``sigma_V``, ``alpha_V``,
    ``scale_V_per_m`` in device mode, else None;  converged_, n_iter_, trace_ (model score
    after each iteration), initial_score_, n_reseeded_, fit_time_s_;  n_backoffs_: how many
    (component, iteration) Newton steps the next E-step found lowering ``Q_j`` and backed off.
    """

    _kind = "cimloc.maps.HMGM"
    _version = 2  # 2: the map frame (map_frame metadata)
    # The linear tails of eq. 10 make the culling boxes wide (tens of widths): cells of a
    # quarter box list about a third as many components per point as cells of a whole one.
    _cell_fraction = 0.25

    def __init__(
        self,
        n_components: int = 256,
        sigma=0.01,
        alpha=0.05,
        max_iter: int = 100,
        tol: float = 1e-5,
        init: Any = "k-means++",
        random_state=None,
        cull_tol: float = 1e-22,
        likelihood_rtol: float = 0.0,
        fit_rtol: float = 0.0,
    ):
        super().__init__(n_components, max_iter, tol, init, random_state, cull_tol)
        self.likelihood_rtol = likelihood_rtol
        self._fit_skip = kernels.skip_for_rtol(fit_rtol, self.n_components, "fit_rtol")
        self.fit_rtol = float(fit_rtol)
        self.sigma = check_widths(sigma, "sigma", self.n_components, True)
        self.alpha = check_widths(alpha, "alpha", self.n_components, False)
        self.width_mode = "metres"
        self.device_: dict | None = None
        self._set_widths(self.sigma, self.alpha)

    @classmethod
    def from_device_card(cls, card, scale_V_per_m, n_components: int = 256, **kwargs) -> HMGM:
        """HMGM whose widths come from a device card and the DAC scale (``width_mode="device"``).

        Parameters
        ----------
        card : object with ``sigma_V`` and ``alpha_V`` (V), e.g. ``cimloc.device.card.DeviceCard``.
        scale_V_per_m : (3,) array
            DAC scale ``s`` per axis (V/m); widths become ``sigma_V / s``, ``alpha_V / s``
            (:func:`~cimloc.maps.hmg.widths_from_device`).
        """
        for attr in ("sigma_V", "alpha_V"):
            if not hasattr(card, attr):
                raise MapError(f"device card {type(card).__name__} has no attribute {attr!r}", field=attr)
        sigma_m, alpha_m = widths_from_device(card.sigma_V, card.alpha_V, scale_V_per_m)
        model = cls(n_components, sigma_m, alpha_m, **kwargs)
        model.width_mode = "device"
        model.device_ = {
            "sigma_V": float(card.sigma_V),
            "alpha_V": float(card.alpha_V),
            "scale_V_per_m": np.broadcast_to(np.asarray(scale_V_per_m, float), (3,)).tolist(),
        }
        return model

    # ------------------------------------------------------------- parameters
    @property
    def likelihood_rtol(self) -> float:
        """Relative tolerance of the likelihood paths (0: exact); see the class docstring."""
        return self._likelihood_rtol

    @likelihood_rtol.setter
    def likelihood_rtol(self, value) -> None:
        self._skip = kernels.skip_for_rtol(value, self.n_components)
        self._likelihood_rtol = float(value)

    @property
    def tied_widths(self) -> bool:
        """True when all components share ``sigma``, ``alpha`` (the paper's implementation)."""
        return self.sigma_.ndim == 1

    def _set_widths(self, sigma: np.ndarray, alpha: np.ndarray) -> None:
        m = self.n_components
        self.sigma_ = sigma.copy()
        self.alpha_ = alpha.copy()
        self._sig = np.ascontiguousarray(np.broadcast_to(sigma, (m, 3)), dtype=np.float64)
        self._alp = np.ascontiguousarray(np.broadcast_to(alpha, (m, 3)), dtype=np.float64)
        self._inv_sig = 1.0 / self._sig  # 1/m, for the kernels' division-free bounds
        if sigma.ndim == 1 and alpha.ndim == 1:
            self.log_norm_ = np.full(m, log_hmg_normalizer(sigma, alpha))
        else:
            self.log_norm_ = np.asarray(log_hmg_normalizer(self._sig, self._alp))
        # Newton trust region: twice the e^-2 half-width per axis
        self._step_cap = 2.0 * hmg_inverse_exponent(2.0, self._sig, self._alp)

    def _update_logc(self) -> None:
        self._logc = np.log(np.maximum(self.weights_, _TINY)) - self.log_norm_

    def _init_from_means(self, X, w, means) -> None:
        self.n_backoffs_ = 0
        self._proposal = self._sorted = None
        self._pair_bufs = None  # two (pair_j, pair_wr) buffers the E-steps alternate between
        self.means_ = np.ascontiguousarray(means, dtype=np.float64)
        labels = kernels.nearest_labels(X, self.means_)
        counts = np.bincount(labels, weights=w, minlength=self.n_components)
        counts = np.maximum(counts, 1e-3 * w.sum() / X.shape[0])
        self.weights_ = counts / counts.sum()
        self._update_logc()

    def _radii(self, tau: float) -> np.ndarray:
        if tau <= 0:
            return np.full((self.n_components, 3), np.inf)
        G = np.maximum(self._logc - np.log(tau), 0.0)
        return hmg_inverse_exponent(G[:, None], self._sig, self._alp)

    # ------------------------------------------------------------------ EM
    def fit(self, points, sample_weight=None, *, desc: str | None = None) -> HMGM:
        """:meth:`cimloc.maps.model.MixtureModel.fit`; the fit's scratch (sorted points, pairs) freed after it."""
        try:
            return super().fit(points, sample_weight, desc=desc)
        finally:
            self._sorted = self._pair_bufs = self._pair_j = self._pair_wr = self._proposal = None

    def _em_pass(self, X, w, grid):
        """E-step; it also checks the previous M-step's means (see :meth:`_m_step`): a component whose new
        mean lowered ``Q_j`` (over the previous pass's pairs, column 11 of the statistics, against the previous
        pass's column 10) is moved to the best of the back-off fractions of its step and its old mean
        (:meth:`_back_off`), and the E-step redone at the corrected means."""
        prop, self._proposal = self._proposal, None
        self._sorted = hmgm_em.in_cell_order(getattr(self, "_sorted", None), X, w, grid)
        _, order, X, w = self._sorted  # the pass, the pairs and the back-off run on the sorted points
        n, n_chunks, k = X.shape[0], kernels.n_chunks_for(X.shape[0]), kernels.N_PAIRS
        if getattr(self, "_pair_bufs", None) is None or self._pair_bufs[0][0].shape[0] != n:
            self._pair_bufs = [(np.empty((n, k), np.int32), np.empty((n, k))) for _ in range(2)]
        none = (np.zeros((0, k), np.int32), np.zeros((0, k)))
        prev = (prop["pair_j"], prop["pair_wr"]) if prop is not None else none
        cur = self._pair_bufs[1] if prev[0] is self._pair_bufs[0][0] else self._pair_bufs[0]
        widths = (self._sig, self._alp, self._inv_sig, self._logc)
        out = hmgm_em.hmgm_em_pass(X, w, self.means_, *widths, *grid.arrays, n_chunks, *prev, *cur, self._fit_skip)
        if prop is not None:
            back = prop["good"] & (out[1][:, 11] < prop["q0"])
            if back.any():
                self.n_backoffs_ += int(back.sum())
                self.means_ = self._back_off(prop, back, X)
                grid = self._current_grid()
                args = (*grid.arrays, n_chunks, *none, *cur, self._fit_skip)
                out = hmgm_em.hmgm_em_pass(X, w, self.means_, *widths, *args)
        self._pair_j, self._pair_wr = cur
        loglik = np.empty_like(out[0])
        loglik[order] = out[0]
        return loglik, out[1]

    def _m_step(self, stats: np.ndarray, mean_w: float, X: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Weights in closed form; every mean moved by its (clipped) Newton step.

        The step is checked by the next E-step (:meth:`_em_pass`), which has the new
        means' eq. 11 values at hand: ``Q_j`` at the new mean against ``Q_j`` at the old one,
        both over this E-step's kept pairs.  Only components whose ``Q_j`` fell are backed
        off, so no ``Q_j`` decreases.
        """
        n_j = stats[:, 0]
        bad = np.flatnonzero(n_j < 1e-3 * mean_w)
        grad = stats[:, 1:4]
        A = np.empty((self.n_components, 3, 3))  # minus the Hessian, positive semi-definite
        A[:, 0, 0], A[:, 1, 1], A[:, 2, 2] = -stats[:, 4], -stats[:, 5], -stats[:, 6]
        A[:, 0, 1] = A[:, 1, 0] = -stats[:, 7]
        A[:, 0, 2] = A[:, 2, 0] = -stats[:, 8]
        A[:, 1, 2] = A[:, 2, 1] = -stats[:, 9]
        core = 1.0 / (self._sig * (self._alp + self._sig))  # curvature scale of eq. 10, 1/m^2
        floor = 1e-6 * np.maximum(n_j, mean_w)[:, None] * core
        A[:, [0, 1, 2], [0, 1, 2]] += floor
        step = np.linalg.solve(A, grad[..., None])[..., 0]
        step = np.clip(step, -self._step_cap, self._step_cap)
        good = n_j >= 1e-3 * mean_w
        step[~good] = 0.0
        self._proposal = {
            "means": self.means_.copy(),
            "step": step,
            "good": good,
            "q0": stats[:, 10].copy(),
            "pair_j": self._pair_j,
            "pair_wr": self._pair_wr,
        }
        full = np.clip(self.means_ + step, self.bounds_[0], self.bounds_[1])
        self.means_ = np.ascontiguousarray(np.where(good[:, None], full, self.means_))
        self.weights_ = np.where(good, n_j, 0.0) / n_j[good].sum()
        self._update_logc()
        return bad

    def _back_off(self, prop: dict, back: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Means of the components ``back`` whose full Newton step lowered ``Q_j``.

        ``Q_j`` is evaluated over the proposing E-step's kept pairs
        (:func:`~cimloc.maps.kernels.hmgm_q_pairs`) at the fractions ``_BACKOFF`` of the step;
        the best of them and of the old mean (fraction 0, value ``prop["q0"]``) is kept.
        """
        old, step = prop["means"], prop["step"]
        trials = np.clip(old[None] + _BACKOFF[:, None, None] * step[None], self.bounds_[0], self.bounds_[1])
        pairs, n_chunks = (prop["pair_j"], prop["pair_wr"]), kernels.n_chunks_for(X.shape[0])
        q = kernels.hmgm_q_pairs(X, *pairs, self._sig, self._alp, np.ascontiguousarray(trials), back, n_chunks)
        best = np.argmax(np.concatenate([prop["q0"][:, None], q], axis=1), axis=1)
        means = self.means_.copy()
        idx = np.flatnonzero(back)
        means[idx] = np.where((best[idx] > 0)[:, None], trials[np.maximum(best[idx] - 1, 0), idx], old[idx])
        return np.ascontiguousarray(means)

    def _reseed(self, bad, X, loglik, rng) -> None:
        self._reseed_means(bad, X, loglik, rng)
        self._update_logc()

    # ------------------------------------------------------------- sampling
    def sample(self, n_samples: int, rng=None) -> tuple[np.ndarray, np.ndarray]:
        """Draw points from the fitted HMGM: ``(points (n, 3), labels (n,))``.

        Exact rejection sampling: ``1 / sum_a exp(g_a) <= prod_a exp(-g_a / 3)`` (the
        minimum is below the geometric mean), so points are proposed per axis from the
        1-D density ``∝ exp(-g(d) / 3)`` (by inverting its cumulative integral on a fine
        grid) and accepted with probability ``exp(log_hmg + sum_a g_a / 3) <= 1``.

        Parameters
        ----------
        n_samples : int
        rng : numpy.random.Generator, int or None
        """
        self._check_fitted()
        rng = np.random.default_rng(rng)
        labels = rng.choice(self.n_components, size=int(n_samples), p=self.weights_)
        out = np.empty((int(n_samples), 3))
        v = np.linspace(0.0, 1.0, 8193) ** 2 * 3.0 * 60.0  # exponents of the grid, up to e^-60
        for j in np.unique(labels):
            idx = np.flatnonzero(labels == j)
            sig, alp = self._sig[j], self._alp[j]
            grids, cdfs = [], []
            for a in range(3):
                d = hmg_inverse_exponent(v, sig[a], alp[a])
                dens = np.exp(-v / 3.0)
                cdf = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(d))])
                grids.append(d)
                cdfs.append(cdf / cdf[-1])
            got = np.empty((0, 3))
            while got.shape[0] < idx.size:
                k = 2 * (idx.size - got.shape[0]) + 16
                prop = np.stack(
                    [np.interp(rng.random(k), cdfs[a], grids[a]) * rng.choice([-1.0, 1.0], k) for a in range(3)], axis=1
                )
                g = gaussian_like_exponent(prop, sig, alp)
                log_acc = log_hmg(prop, np.zeros(3), sig, alp) + g.sum(axis=1) / 3.0
                got = np.concatenate([got, prop[np.log(rng.random(k)) < log_acc]])
            out[idx] = got[: idx.size] + self.means_[j]
        return out, labels

    # ------------------------------------------------------------- scoring
    def _current_tail(self) -> TailGrid:
        """The tail grid (:mod:`cimloc.maps.tail_culling`) of the current parameters and tolerance (kept per
        tolerance while the parameters stay: switching back rebuilds nothing); off with culling off."""
        if getattr(self, "_tails_key", None) != (key := self._param_key()):
            self._tails, self._tails_key = {}, key
        if (s := self._skip) not in self._tails:
            w = (self.means_, self._alp, self._inv_sig, self._logc)
            self._tails[s] = tail_off(s) if self._tau <= 0 else build_tail_grid(*w, skip=s)
        return self._tails[s]

    def _score_kernel(self, X, grid):
        widths = (self.means_, self._alp, self._inv_sig, self._logc)
        return hmgm_likelihood.hmgm_score_samples(X, *widths, grid.arrays, self._current_tail().arrays)

    def _llsum_kernel(self, P, grid):
        widths = (self.means_, self._alp, self._inv_sig, self._logc)
        return hmgm_likelihood.hmgm_log_likelihood_sum(P, *widths, grid.arrays, self._current_tail().arrays)

    # --------------------------------------------------------------- files
    def _arrays(self):
        arrays = {
            "means": self.means_,
            "weights": self.weights_,
            "sigma": self.sigma_,
            "alpha": self.alpha_,
            "log_norm": self.log_norm_,
        }
        meta = {"width_mode": self.width_mode, "device": self.device_, "likelihood_rtol": self.likelihood_rtol}
        meta["fit_rtol"] = self.fit_rtol
        return arrays, meta

    @classmethod
    def _from_arrays(cls, data, meta):
        for name in ("sigma", "alpha", "log_norm"):
            if name not in data:
                raise KeyError(name)
        model = cls(
            int(meta["n_components"]),
            data["sigma"],
            data["alpha"],
            max_iter=int(meta["max_iter"]),
            tol=float(meta["tol"]),
            random_state=meta.get("random_state"),
            cull_tol=float(meta["cull_tol"]),
            likelihood_rtol=float(meta.get("likelihood_rtol", 0.0)),
            fit_rtol=float(meta.get("fit_rtol", 0.0)),
        )
        if meta.get("width_mode") not in ("metres", "device"):
            raise ValueError(f"width_mode {meta.get('width_mode')!r} is not 'metres' or 'device'")
        model.width_mode = meta["width_mode"]
        model.device_ = meta.get("device")
        return model

    def _after_load(self, data, path) -> None:
        if data["log_norm"].shape != self.log_norm_.shape or not np.allclose(
            data["log_norm"], self.log_norm_, rtol=0, atol=1e-9
        ):
            raise MapError("stored log_norm does not match the stored widths sigma, alpha")
        self.log_norm_ = data["log_norm"].astype(np.float64)
        self._update_logc()
        self._grid = None
