"""The EM driver of the mixture maps and the model score it climbs (eq. 13).

The driver does one compiled pass over the points per iteration (:mod:`cimloc.maps.kernels`):
the pass at the current parameters gives both the model score of those parameters and
the sufficient statistics of the next M-step.  So ``trace[t]`` is the model score after
the M-step of iteration ``t + 1`` and the final parameters score exactly ``trace[-1]``.

Convergence: EM stops when the model score changes by at most
``tol * max(1, |score|)`` between two iterations (relative change, with a floor of 1
because the model score, a mean log-density in log(1/m^3), can be close to zero).
Empty or collapsed components are re-seeded at points the model explains worst;
an iteration that re-seeds never counts as converged.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cimloc.progress import progress

__all__ = ["EMResult", "model_score", "run_em"]


def model_score(log_density: np.ndarray, sample_weight: np.ndarray | None = None) -> float:
    """Model score of eq. 13 from per-point log-densities (log(1/m^3)): their (weighted) mean.

    The paper writes ``MS = -(1/N) sum_i ln sum_j lambda_j I_INV(d_i)`` but says that a
    higher model score is a better fit and plots it rising with EM iterations (Fig. 4b);
    we follow the text and the figure: ``MS = (1/N) sum_i ln p(d_i)``, the mean
    log-likelihood per point (scikit-learn's ``score``), higher is better.  With a proper
    density ``p`` it is comparable between HMGM and GMM.
    """
    if sample_weight is None:
        return float(np.mean(log_density))
    return float(np.dot(sample_weight, log_density) / sample_weight.sum())


@dataclass(frozen=True)
class EMResult:
    """What an EM run reports: the score before the first M-step, the score after each, and how it ended."""

    initial_score: float
    trace: np.ndarray
    converged: bool
    n_iter: int
    n_reseeded: int


def run_em(
    e_pass: Callable[[], tuple[np.ndarray, np.ndarray]],
    m_step: Callable[[np.ndarray], np.ndarray],
    reseed: Callable[[np.ndarray, np.ndarray], None],
    w: np.ndarray,
    max_iter: int,
    tol: float,
    desc: str,
) -> EMResult:
    """Run EM from the current parameters until convergence or ``max_iter`` iterations.

    ``e_pass()`` returns the per-point log-densities ``(P,)`` at the current parameters and
    the next M-step's statistics; ``m_step(stats)`` updates the parameters and returns the
    components to re-seed; ``reseed(bad, loglik)`` re-seeds them.  ``w`` are the sample
    weights ``(P,)`` of the model score.
    """
    loglik, stats = e_pass()
    score = model_score(loglik, w)
    initial = score
    trace, converged, n_iter, n_reseeded = [], False, 0, 0
    bar = progress(range(max_iter), desc=desc)
    for it in bar:
        bad = m_step(stats)
        if bad.size:
            reseed(bad, loglik)
            n_reseeded += int(bad.size)
        loglik, stats = e_pass()
        new = model_score(loglik, w)
        trace.append(new)
        n_iter = it + 1
        bar.set_postfix(score=f"{new:.4f}")
        if bad.size == 0 and abs(new - score) <= tol * max(1.0, abs(score)):
            converged = True
            break
        score = new
    return EMResult(initial, np.asarray(trace, dtype=np.float64), converged, n_iter, n_reseeded)
