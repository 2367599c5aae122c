"""How many components a map starts with and where: the surface's count, and seeded k-means++ means.

:func:`surface_components` sizes an HMGM by the surface it has to cover;
:func:`kmeans_pp_means` places the initial means (D^2 sampling with sample weights).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from cimloc.maps.errors import MapError

__all__ = ["SURFACE_PER_COMPONENT_M2", "kmeans_pp_means", "surface_components"]

#: Surface (m^2) one HMGM component stands for: a square of 16 cm, about three times the
#: components' flat width alpha (5 cm in the paper's mode, ~6 cm in the banked mode over a
#: 0.5 m tile).  An HMGM's widths are fixed, not fitted, so its components cannot stretch
#: along a wall as a GMM's do: where they lie further apart the mixture is a pattern of
#: blobs on the wall, and a frame that sees only the wall scores best shifted onto them.  On
#: the procedural room's 55 m^2 (512 components, 32 cm apart) the truth was beaten by poses
#: 7-14 cm off along a bare wall by up to 0.2 nats per pixel; with 2048 (16 cm apart) by
#: 0.03 at most (docs/measurements.md, the rotated procedural world).
SURFACE_PER_COMPONENT_M2 = 0.16**2


def surface_components(n_voxels: int, voxel_m: float) -> int:
    """Components for a fused cloud of ``n_voxels`` occupied voxels of edge ``voxel_m``: one per
    :data:`SURFACE_PER_COMPONENT_M2` of its surface, at least 1.

    A surface sampled densely occupies about ``area / voxel_m^2`` voxels (exactly for a
    plane along the voxel grid, as the walls are in a Manhattan map frame; up to sqrt(3)
    more at a slant), so the area is taken as ``n_voxels * voxel_m**2``.
    """
    if not (int(n_voxels) == n_voxels and n_voxels >= 0):
        raise MapError(f"{n_voxels!r}; expected a count of voxels", field="n_voxels")
    if not voxel_m > 0:
        raise MapError(f"{voxel_m!r}; expected a positive voxel edge in metres", field="voxel_m")
    return max(1, int(round(int(n_voxels) * float(voxel_m) ** 2 / SURFACE_PER_COMPONENT_M2)))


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
