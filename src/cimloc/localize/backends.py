"""Likelihood backends of the filter: one protocol, float maps (gmm, hmgm), the CIM array, a robust wrapper.

Every backend answers ``log_likelihood(points_world: (K, N, 3) float32) -> (K,)``: the
log-likelihood of eq. 12 of each particle's N projected depth pixels, summed over the
pixels.  Backends that can also return the per-pixel terms ``(K, N)``
(``log_likelihood_pixels``) can be wrapped by :class:`RobustLikelihood`, the
outlier-robust mixture with a uniform density for dynamic scenes.

``eq15_log_unit`` is the log of the unit in which eq. 15's model score is measured
relative to the backend's own (see :func:`cimloc.localize.weighting.inverse_model_score_weights`):
the paper measures the likelihood as the array's summed current in amperes, so the float
maps report their density in "amperes of a chip whose peak column current is
``PEAK_CURRENT_A``", which keeps every model score positive as in the paper.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numba import njit, prange

from cimloc.errors import InputError

#: Peak column current used to express float densities in the paper's unit for eq. 15
#: (the FreePDK45 three-input stack at VDD = 1 V, DESIGN.md: 2.5 uA).
PEAK_CURRENT_A = 2.5e-6


class BackendError(InputError):
    """A backend that cannot do what was asked (unknown name, no per-pixel terms, bad points)."""


@runtime_checkable
class LikelihoodBackend(Protocol):
    """What the particle filter needs from a likelihood: ``(K, N, 3) -> (K,)``."""

    name: str
    eq15_log_unit: float

    def log_likelihood(self, points_world: np.ndarray) -> np.ndarray: ...


@njit(cache=True, parallel=True)
def _floor_outside_kernel(points, lo, hi, codes, code_sum):  # pragma: no cover - compiled
    K, N = codes.shape
    for k in prange(K):
        s = 0
        for i in range(N):
            x = points[k, i, 0]
            y = points[k, i, 1]
            z = points[k, i, 2]
            if x < lo[0] or x > hi[0] or y < lo[1] or y > hi[1] or z < lo[2] or z > hi[2]:
                codes[k, i] = 0
            else:
                s += codes[k, i]
        code_sum[k] = s


def floor_outside_codes(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, codes: np.ndarray) -> np.ndarray:
    """Set the codes of pixels outside the box ``[lo, hi]`` to 0 in place; return the per-particle sums ``(K,)``."""
    code_sum = np.empty(codes.shape[0], dtype=np.int64)
    _floor_outside_kernel(points, lo.astype(points.dtype), hi.astype(points.dtype), codes, code_sum)
    return code_sum


def _check_points(points_world: np.ndarray) -> np.ndarray:
    p = np.asarray(points_world)
    if p.ndim != 3 or p.shape[2] != 3:
        raise BackendError(f"points_world must be (K, N, 3), got shape {p.shape}", field="points_world")
    return p


class MapLikelihood:
    """A float mixture map (``cimloc.maps.GMM`` / ``HMGM``, or any model with ``score_samples``).

    ``log_likelihood`` uses the model's ``log_likelihood_sum`` when it has one (the
    compiled path of the maps layer), otherwise sums ``score_samples`` over the pixels.

    Parameters
    ----------
    model : object
        Fitted map with ``score_samples(X (M, 3)) -> (M,)`` (log-density, 1/m^3) and
        optionally ``log_likelihood_sum(points (K, N, 3)) -> (K,)`` and ``means_``.
    name : str
        Backend name reported in metrics (``"gmm"``, ``"hmgm"``).
    """

    def __init__(self, model: Any, name: str):
        if not hasattr(model, "score_samples"):
            raise BackendError(f"map model {type(model).__name__} has no score_samples()", field="map")
        self.model = model
        self.name = name
        peak = self._peak_log_density()
        self.eq15_log_unit = float(np.log(PEAK_CURRENT_A) - peak)

    def _peak_log_density(self) -> float:
        means = getattr(self.model, "means_", None)
        if means is None:
            return 0.0
        return float(np.max(self.model.score_samples(np.asarray(means, dtype=np.float64))))

    def log_likelihood_pixels(self, points_world: np.ndarray) -> np.ndarray:
        """Per-pixel log-density ``(K, N)`` (1/m^3) of eq. 12's inner sum."""
        p = _check_points(points_world)
        K, N, _ = p.shape
        return np.asarray(self.model.score_samples(p.reshape(-1, 3)), dtype=np.float64).reshape(K, N)

    def log_likelihood(self, points_world: np.ndarray) -> np.ndarray:
        """Eq. 12 per particle: ``sum_i log p(x_i)`` ``(K,)``."""
        p = _check_points(points_world)
        fn = getattr(self.model, "log_likelihood_sum", None)
        if fn is not None:
            return np.asarray(fn(p), dtype=np.float64)
        return self.log_likelihood_pixels(p).sum(axis=1)


