"""Seeded k-means++-style initialization of mixture means (D^2 sampling with sample weights)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["kmeans_pp_means"]


@njit(cache=True, parallel=True)
def _potentials(X, w, d2, cands):
    """``sum_i w_i min(d2_i, |x_i - c|^2)`` for every candidate centre ``c`` (rows of ``cands``)."""
    out = np.zeros(cands.shape[0])
    for t in prange(cands.shape[0]):
        acc = 0.0
        for i in range(X.shape[0]):
            a = X[i, 0] - cands[t, 0]
            b = X[i, 1] - cands[t, 1]
            e = X[i, 2] - cands[t, 2]
            acc += w[i] * min(d2[i], a * a + b * b + e * e)
        out[t] = acc
    return out


@njit(cache=True, parallel=True)
def _min_update(X, c, d2):
    for i in prange(X.shape[0]):
        a = X[i, 0] - c[0]
        b = X[i, 1] - c[1]
        e = X[i, 2] - c[2]
        v = a * a + b * b + e * e
        if v < d2[i]:
            d2[i] = v


def kmeans_pp_means(
    points: np.ndarray, n_components: int, rng: np.random.Generator, sample_weight: np.ndarray | None = None
) -> np.ndarray:
    """Pick ``n_components`` initial means from ``points`` by k-means++ D^2 sampling.

    The first mean is drawn with probability proportional to the sample weight, every
    next one proportional to ``weight * (squared distance to the nearest chosen mean)``
    (Arthur & Vassilvitskii 2007), greedily: ``2 + log(M)`` candidates are drawn per step
    and the one that lowers the weighted potential most is kept (as scikit-learn does).  When
    every remaining point coincides with a chosen mean (fewer distinct points than components)
    the rest are drawn by weight alone.

    Parameters
    ----------
    points : (P, 3) float64, metres
    n_components : int, ``1 <= n_components <= P``
    rng : numpy.random.Generator
        Source of randomness; the same generator state gives the same means.
    sample_weight : (P,) float64 or None

    Returns
    -------
    (n_components, 3) float64 means, metres.
    """
    X = np.ascontiguousarray(points, dtype=np.float64)
    n = X.shape[0]
    w = np.ones(n) if sample_weight is None else np.asarray(sample_weight, dtype=np.float64)
    cw = np.cumsum(w)
    means = np.empty((n_components, 3))
    first = int(np.searchsorted(cw, rng.random() * cw[-1], side="right"))
    means[0] = X[min(first, n - 1)]
    d2 = np.full(n, np.inf)
    _min_update(X, means[0], d2)
    n_trials = 2 + int(np.log(n_components))
    for k in range(1, n_components):
        c = np.cumsum(w * d2)
        if not c[-1] > 0:
            c = cw
        idx = np.minimum(np.searchsorted(c, rng.random(n_trials) * c[-1], side="right"), n - 1)
        cands = X[idx]
        means[k] = cands[int(np.argmin(_potentials(X, w, d2, cands)))]
        _min_update(X, means[k], d2)
    return means
