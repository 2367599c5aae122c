"""The mixture-map contract: what the layers above read from a fitted map.

:class:`MixtureMap` (a :class:`typing.Protocol`) is what the layers above read from a
fitted map; :class:`DensityMap`, its part a likelihood needs.
:class:`~cimloc.maps.model.MixtureModel` implements the contract once for the HMGM and
the GMM; ``tests/test_maps_contract.py`` holds the tests every mixture model passes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["DensityMap", "MixtureMap"]


@runtime_checkable
class DensityMap(Protocol):
    """What a likelihood reads from a fitted map: its log-density at points, per point and per particle."""

    means_: np.ndarray

    def score_samples(self, points) -> np.ndarray:
        """Per-point log-density ``(P,)`` (log(1/m^3)) of points ``(P, 3)``."""
        ...

    def log_likelihood_sum(self, points) -> np.ndarray:
        """Eq. 12 per particle: the summed log-densities ``(K,)`` of points ``(K, N, 3)``."""
        ...


@runtime_checkable
class MixtureMap(DensityMap, Protocol):
    """A fitted 3D mixture map (HMGM, GMM): parameters, fitting, scoring and files."""

    n_components: int
    weights_: np.ndarray
    bounds_: np.ndarray

    def fit(self, points, sample_weight=None, *, desc: str | None = None) -> MixtureMap:
        """Learn the mixture from points ``(P, 3)`` (m); returns the map."""
        ...

    def model_score(self, points, sample_weight=None) -> float:
        """Model score of eq. 13: the (weighted) mean log-density of ``points``."""
        ...

    def save(self, path: str | Path) -> None:
        """Write the fitted map (no pickle)."""
        ...

    @classmethod
    def load(cls, path: str | Path) -> MixtureMap:
        """Read a map written by :meth:`save`."""
        ...
