"""Recovery from a lost filter by random particle injection (Augmented MCL, alpha_slow / alpha_fast).

Thrun, Burgard & Fox, *Probabilistic Robotics*, Table 8.3: two exponential averages of the
measurement likelihood, a slow one (``alpha_slow``) and a fast one (``alpha_fast``); when the
short-term likelihood falls below the long-term one the filter has probably lost track
and a fraction ``max(0, 1 - w_fast / w_slow)`` of the particles is replaced by fresh
draws from the global initial distribution.

The likelihood averaged here is the per-pixel one, ``exp(loglik_j / N)`` (a geometric mean
over the frame's pixels), averaged over the particles in the log domain; the raw product
over hundreds of pixels would underflow and make the ratio meaningless.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cimloc.errors import InputError
from cimloc.localize.particles import logsumexp


class RecoveryError(InputError):
    """Bad alpha_slow / alpha_fast."""


@dataclass
class InjectionMonitor:
    """Tracks ``w_slow`` and ``w_fast`` and says how many particles to inject.

    Parameters
    ----------
    alpha_slow, alpha_fast : float
        Rates of the slow and fast averages, ``0 < alpha_slow << alpha_fast <= 1``
        (defaults 0.01 and 0.3: a track lost for a few frames triggers injection, a
        single bad frame hardly does).
    max_fraction : float
        Upper limit of the injected fraction per frame (default 0.25).
    """

    alpha_slow: float = 0.01
    alpha_fast: float = 0.3
    max_fraction: float = 0.25
    log_w_slow: float | None = field(default=None, init=False)
    log_w_fast: float | None = field(default=None, init=False)

    def __post_init__(self):
        if not (0 < self.alpha_slow < self.alpha_fast <= 1):
            raise RecoveryError(
                f"need 0 < alpha_slow < alpha_fast <= 1, got {self.alpha_slow}, {self.alpha_fast}", field="alpha_slow"
            )
        if not 0 <= self.max_fraction <= 1:
            raise RecoveryError(f"max_fraction = {self.max_fraction}; expected in [0, 1]", field="max_fraction")

    def update(self, loglik: np.ndarray, n_pixels: int, log_weights: np.ndarray) -> float:
        """Feed one frame's log-likelihoods ``(K,)``; return the fraction of particles to replace."""
        ll = np.asarray(loglik, dtype=np.float64) / max(int(n_pixels), 1)
        ok = np.isfinite(ll)
        if not ok.any():
            log_avg = -np.inf
        else:
            log_avg = float(logsumexp(ll[ok] + log_weights[ok]) - logsumexp(log_weights[ok]))
        if self.log_w_slow is None or not np.isfinite(self.log_w_slow):
            self.log_w_slow = self.log_w_fast = log_avg
            return 0.0
        self.log_w_slow = _ema_log(self.log_w_slow, log_avg, self.alpha_slow)
        self.log_w_fast = _ema_log(self.log_w_fast, log_avg, self.alpha_fast)
        if not np.isfinite(self.log_w_fast):
            return self.max_fraction
        return float(np.clip(1.0 - np.exp(self.log_w_fast - self.log_w_slow), 0.0, self.max_fraction))


def _ema_log(log_old: float, log_new: float, alpha: float) -> float:
    """``log(old + alpha (new - old))`` from logs: ``logaddexp(log(1-a) + log_old, log(a) + log_new)``."""
    return float(np.logaddexp(np.log1p(-alpha) + log_old, np.log(alpha) + log_new))
