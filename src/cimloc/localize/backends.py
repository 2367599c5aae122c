"""Likelihood backends of the filter: the contracts, float maps (gmm, hmgm), the CIM array, a robust wrapper.

Contracts (:class:`typing.Protocol`, checked with ``isinstance`` where a backend is taken):

- :class:`LikelihoodBackend` -- what the particle filter relies on: a ``name``, the
  ``eq15_log_unit`` and ``log_likelihood(points_world: (K, N, 3) float32) -> (K,)``, the
  log-likelihood of eq. 12 of each particle's N projected depth pixels, summed over the
  pixels;
- :class:`PixelBackend` -- a backend that also returns the per-pixel terms ``(K, N)``
  (``log_likelihood_pixels``) and says what its chip costs (``chip_report``, ``None``
  without a chip model); every backend here is one, and :class:`RobustLikelihood`, the
  outlier-robust mixture with a uniform density for dynamic scenes, wraps any of them.

``eq15_log_unit`` is the log of the unit in which eq. 15's model score is measured
relative to the backend's own (see :func:`cimloc.localize.weighting.inverse_model_score_weights`):
the paper measures the likelihood as the array's summed column current in amperes, so the
float maps report their density in amperes of a chip whose peak column current is the
device card's ``i0_A`` (:func:`cimloc.localize.weighting.float_map_log_unit`), which keeps
every model score positive as in the paper; the CIM backend's unit is its array's own
(TIA and the columns' reference current).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from cimloc.errors import InputError
from cimloc.localize.weighting import float_map_log_unit
from cimloc.maps.contract import DensityMap

if TYPE_CHECKING:
    from cimloc.cim.energy import EnergyReport
    from cimloc.cim.programmed import ProgrammedArray


class BackendError(InputError):
    """A backend that cannot do what was asked (unknown name, no per-pixel terms, bad points)."""


@runtime_checkable
class LikelihoodBackend(Protocol):
    """What the particle filter needs from a likelihood: ``(K, N, 3) -> (K,)``."""

    name: str
    eq15_log_unit: float

    def log_likelihood(self, points_world: np.ndarray) -> np.ndarray:
        """Eq. 12 per particle: the log-likelihood of its N pixels, summed, ``(K,)`` float64."""
        ...


@runtime_checkable
class PixelBackend(LikelihoodBackend, Protocol):
    """A likelihood backend with per-pixel terms and a (possibly absent) chip cost model."""

    cim_mode: str | None

    def log_likelihood_pixels(self, points_world: np.ndarray) -> np.ndarray:
        """The per-pixel terms ``(K, N)`` whose sum over the pixels is :meth:`log_likelihood`."""
        ...

    def chip_report(self, n_particles: int, n_pixels: int) -> dict | None:
        """Frame time, power and energy of the chip for one frame, or ``None`` without a chip model."""
        ...


@runtime_checkable
class CompiledBackend(LikelihoodBackend, Protocol):
    """A backend whose per-particle likelihood the filter can call from compiled code.

    ``compiled_log_likelihood()`` returns ``(like, params)`` or ``None`` (not available now:
    the filter then calls :meth:`log_likelihood`).  ``like`` is a numba function
    ``like(rows (G, 3N) float32, scratch (N,) int64, loglik (G,), nonfinite (G,), *params)``
    that writes the entries of :meth:`log_likelihood` of G particles bit for bit (each row a
    particle's N world points interleaved) and their counts of non-finite points
    (:func:`cimloc.localize.measure.project_log_likelihood`).
    """

    def compiled_log_likelihood(self) -> tuple | None: ...


def _check_points(points_world: np.ndarray) -> np.ndarray:
    p = np.asarray(points_world)
    if p.ndim != 3 or p.shape[2] != 3:
        raise BackendError(f"points_world must be (K, N, 3), got shape {p.shape}", field="points_world")
    return p


class MapLikelihood:
    """A float mixture map (``cimloc.maps.GMM`` / ``HMGM``, or any :class:`~cimloc.maps.contract.DensityMap`).

    ``log_likelihood`` is the map's compiled ``log_likelihood_sum``; the per-pixel terms
    are its ``score_samples``.

    Parameters
    ----------
    model : DensityMap
        Fitted map: ``score_samples(X (M, 3)) -> (M,)`` (log-density, 1/m^3),
        ``log_likelihood_sum(points (K, N, 3)) -> (K,)`` and ``means_``.
    name : str
        Backend name reported in metrics (``"gmm"``, ``"hmgm"``).
    """

    cim_mode = None

    def __init__(self, model: DensityMap, name: str):
        if not isinstance(model, DensityMap):
            raise BackendError(
                f"map model {type(model).__name__} is not a fitted density map (score_samples, "
                "log_likelihood_sum, means_)",
                field="map",
            )
        self.model = model
        self.name = name
        peak = float(np.max(model.score_samples(np.asarray(model.means_, dtype=np.float64))))
        self.eq15_log_unit = float_map_log_unit(peak)

    def log_likelihood_pixels(self, points_world: np.ndarray) -> np.ndarray:
        """Per-pixel log-density ``(K, N)`` (1/m^3) of eq. 12's inner sum."""
        p = _check_points(points_world)
        K, N, _ = p.shape
        return np.asarray(self.model.score_samples(p.reshape(-1, 3)), dtype=np.float64).reshape(K, N)

    def log_likelihood(self, points_world: np.ndarray) -> np.ndarray:
        """Eq. 12 per particle: ``sum_i log p(x_i)`` ``(K,)``."""
        return np.asarray(self.model.log_likelihood_sum(_check_points(points_world)), dtype=np.float64)

    def chip_report(self, n_particles: int, n_pixels: int) -> None:
        """A float map has no chip: ``None``."""
        return None


class CimLikelihood:
    """The emulated FG-CIM array through its lookup-table path (eq. 12 and 14 on the chip).

    Parameters
    ----------
    array : cimloc.cim.ProgrammedArray
        Evaluated by ``log_likelihood`` / ``pixel_log_likelihood`` (nats, affine in the
        summed ADC codes) under the out-of-range policy ``out_of_range``.
    name : str
        Backend name (default ``"cim"``).
    cim_mode : str
        ``"paper"`` or ``"banked"`` (reported with every result, see :mod:`.pipeline`).
    out_of_range : str
        ``"floor"`` (default: pixels outside the array's mapped box get the log-ADC's floor
        code) or ``"clip"`` (the DACs' clipped conversion); see :mod:`cimloc.cim.evaluation`.
    floor_margin_m : float
        Under ``"floor"``, only pixels farther than this outside the mapped box get the floor
        code; nearer ones keep the DACs' clipped conversion (default 0: the box itself).  The
        box is the map cloud's own, so a room's walls are its faces and the depth noise puts
        about half of each wall's pixels just outside it: floored, they drag every particle
        inwards (:func:`cimloc.localize.pipeline.floor_margin_m` sizes the margin from the
        map's widths).

    The chip's frame time, power and energy (:meth:`chip_report`) come from
    :mod:`cimloc.cim.energy`, with the array's mean column current simulated over the
    first frame's actual inputs (up to 8 particles of it, by the direct path).
    """

    def __init__(
        self,
        array: ProgrammedArray,
        name: str = "cim",
        cim_mode: str | None = None,
        out_of_range: str = "floor",
        floor_margin_m: float = 0.0,
    ):
        from cimloc.cim import OUT_OF_RANGE, ProgrammedArray

        if out_of_range not in OUT_OF_RANGE:
            raise BackendError(f"out_of_range = {out_of_range!r}; expected one of {OUT_OF_RANGE}", field="out_of_range")
        if not (np.isfinite(floor_margin_m) and floor_margin_m >= 0):
            raise BackendError(f"floor_margin_m = {floor_margin_m!r}; expected a length >= 0 m", field="floor_margin_m")
        self.floor_margin_m = float(floor_margin_m)
        if not isinstance(array, ProgrammedArray):
            raise BackendError(f"CIM object {type(array).__name__} is not a ProgrammedArray", field="cim")
        self.out_of_range = out_of_range
        self.array = array
        self.name = name
        self.cim_mode = cim_mode
        # eq. 15 in the paper's unit: the log of the summed column current in amperes,
        # ln I = ln p - ln_density_offset
        self.eq15_log_unit = -float(array.ln_density_offset)
        self._activity = None
        self._reports: dict = {}
        self._compiled: tuple | bool | None = None

    def _record_activity(self, p: np.ndarray) -> None:
        if self._activity is None:
            from cimloc.cim.energy import array_activity

            self._activity = array_activity(self.array, p[: min(p.shape[0], 8)])

    def _floors_beyond_margin(self) -> bool:
        return self.out_of_range == "floor" and self.floor_margin_m > 0

    def _floor_box(self, dtype) -> tuple[np.ndarray, np.ndarray]:
        """The box beyond which a pixel gets the floor code: the mapped box grown by the margin."""
        m = self.array.mapping
        lo, hi = np.asarray(m.lo_m, dtype=np.float64), np.asarray(m.hi_m, dtype=np.float64)
        return (lo - self.floor_margin_m).astype(dtype), (hi + self.floor_margin_m).astype(dtype)

    def _codes_with_margin(self, p: np.ndarray) -> np.ndarray:
        """Per-pixel ADC codes ``(K, N)``: the clipped conversion, the floor code 0 beyond the grown box."""
        codes = self.array.evaluate(p, path="auto", return_codes=True, out_of_range="clip").codes
        lo, hi = self._floor_box(p.dtype)
        return np.where(((p < lo) | (p > hi)).any(axis=-1), 0, codes).astype(np.int64)

    def log_likelihood_pixels(self, points_world: np.ndarray) -> np.ndarray:
        """Per-pixel log-likelihood ``(K, N)`` in nats from the ADC codes."""
        p = _check_points(points_world)
        self._record_activity(p)
        if self._floors_beyond_margin():
            return self._codes_with_margin(p) * self.array.nats_per_code + self.array.nats_offset
        return self.array.pixel_log_likelihood(p, path="auto", out_of_range=self.out_of_range)

    def log_likelihood(self, points_world: np.ndarray) -> np.ndarray:
        """Eq. 12 on the chip: the summed log-ADC codes per particle, in nats ``(K,)``."""
        p = _check_points(points_world)
        self._record_activity(p)
        if self._floors_beyond_margin():  # the array's own affine map of the code sum
            return (
                self._codes_with_margin(p).sum(axis=1) * self.array.nats_per_code + p.shape[1] * self.array.nats_offset
            )
        return self.array.log_likelihood(p, path="auto", out_of_range=self.out_of_range)

    def compiled_log_likelihood(self) -> tuple | None:
        """The table path's per-particle kernel and its parameters (:class:`CompiledBackend`).

        ``None`` before the first frame (the chip's activity is simulated on it through
        :meth:`log_likelihood`), with read noise (``noise.enabled``), for DACs beyond the tables'
        resolution and when the tables of all banks do not fit in the memory cap.
        """
        if self._activity is None or self.array.read_noise:  # the tables hold noiseless codes
            return None
        if self._compiled is None:
            from cimloc.cim.table_kernels import lookup_log_likelihood_nb

            params = self.array.lookup.kernel_params(floor=self.out_of_range == "floor")
            if params is None:
                self._compiled = False
            else:
                if self._floors_beyond_margin():  # (..., floor, box lo, box hi, sentinel): the grown box
                    params = (*params[:-3], *self._floor_box(np.float32), params[-1])
                a, b = self.array.nats_per_code, self.array.nats_offset
                self._compiled = (lookup_log_likelihood_nb, (*params, float(a), float(b)))
        return self._compiled or None

    def energy_report(self, n_particles: int, n_pixels: int) -> EnergyReport:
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
        from cimloc.cim.energy import estimate_energy, paper_calibrated_counterpart

        r = self.energy_report(n_particles, n_pixels)
        cal = estimate_energy(
            paper_calibrated_counterpart(self.array.config), self.array.card, self._activity, n_particles, n_pixels
        )
        return {
            **r.brief(),
            "particles": int(n_particles),
            "pixels": int(n_pixels),
            "cim_mode": self.cim_mode,
            "ratio_vs_digital": float(r.ratio_vs_digital),
            "ratio_vs_digital_arith": float(r.ratio_vs_digital_arith),
            "preset": self.array.config.name,
            "from_paper": sorted(r.from_paper),
            "paper_calibrated": cal.brief(),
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
    base : PixelBackend
        The wrapped backend; its name, eq. 15 unit, CIM mode and chip report are this one's.
    outlier_fraction : float in (0, 1)
        Share of pixels expected to hit something the map does not hold (default 0.1).
    volume_m3 : float
        Volume over which outliers are spread (the map's bounding box).
    """

    def __init__(self, base: PixelBackend, outlier_fraction: float = 0.1, volume_m3: float = 100.0):
        if not isinstance(base, PixelBackend):
            raise BackendError(
                f"backend {type(base).__name__} has no per-pixel likelihood; the outlier-robust mixture needs one",
                field="robust",
            )
        if not 0.0 < outlier_fraction < 1.0:
            raise BackendError(f"outlier_fraction = {outlier_fraction!r}; expected in (0, 1)", field="outlier_fraction")
        if not (np.isfinite(volume_m3) and volume_m3 > 0):
            raise BackendError(f"volume_m3 = {volume_m3!r}; expected > 0", field="volume_m3")
        self.base = base
        self.name = f"{base.name}+robust"
        self.eq15_log_unit = base.eq15_log_unit
        self.cim_mode = base.cim_mode
        self.outlier_fraction = float(outlier_fraction)
        self.volume_m3 = float(volume_m3)

    def log_likelihood_pixels(self, points_world: np.ndarray) -> np.ndarray:
        return robust_pixel_log_likelihood(
            self.base.log_likelihood_pixels(points_world), self.outlier_fraction, self.volume_m3
        )

    def log_likelihood(self, points_world: np.ndarray) -> np.ndarray:
        return self.log_likelihood_pixels(points_world).sum(axis=1)

    def chip_report(self, n_particles: int, n_pixels: int) -> dict | None:
        """The wrapped backend's chip report (the mixture with the uniform density is digital)."""
        return self.base.chip_report(n_particles, n_pixels)
