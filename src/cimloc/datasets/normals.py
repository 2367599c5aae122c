"""The plane directions of a cloud: PCA normals and the dominant directions among them.

:mod:`cimloc.datasets.scene_frame` finds gravity and the walls' direction from these:

- :func:`point_normals` -- PCA normals of each point's ``k`` nearest neighbours (a
  :class:`scipy.spatial.cKDTree`), weighted by the neighbourhood's flatness ``1 - l3 / l2``
  (covariance eigenvalues ``l1 >= l2 >= l3``; 1 on a plane, 0 on an edge or in clutter);
- :func:`normal_modes` -- the dominant directions of the normals, axial data (``n`` and
  ``-n`` count alike): seeds on a spiral grid of the half sphere, then mean shift to the
  principal axis of the normals within :data:`MODE_CONE_DEG` of each.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from cimloc.datasets.errors import SceneFrameError

#: Neighbours of a point whose PCA gives its normal.
NORMAL_NEIGHBOURS = 16
#: At most this many points (evenly strided) have their normals estimated.
MAX_NORMAL_POINTS = 50_000
#: A normal counts towards a direction within this angle (degrees), either sign.
MODE_CONE_DEG = 10.0
#: Two modes closer than this (degrees) are one.
MODE_SEPARATION_DEG = 25.0


def strided_index(n: int, at_most: int) -> np.ndarray:
    """All of ``range(n)`` when ``n <= at_most``, else ``at_most`` evenly strided indices."""
    return np.arange(n) if n <= at_most else np.linspace(0, n - 1, at_most).round().astype(np.int64)


def point_normals(points, k: int = NORMAL_NEIGHBOURS, *, at_most: int = MAX_NORMAL_POINTS):
    """PCA normals and flatness of (a stride of) ``points (P, 3)``.

    Returns ``(index, normals, flatness)``: the rows of ``points`` used (all when
    ``P <= at_most``, else ``at_most`` evenly strided), their unit normals ``(Q, 3)`` (the
    eigenvector of the smallest eigenvalue of the covariance of the ``k`` nearest
    neighbours, sign arbitrary) and flatness ``1 - l3 / l2`` in [0, 1] (the smallest over
    the middle eigenvalue: 1 for a plane, whatever its in-plane spread; 0 for a line or a blob).
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] <= k or not np.all(np.isfinite(P)):
        raise SceneFrameError(
            f"expected more than {k} finite 3D points to estimate normals, got shape {P.shape}", field="points"
        )
    idx = strided_index(P.shape[0], int(at_most))
    _, nn = cKDTree(P).query(P[idx], k=int(k))
    Q = P[nn]
    Q -= Q.mean(axis=1, keepdims=True)
    lam, vec = np.linalg.eigh(np.einsum("pki,pkj->pij", Q, Q))
    flatness = 1.0 - lam[:, 0] / np.maximum(lam[:, 1], 1e-300)
    return idx, np.ascontiguousarray(vec[:, :, 0]), np.clip(flatness, 0.0, 1.0)


def _half_sphere(n: int) -> np.ndarray:
    """``n`` nearly uniform directions on the half sphere z > 0 (a Fibonacci spiral)."""
    i = np.arange(n) + 0.5
    z = 1.0 - i / n
    phi = np.pi * (1.0 + np.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _cone_support(normals: np.ndarray, weights: np.ndarray, dirs: np.ndarray, cone_deg: float) -> np.ndarray:
    """Weight of the normals within ``cone_deg`` of each direction, either sign (pairs from two KD-trees)."""
    both = cKDTree(np.concatenate([normals, -normals]))
    chord = 2.0 * np.sin(np.radians(cone_deg) / 2.0)
    pairs = cKDTree(dirs).sparse_distance_matrix(both, chord, output_type="ndarray")
    w2 = np.concatenate([weights, weights])
    return np.bincount(pairs["i"], weights=w2[pairs["j"]], minlength=dirs.shape[0])


def _mean_shift(normals: np.ndarray, weights: np.ndarray, d: np.ndarray, cos_cone: float, iters: int = 50):
    """Move ``d`` to the principal axis of the weighted normals within the cone about it; ``(d, support)``."""
    support = 0.0
    for _ in range(iters):
        c = normals @ d
        m = np.abs(c) > cos_cone
        if not m.any():
            break
        n = normals[m] * np.sign(c[m])[:, None]
        w = weights[m]
        support = float(w.sum())
        vals, vecs = np.linalg.eigh((n * w[:, None]).T @ n)
        new = vecs[:, 2] * np.sign(vecs[:, 2] @ d)
        done = float(new @ d) > 1.0 - 1e-14
        d = new
        if done:
            break
    return d, support


def normal_modes(normals, weights, *, cone_deg: float = MODE_CONE_DEG, n_seeds: int = 2000):
    """Dominant axial directions of weighted unit normals: ``(directions (M, 3), support (M,))``.

    ``support`` is the fraction of the total weight within ``cone_deg`` of the direction
    (either sign), largest first.  Seeds are the best-supported of ``n_seeds`` directions
    on the half sphere at least :data:`MODE_SEPARATION_DEG` apart; each is refined by mean
    shift, so the result does not depend on the seed grid (or on how the normals' frame is
    rotated) beyond the convergence tolerance.  Modes below 1 % of the weight are dropped.
    """
    n = np.asarray(normals, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    total = float(w.sum())
    if not total > 0:
        raise SceneFrameError("no flat neighbourhood in the cloud; cannot find plane directions", field="points")
    cos_cone = float(np.cos(np.radians(cone_deg)))
    cos_sep = float(np.cos(np.radians(MODE_SEPARATION_DEG)))
    seeds = _half_sphere(int(n_seeds))
    s = _cone_support(n, w, seeds, cone_deg)
    picked: list[np.ndarray] = []
    for j in np.argsort(-s, kind="stable"):
        if s[j] < 0.01 * total or len(picked) >= 12:
            break
        if all(abs(float(seeds[j] @ p)) < cos_sep for p in picked):
            picked.append(seeds[j])
    modes: list[tuple[np.ndarray, float]] = []
    for d0 in picked:
        d, sup = _mean_shift(n, w, d0, cos_cone)
        if sup >= 0.01 * total and all(abs(float(d @ m)) < cos_sep for m, _ in modes):
            modes.append((d, sup / total))
    modes.sort(key=lambda m: -m[1])
    if not modes:
        return np.zeros((0, 3)), np.zeros(0)
    return np.array([m for m, _ in modes]), np.array([f for _, f in modes])


__all__ = [
    "MAX_NORMAL_POINTS",
    "MODE_CONE_DEG",
    "MODE_SEPARATION_DEG",
    "NORMAL_NEIGHBOURS",
    "normal_modes",
    "point_normals",
    "strided_index",
]
