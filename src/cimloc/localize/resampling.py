"""Particle resampling: systematic (low-variance), stratified, multinomial and residual,
the effective sample size that triggers them, and the KLD-adaptive particle count (Fox).

Every resampler takes normalized weights ``w`` (K,) and a ``numpy.random.Generator`` and
returns the indices of the chosen parents, ``(K_out,)`` int64, sorted ascending.  Each keeps
the expected number of copies of particle i equal to ``K_out * w[i]``.

References: Douc, Cappé & Moulines, "Comparison of resampling schemes for particle
filtering" (2005); Thrun, Burgard & Fox, *Probabilistic Robotics* (2005), Table 4.4 (the
low-variance sampler); Fox, "Adapting the sample size in particle filters through
KLD-sampling", IJRR 22(12), 2003.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache

import numpy as np
from numba import njit
from scipy import stats

from cimloc.errors import InputError


class ResamplingError(InputError):
    """Weights that cannot be resampled (negative, non-finite, all zero) or a bad count."""


def _check(w: np.ndarray, n: int | None) -> tuple[np.ndarray, int]:
    w = np.asarray(w, dtype=np.float64)
    if w.ndim != 1 or w.size == 0:
        raise ResamplingError(f"weights must be a non-empty 1-D array, got shape {w.shape}", field="weights")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ResamplingError("weights must be finite and non-negative", field="weights")
    total = w.sum()
    if total <= 0:
        raise ResamplingError("weights sum to zero", field="weights")
    n = w.size if n is None else int(n)
    if n < 1:
        raise ResamplingError(f"number of particles to draw must be >= 1, got {n}", field="n")
    return w / total, n


def _from_positions(w: np.ndarray, positions: np.ndarray) -> np.ndarray:
    cdf = np.cumsum(w)
    cdf[-1] = 1.0  # guard the last bin against round-off
    idx = np.searchsorted(cdf, positions, side="right").astype(np.int64)
    return np.minimum(idx, cdf.size - 1, out=idx)  # a pointer rounded to 1 takes the last parent


def systematic(w: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Systematic (low-variance) resampling: one uniform offset, ``n`` evenly spaced pointers."""
    w, n = _check(w, n)
    return _from_positions(w, (rng.random() + np.arange(n)) / n)


