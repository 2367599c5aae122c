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

from collections.abc import Callable

import numpy as np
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
    return np.searchsorted(cdf, positions, side="right").astype(np.int64)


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


def kld_particle_count(
    n_bins: int, epsilon: float = 0.05, delta: float = 0.01, n_min: int = 50, n_max: int = 5000
) -> int:
    """Fox's KLD-sampling bound on the particle count for ``n_bins`` occupied histogram bins.

    With probability ``1 - delta`` the K-L divergence between the sample-based and the true
    posterior stays below ``epsilon`` when ``n >= (k-1)/(2 eps) (1 - 2/(9(k-1)) + sqrt(2/(9(k-1))) z)^3``
    (Fox 2003, eq. 11), ``z`` the upper ``1 - delta`` quantile of the standard normal.
    The result is clipped to ``[n_min, n_max]``.
    """
    if not (0 < epsilon and 0 < delta < 1):
        raise ResamplingError(f"need epsilon > 0 and 0 < delta < 1, got {epsilon}, {delta}", field="kld")
    k = int(n_bins)
    if k <= 1:
        return int(n_min)
    z = stats.norm.ppf(1.0 - delta)
    a = 2.0 / (9.0 * (k - 1))
    n = (k - 1) / (2.0 * epsilon) * (1.0 - a + np.sqrt(a) * z) ** 3
    return int(np.clip(np.ceil(n), n_min, n_max))


def occupied_bins(states: np.ndarray, bin_size: np.ndarray) -> int:
    """Number of distinct histogram bins occupied by ``states`` (K, D) with per-dimension ``bin_size`` (D,)."""
    keys = np.floor(np.asarray(states) / np.asarray(bin_size)).astype(np.int64)
    return int(np.unique(keys, axis=0).shape[0])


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
    result) keeps the expected counts ``n w_i``.
    """
    w, _ = _check(w, None)
    states = np.asarray(states, dtype=np.float64)
    bin_size = np.asarray(bin_size, dtype=np.float64)
    batch = max(int(n_min), 1)
    chosen: list[np.ndarray] = []
    keys: set[tuple[int, ...]] = set()
    total = 0
    needed = int(n_min)
    while total < needed and total < n_max:
        take = min(batch, n_max - total)
        idx = systematic(w, rng, take)
        chosen.append(idx)
        total += take
        for key in map(tuple, np.floor(states[idx] / bin_size).astype(np.int64)):
            keys.add(key)
        needed = kld_particle_count(len(keys), epsilon, delta, n_min, n_max)
    idx = np.concatenate(chosen)[: max(needed, int(n_min))]
    return np.sort(idx)
