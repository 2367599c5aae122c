"""Mixture weights as integer numbers of identical columns (Fig. 5a).

Every column has the same transistors, so a component of weight ``lambda_j`` is given a
number of columns proportional to ``lambda_j``: ``n_j ~ lambda_j T`` for a total budget
``T``, rounded by the largest-remainder (Hamilton) method so that the counts sum to
``T`` exactly and no count is off its quota by a whole column or more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cimloc.cim.errors import CimError

__all__ = ["ColumnAllocation", "allocate_columns"]


@dataclass(frozen=True)
class ColumnAllocation:
    """Result of :func:`allocate_columns`.

    Attributes
    ----------
    counts : numpy.ndarray of int64, shape (M,)
        Columns per component; ``counts.sum() == budget``.
    budget : int
        Total number of columns ``T``.
    target_weights : numpy.ndarray, shape (M,)
        The normalized weights asked for.
    realized_weights : numpy.ndarray, shape (M,)
        ``counts / budget``, the weights the array implements.
    """

    counts: np.ndarray
    budget: int
    target_weights: np.ndarray

    @property
    def realized_weights(self) -> np.ndarray:
        return self.counts / float(self.budget)

    @property
    def weight_error(self) -> np.ndarray:
        """Realized minus target weight per component."""
        return self.realized_weights - self.target_weights

    @property
    def max_abs_error(self) -> float:
        """Largest per-component weight error (at most ``1 / budget`` without a minimum)."""
        return float(np.abs(self.weight_error).max())

    @property
    def l1_error(self) -> float:
        """Sum of absolute weight errors (twice the total-variation distance)."""
        return float(np.abs(self.weight_error).sum())

    @property
    def n_dropped(self) -> int:
        """Components with a positive weight that received no column."""
        return int(np.sum((self.counts == 0) & (self.target_weights > 0)))

    def summary(self) -> dict:
        """Counts and weight errors as a JSON-ready dict."""
        return {
            "budget": self.budget,
            "components": int(self.counts.size),
            "components_with_columns": int(np.sum(self.counts > 0)),
            "dropped": self.n_dropped,
            "max_abs_weight_error": self.max_abs_error,
            "l1_weight_error": self.l1_error,
        }


def _largest_remainder(quota: np.ndarray, total: int) -> np.ndarray:
    base = np.floor(quota).astype(np.int64)
    left = int(total - base.sum())
    if left > 0:
        order = np.argsort(-(quota - base), kind="stable")
        base[order[:left]] += 1
    return base


def allocate_columns(weights, budget: int, min_per_component: int = 0) -> ColumnAllocation:
    """Give each mixture component a number of columns proportional to its weight (Fig. 5a).

    Parameters
    ----------
    weights : array_like, shape (M,)
        Non-negative mixture weights (normalized here).
    budget : int
        Total number of columns ``T`` (>= 1).
    min_per_component : int
        0, or 1 to give every positive-weight component at least one column first (the
        rest is shared by largest remainder over ``T - M+`` columns); needs ``T >= M+``.

    Returns
    -------
    ColumnAllocation
        Counts summing to ``budget`` and the weight error.
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1 or w.size == 0:
        raise CimError(f"expected a non-empty 1-D weight vector, got shape {w.shape}", field="weights")
    if not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise CimError(
            "weights must be finite, non-negative and not all zero, got "
            f"min {np.nanmin(w) if w.size else None}, sum {np.nansum(w)}",
            field="weights",
        )
    budget = int(budget)
    if budget < 1:
        raise CimError(f"column budget must be >= 1, got {budget}", field="columns")
    w = w / w.sum()
    if min_per_component not in (0, 1):
        raise CimError(f"min_per_component must be 0 or 1, got {min_per_component}", field="min_columns_per_component")
    if min_per_component == 0:
        counts = _largest_remainder(w * budget, budget)
    else:
        pos = w > 0
        n_pos = int(pos.sum())
        if budget < n_pos:
            raise CimError(
                f"a minimum of one column for each of {n_pos} components needs a budget >= {n_pos}, got {budget}",
                field="columns",
            )
        counts = _largest_remainder(w * (budget - n_pos), budget - n_pos) + pos.astype(np.int64)
    return ColumnAllocation(counts=counts, budget=budget, target_weights=w)