def stratified(w: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Stratified resampling: one uniform draw inside each of ``n`` equal strata."""
    w, n = _check(w, n)
    return _from_positions(w, (rng.random(n) + np.arange(n)) / n)


def multinomial(w: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Multinomial resampling: ``n`` independent draws from the weights."""
    w, n = _check(w, n)
    return np.sort(_from_positions(w, rng.random(n)))


def residual(w: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Residual resampling: ``floor(n w_i)`` copies deterministically, the rest multinomially."""
    w, n = _check(w, n)
    copies = np.floor(n * w).astype(np.int64)
    idx = np.repeat(np.arange(w.size), copies)
    rest = n - int(copies.sum())
    if rest > 0:
        r = n * w - copies
        idx = np.concatenate([idx, _from_positions(r / r.sum(), rng.random(rest))])
    return np.sort(idx)


RESAMPLERS: dict[str, Callable[..., np.ndarray]] = {
    "systematic": systematic,
    "stratified": stratified,
    "multinomial": multinomial,
    "residual": residual,
}


def get_resampler(name: str) -> Callable[..., np.ndarray]:
    """The resampler called ``name`` (one of :data:`RESAMPLERS`)."""
    try:
        return RESAMPLERS[name]
    except KeyError:
        raise ResamplingError(
            f"unknown resampler {name!r}; expected one of {sorted(RESAMPLERS)}", field="resampler"
        ) from None


def effective_sample_size(w: np.ndarray) -> float:
    """Kish's effective sample size ``1 / sum w_i^2`` of normalized weights."""
    w = np.asarray(w, dtype=np.float64)
    w = w / w.sum()
    return float(1.0 / np.sum(w * w))


@lru_cache(maxsize=32)
def _upper_quantile(delta: float) -> float:
    """``z``: the upper ``1 - delta`` quantile of the standard normal."""
    return float(stats.norm.ppf(1.0 - delta))


@njit(cache=True)
def _kld_count_nb(k, epsilon, z, n_min, n_max):  # pragma: no cover - compiled
    """Fox's bound (:func:`kld_particle_count`) for ``k`` bins, ``z`` the normal quantile; the same
    arithmetic (``math.pow`` is the C library's, as NumPy's scalar power)."""
    if k <= 1:
        return n_min
    a = 2.0 / (9.0 * (k - 1))
    n = (k - 1) / (2.0 * epsilon) * math.pow(1.0 - a + np.sqrt(a) * z, 3.0)
    return int(min(max(np.ceil(n), n_min), n_max))


def kld_particle_count(
    n_bins: int, epsilon: float = 0.05, delta: float = 0.01, n_min: int = 50, n_max: int = 5000
) -> int:
    """Fox's KLD-sampling bound on the particle count for ``n_bins`` occupied histogram bins.

    With probability ``1 - delta`` the K-L divergence between the sample-based and the true
    posterior stays below ``epsilon`` when ``n >= (k-1)/(2 eps) (1 - 2/(9(k-1)) + sqrt(2/(9(k-1))) z)^3``
    (Fox 2003, eq. 11), ``z`` the upper ``1 - delta`` quantile of the standard normal.
    The result is clipped to ``[n_min, n_max]``.
    """
    _check_kld(epsilon, delta)
    return int(_kld_count_nb(int(n_bins), float(epsilon), _upper_quantile(float(delta)), int(n_min), int(n_max)))


def _check_kld(epsilon: float, delta: float) -> None:
    if not (0 < epsilon and 0 < delta < 1):
        raise ResamplingError(f"need epsilon > 0 and 0 < delta < 1, got {epsilon}, {delta}", field="kld")


def occupied_bins(states: np.ndarray, bin_size: np.ndarray) -> int:
    """Number of distinct histogram bins occupied by ``states`` (K, D) with per-dimension ``bin_size`` (D,)."""
    keys = np.floor(np.asarray(states) / np.asarray(bin_size)).astype(np.int64)
    return int(np.unique(keys, axis=0).shape[0])


@njit(cache=True, inline="always")
def _bin_insert_nb(table, used, key):  # pragma: no cover - compiled
    """Add the bin ``key (D,)`` to the open-addressing set ``table (cap, D)`` / ``used (cap,)``;
    returns 1 if it was new, 0 if already there (``cap`` a power of two above the entries)."""
    D = key.shape[0]
    h = np.uint64(1469598103934665603)
    for a in range(D):
        h = (h ^ np.uint64(key[a] & 0xFFFFFFFFFFFF)) * np.uint64(1099511628211)
    mask = table.shape[0] - 1
    i = np.int64(h >> np.uint64(17)) & mask
    while used[i]:
        same = True
        for a in range(D):
            if table[i, a] != key[a]:
                same = False
                break
        if same:
            return 0
        i = (i + 1) & mask
    used[i] = True
    for a in range(D):
        table[i, a] = key[a]
    return 1


@njit(cache=True)
def _kld_kernel(cdf, states, bin_size, rng, epsilon, z, n_min, n_max, chosen):  # pragma: no cover - compiled
    """The batches of :func:`kld_resample` (states ``(K, D)``): parents into ``chosen``; returns how many to keep.

    Each batch is :func:`systematic`'s comb (one ``rng.random()``, pointers ``(u + i) / n``,
    ``searchsorted(cdf, ., "right")``, kept below ``len(cdf)`` where rounding takes a pointer to 1);
    the bins of the drawn parents go into a hash set, each parent's once (a parent drawn again
    adds no bin: after a sharp frame most draws repeat a few thousand parents).
    """
    batch = max(n_min, 1)
    cap = 16
    while cap < 2 * chosen.shape[0]:
        cap *= 2
    D = states.shape[1]
    table = np.empty((cap, D), dtype=np.int64)
    used = np.zeros(cap, dtype=np.bool_)
    key = np.empty(D, dtype=np.int64)
    seen = np.zeros(states.shape[0], dtype=np.bool_)  # parents whose bin is in the set already
    n_bins = np.int64(0)  # not the literal 0: _kld_count_nb compiles once, for int64, as its Python caller calls it
    total = 0
    needed = n_min
    while total < needed and total < n_max:
        take = min(batch, n_max - total)
        u = rng.random()
        for i in range(take):
            j = min(np.searchsorted(cdf, (u + i) / take, side="right"), cdf.shape[0] - 1)
            chosen[total + i] = j
            if seen[j]:
                continue
            seen[j] = True
            for a in range(D):
                key[a] = np.int64(np.floor(states[j, a] / bin_size[a]))
            n_bins += _bin_insert_nb(table, used, key)
        total += take
        needed = _kld_count_nb(n_bins, epsilon, z, n_min, n_max)
    return min(max(needed, n_min), total)


def kld_resample(
    w: np.ndarray,
    states: np.ndarray,
    rng: np.random.Generator,
    *,
    bin_size: np.ndarray,
    epsilon: float = 0.05,
    delta: float = 0.01,
    n_min: int = 50,
    n_max: int = 5000,
) -> np.ndarray:
    """KLD-adaptive resampling that keeps the low-variance (systematic) scheme.

    ROS nav2_amcl draws KLD samples one at a time with a multinomial draw, which is why it
    cannot use the low-variance sampler.  Here the count is fixed first: parents are drawn
    with the low-variance comb in growing batches; after each batch the bins occupied by
    the drawn parents give Fox's bound, and drawing stops once the count reaches it.  Each
    batch is a systematic pass over the same weights, so every batch (and hence the
    result) keeps the expected counts ``n w_i``.  Compiled: one pass over the batches, the
    occupied bins in a hash set.
    """
    w, _ = _check(w, None)
    _check_kld(epsilon, delta)
    states = np.ascontiguousarray(states, dtype=np.float64)
    bin_size = np.ascontiguousarray(bin_size, dtype=np.float64)
    if states.ndim != 2 or bin_size.shape != states.shape[1:] or states.shape[0] != w.size:
        raise ResamplingError(
            f"states must be (K, D) with K = {w.size} and bin_size (D,), got {states.shape} and {bin_size.shape}",
            field="states",
        )
    w, _ = _check(w, None)  # systematic()'s own normalization of each batch
    cdf = np.cumsum(w)
    cdf[-1] = 1.0
    chosen = np.empty(max(int(n_max), int(n_min)), dtype=np.int64)
    z = _upper_quantile(float(delta))
    keep = _kld_kernel(cdf, states, bin_size, rng, float(epsilon), z, int(n_min), int(n_max), chosen)
    return np.sort(chosen[:keep])
