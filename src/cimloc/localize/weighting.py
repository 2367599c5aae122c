"""Particle weights from per-particle log-likelihoods: the paper's eq. 15 and the Bayesian one.

Both take ``loglik`` (K,), the sum over a frame's N pixels of the per-pixel log-likelihood
(eq. 12), and return normalized weights (K,) that are always finite, also when every
particle's likelihood underflows.
"""

from __future__ import annotations

import numpy as np

from cimloc.errors import InputError


class WeightingError(InputError):
    """Bad log-likelihoods or weighting parameters."""


def _clean(loglik: np.ndarray) -> np.ndarray:
    ll = np.asarray(loglik, dtype=np.float64)
    if ll.ndim != 1 or ll.size == 0:
        raise WeightingError(f"log-likelihoods must be a non-empty (K,) array, got shape {ll.shape}", field="loglik")
    if np.any(np.isnan(ll)) or np.any(ll == np.inf):
        raise WeightingError("log-likelihoods contain NaN or +inf", field="loglik")
    return ll


def inverse_model_score_weights(loglik: np.ndarray, n_pixels: int, log_unit: float = 0.0) -> np.ndarray:
    """Eq. 15: ``w_j = (1/MS_j) / sum_k (1/MS_k)``, the model score ``MS_j`` of eq. 13.

    ``MS_j = -(loglik_j / N) - log_unit`` is the negative mean log-likelihood of the
    particle's N projected pixels.  Eq. 15 is not invariant to the unit in which the
    likelihood is measured (the paper measures the summed column current, in amperes, so
    ``MS`` is positive); ``log_unit`` is the log of that unit relative to the backend's
    (for a density in 1/m^3 and a current ``I = c * p`` it is ``log c``).  Every finite
    score must be positive: a non-positive one raises :class:`WeightingError` naming the
    smallest score, since eq. 15 is then meaningless.  Particles with ``-inf``
    log-likelihood get weight 0, unless all do (then the weights are uniform).
    """
    ll = _clean(loglik)
    if n_pixels < 1:
        raise WeightingError(f"n_pixels must be >= 1, got {n_pixels}", field="n_pixels")
    finite = np.isfinite(ll)
    if not finite.any():
        return np.full(ll.size, 1.0 / ll.size)
    ms = -ll[finite] / n_pixels - log_unit
    if ms.min() <= 0:
        raise WeightingError(
            f"eq. 15 needs positive model scores, the smallest is {ms.min():.4g}; "
            "measure the likelihood in a unit where it is below 1 per pixel "
            "(log_unit) or use the Bayesian weighting",
            field="loglik",
        )
    inv = np.zeros(ll.size)
    inv[finite] = 1.0 / ms
    return inv / inv.sum()


def float_map_log_unit(peak_log_density: float, device_card: str = "default:nom") -> float:
    """Eq. 15's unit for a float map: its density read as the current of a chip with the card's peak current.

    The paper's model score is measured in the array's summed column current (amperes); a
    float map with the peak log-density ``peak_log_density`` (its highest ``log p`` at a
    component mean, in log 1/m^3) is read as a chip whose peak column current is the device
    card's ``i0_A`` (eq. 11's ``I0``, :func:`cimloc.device.card.load_card` of
    ``device_card``): ``I = i0_A * p / p_peak``, so the ``log_unit`` of
    :func:`inverse_model_score_weights` is ``ln i0_A - peak_log_density``.
    """
    from cimloc.device.card import load_card

    return float(np.log(load_card(device_card).i0_A) - float(peak_log_density))


def bayesian_weights(loglik: np.ndarray, temperature: float = 1.0, log_prior: np.ndarray | None = None) -> np.ndarray:
    """Bayesian weights: ``w_j ∝ prior_j * exp(loglik_j / T)``, normalized by log-sum-exp.

    ``temperature`` T >= 1 tempers a likelihood whose pixels are not independent (the usual
    remedy for overconfident products over hundreds of correlated pixels).  Particles with
    ``-inf`` log-likelihood get weight 0 unless all do (then the weights are the prior).
    """
    ll = _clean(loglik)
    if not temperature > 0:
        raise WeightingError(f"temperature must be > 0, got {temperature}", field="temperature")
    lw = ll / temperature
    if log_prior is not None:
        lw = lw + np.asarray(log_prior, dtype=np.float64)
    m = np.max(lw)
    if not np.isfinite(m):
        base = np.zeros(ll.size) if log_prior is None else np.asarray(log_prior, dtype=np.float64)
        w = np.exp(base - base.max())
        return w / w.sum()
    w = np.exp(lw - m)
    return w / w.sum()