class CimLikelihood:
    """The emulated FG-CIM array through its lookup-table path (eq. 12 and 14 on the chip).

    Parameters
    ----------
    array : cimloc.cim.ProgrammedArray (or any object with ``log_likelihood``)
        ``log_likelihood(points (K, N, 3)) -> (K,)`` in nats, affine in the summed ADC
        codes; ``pixel_log_likelihood`` for the per-pixel terms.
    name : str
        Backend name (default ``"cim"``).
    cim_mode : str
        ``"paper"`` or ``"banked"`` (reported with every result, see :mod:`.pipeline`).

    Coordinates outside the array's mapped box would be clipped by the DACs onto the box's
    faces, where the walls are, and score as if they lay on them: a particle outside the
    room would look good.  The digital front end computes the coordinates before the DACs
    and knows they are out of range, so such a pixel gets the log-ADC's floor code (0)
    without a conversion (``out_of_range="floor"``, the default; ``"clip"`` keeps the
    clipped conversion).

    The chip's frame time, power and energy (:meth:`chip_report`) come from
    :mod:`cimloc.cim.energy`, with the array's mean column current simulated over the
    first frame's actual inputs (up to 8 particles of it, by the direct path).
    """

    def __init__(self, array: Any, name: str = "cim", cim_mode: str | None = None, out_of_range: str = "floor"):
        if out_of_range not in ("floor", "clip"):
            raise BackendError(f"out_of_range = {out_of_range!r}; expected 'floor' or 'clip'", field="out_of_range")
        self.out_of_range = out_of_range
        if not hasattr(array, "log_likelihood"):
            raise BackendError(f"CIM object {type(array).__name__} has no log_likelihood()", field="cim")
        self.array = array
        self.name = name
        self.cim_mode = cim_mode
        # eq. 15 in the paper's unit: the log of the summed column current in amperes,
        # ln I = ln p - ln_density_offset
        self.eq15_log_unit = -float(getattr(array, "ln_density_offset", 0.0))
        self._activity = None
        self._reports: dict = {}
        if hasattr(array, "pixel_log_likelihood"):
            self.log_likelihood_pixels = self._pixels

    def _codes(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-pixel codes ``(K, N)`` (out-of-range pixels floored) and their sums per particle ``(K,)``."""
        codes = self.array.evaluate(p, path="auto", return_codes=True).codes
        m = getattr(self.array, "mapping", None)
        if self.out_of_range != "floor" or m is None:
            return codes, codes.sum(axis=1, dtype=np.int64)
        return codes, floor_outside_codes(p, m.lo_m, m.hi_m, codes)

    def _pixels(self, points_world: np.ndarray) -> np.ndarray:
        p = _check_points(points_world)
        self._record_activity(p)
        if not hasattr(self.array, "evaluate"):
            return np.asarray(self.array.pixel_log_likelihood(p), dtype=np.float64)
        return self._codes(p)[0] * self.array.nats_per_code + self.array.nats_offset

    def _record_activity(self, p: np.ndarray) -> None:
        if self._activity is None and hasattr(self.array, "evaluate"):
            from cimloc.cim.energy import array_activity

            self._activity = array_activity(self.array, p[: min(p.shape[0], 8)])

    def log_likelihood(self, points_world: np.ndarray) -> np.ndarray:
        """Eq. 12 on the chip: the summed log-ADC codes per particle, in nats ``(K,)``."""
        p = _check_points(points_world)
        self._record_activity(p)
        if self.out_of_range != "floor" or not hasattr(self.array, "evaluate"):
            return np.asarray(self.array.log_likelihood(p), dtype=np.float64)
        return self._codes(p)[1] * self.array.nats_per_code + p.shape[1] * self.array.nats_offset

    def energy_report(self, n_particles: int, n_pixels: int):
        """:class:`cimloc.cim.energy.EnergyReport` of one frame of ``n_particles x n_pixels``."""
        from cimloc.cim.energy import estimate_energy

        if self._activity is None:
            raise BackendError("no frame has been evaluated yet; the array's activity is unknown", field="chip_report")
        key = (int(n_particles), int(n_pixels))
        if key not in self._reports:
            self._reports[key] = estimate_energy(self.array.config, self.array.card, self._activity, *key)
        return self._reports[key]

    def chip_report(self, n_particles: int, n_pixels: int) -> dict:
        """Frame time (s), power (W) and energy (J) of the emulated chip for one frame."""
        r = self.energy_report(n_particles, n_pixels)
        return {
            "frame_time_s": float(r.frame_time_s),
            "power_W": float(r.total_power_W),
            "energy_J": float(r.total_energy_J),
            "particles": int(n_particles),
            "pixels": int(n_pixels),
            "cim_mode": self.cim_mode,
        }


def robust_pixel_log_likelihood(ll_pixels: np.ndarray, outlier_fraction: float, volume_m3: float) -> np.ndarray:
    """Per-pixel log of ``(1 - eps) p(x) + eps / V``: the map mixed with a uniform density.

    A pixel on a person walking through the room is explained by the uniform part instead
    of dragging the particle's likelihood to ``-inf``; ``V`` is the volume of the map's
    bounding box (m^3) and ``eps`` the expected fraction of such pixels.
    """
    return np.logaddexp(np.log1p(-outlier_fraction) + ll_pixels, np.log(outlier_fraction / volume_m3))


class RobustLikelihood:
    """Outlier-robust wrapper: sums :func:`robust_pixel_log_likelihood` over the pixels.

    Parameters
    ----------
    base : backend with ``log_likelihood_pixels``
    outlier_fraction : float in (0, 1)
        Share of pixels expected to hit something the map does not hold (default 0.1).
    volume_m3 : float
        Volume over which outliers are spread (the map's bounding box).
    """

    def __init__(self, base: Any, outlier_fraction: float = 0.1, volume_m3: float = 100.0):
        if not hasattr(base, "log_likelihood_pixels"):
            raise BackendError(
                f"backend {getattr(base, 'name', base)!r} has no per-pixel likelihood; the "
                "outlier-robust mixture needs one",
                field="robust",
            )
        if not 0.0 < outlier_fraction < 1.0:
            raise BackendError(f"outlier_fraction = {outlier_fraction!r}; expected in (0, 1)", field="outlier_fraction")
        if not (np.isfinite(volume_m3) and volume_m3 > 0):
            raise BackendError(f"volume_m3 = {volume_m3!r}; expected > 0", field="volume_m3")
        self.base = base
        self.name = f"{base.name}+robust"
        self.eq15_log_unit = base.eq15_log_unit
        self.outlier_fraction = float(outlier_fraction)
        self.volume_m3 = float(volume_m3)

    def log_likelihood_pixels(self, points_world: np.ndarray) -> np.ndarray:
        return robust_pixel_log_likelihood(
            self.base.log_likelihood_pixels(points_world), self.outlier_fraction, self.volume_m3
        )

    def log_likelihood(self, points_world: np.ndarray) -> np.ndarray:
        return self.log_likelihood_pixels(points_world).sum(axis=1)

    def __getattr__(self, item):  # chip_report etc. of the wrapped backend
        if item == "base":
            raise AttributeError(item)
        return getattr(self.base, item)
