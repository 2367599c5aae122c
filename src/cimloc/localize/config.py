"""Configuration of the particle filter, grouped by concern and validated where each field is declared.

:class:`FilterConfig` holds five small frozen groups: :class:`PixelConfig` (pixels per frame
and the pixel budget of large sets), :class:`WeightingConfig` (Bayesian or eq. 15 weights,
temperature, adaptive tempering), :class:`ResamplingConfig` (resampler, ESS trigger,
roughening), :class:`KLDConfig` (Fox's adaptive particle count) and :class:`RecoveryConfig`
(random injection when lost) and :class:`HandoverConfig` (global localization's hand-over
to tracking once it has converged).  Each group checks its own fields on construction; a bad value
raises :class:`FilterError` naming the field as ``"group.field"`` (``"kld.n_min"``), as
:class:`~cimloc.cim.config.CimConfig` does for the array.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from cimloc.errors import InputError
from cimloc.fields import check_choice, check_flag, check_int, check_number

#: Localization modes of the paper's Sec. IV: ``local`` (tracking from a known start pose) and ``global``
#: (from no pose; :class:`cimloc.localize.run.RunSettings` checks a run's mode against them).
MODES = ("local", "global")
#: Weight update rules (:mod:`cimloc.localize.weighting`).
WEIGHTINGS = ("bayesian", "eq15")
#: Resampling schemes, the keys of :data:`cimloc.localize.resampling.RESAMPLERS` (here so that
#: the settings and the CLI's choices do not import the resamplers' compiled kernels).
RESAMPLING_METHODS = ("systematic", "stratified", "multinomial", "residual")


class FilterError(InputError):
    """Bad filter configuration or a filter used before it was initialized."""


_int = partial(check_int, FilterError)
_num = partial(check_number, FilterError)
_flag = partial(check_flag, FilterError)
_choice = partial(check_choice, FilterError)


@dataclass(frozen=True)
class PixelConfig:
    """How many depth pixels each frame draws.

    Attributes
    ----------
    per_frame : int
        Depth pixels drawn per frame (default 256).
    budget : int or None
        With a large particle count, draw only ``budget // K`` pixels (at least
        ``minimum``, at most ``per_frame``): global localization starts with many
        particles and few pixels and ends with few particles and all ``per_frame``.
        None = always ``per_frame``.
    minimum : int
        Lower limit of the pixel count under ``budget``.
    """

    per_frame: int = 256
    budget: int | None = None
    minimum: int = 32

    def __post_init__(self):
        s = "pixels"
        _int(s, "per_frame", self.per_frame, 1)
        if self.budget is not None:
            _int(s, "budget", self.budget, 1)
        _int(s, "minimum", self.minimum, 1)

    def for_particles(self, n_particles: int) -> int:
        """Pixels to draw this frame for ``n_particles`` particles (see ``budget``)."""
        if self.budget is None:
            return int(self.per_frame)
        return int(np.clip(self.budget // max(n_particles, 1), min(self.minimum, self.per_frame), self.per_frame))


@dataclass(frozen=True)
class WeightingConfig:
    """How a frame's log-likelihoods become weights (eq. 4b).

    Attributes
    ----------
    rule : {"bayesian", "eq15"}
        ``"bayesian"``: ``w ∝ w_prev exp(loglik / T)``; ``"eq15"``: the paper's eq. 15,
        ``w ∝ w_prev / MS``.  Default ``"bayesian"``: it localizes better (see the report).
    independent_pixels : float
        Bayesian temperature ``T = max(1, n_pixels / independent_pixels)``: the number of
        pixels whose errors are treated as independent (neighbouring depth pixels and
        model errors are strongly correlated; the untempered product is overconfident).
    min_ess_fraction : float or None
        Adaptive tempering (Bayesian rule): raise the temperature above
        :meth:`temperature` until the ESS after the update is at least this fraction of K
        (:func:`~cimloc.localize.tempering.adaptive_temperature`); None = off.  Global
        localization needs it (0.1 there).
    """

    rule: str = "bayesian"
    independent_pixels: float = 32.0
    min_ess_fraction: float | None = None

    def __post_init__(self):
        s = "weighting"
        _choice(s, "rule", self.rule, WEIGHTINGS)
        _num(s, "independent_pixels", self.independent_pixels, 0.0, lo_open=True)
        if self.min_ess_fraction is not None:
            _num(s, "min_ess_fraction", self.min_ess_fraction, 0.0, 1.0, lo_open=True)

    def temperature(self, n_pixels: int) -> float:
        """Bayesian temperature for ``n_pixels`` pixels: ``max(1, n_pixels / independent_pixels)``."""
        return max(1.0, n_pixels / self.independent_pixels)


@dataclass(frozen=True)
class ResamplingConfig:
    """When and how the particle set is resampled (without KLD).

    Attributes
    ----------
    method : str
        ``"systematic"`` (default, low variance), ``"stratified"``, ``"multinomial"``, ``"residual"``.
    ess_fraction : float
        Resample when ``ESS < ess_fraction * K``; 1.0 resamples every frame as the paper does.
    roughening : float
        Gordon's roughening constant ``k`` applied after each resampling (0 = off; global
        localization uses 0.2).
    """

    method: str = "systematic"
    ess_fraction: float = 0.5
    roughening: float = 0.0

    def __post_init__(self):
        s = "resampling"
        _choice(s, "method", self.method, RESAMPLING_METHODS)
        _num(s, "ess_fraction", self.ess_fraction, 0.0, 1.0, lo_open=True)
        _num(s, "roughening", self.roughening, 0.0)


@dataclass(frozen=True)
class KLDConfig:
    """Fox's KLD-adaptive particle count, applied when resampling (low-variance draws).

    Attributes
    ----------
    enabled : bool
        Adapt the count (otherwise K stays fixed).
    epsilon, delta : float
        KLD error bound and confidence (``0 < delta < 1``).
    bin_m, bin_rad : float
        Histogram bins: metres for x, y, z and radians for roll, pitch, yaw.
    n_min, n_max : int
        Limits of the adaptive count, ``1 <= n_min <= n_max``.
    """

    enabled: bool = False
    epsilon: float = 0.05
    delta: float = 0.01
    bin_m: float = 0.1
    bin_rad: float = float(np.deg2rad(10.0))
    n_min: int = 100
    n_max: int = 50000

    def __post_init__(self):
        s = "kld"
        _flag(s, "enabled", self.enabled)
        _num(s, "epsilon", self.epsilon, 0.0, lo_open=True)
        _num(s, "delta", self.delta, 0.0, 1.0, lo_open=True)
        if not self.delta < 1:
            raise FilterError(f"expected a value < 1, got {self.delta}", field="kld.delta")
        _num(s, "bin_m", self.bin_m, 0.0, lo_open=True)
        _num(s, "bin_rad", self.bin_rad, 0.0, lo_open=True)
        _int(s, "n_min", self.n_min, 1)
        _int(s, "n_max", self.n_max, 1)
        if self.n_min > self.n_max:
            raise FilterError(f"expected n_min <= n_max, got {self.n_min} > {self.n_max}", field="kld.n_min")

    @property
    def bins(self) -> np.ndarray:
        """Bin sizes of x, y, z (m) and roll, pitch, yaw (rad), ``(6,)``."""
        return np.array([self.bin_m] * 3 + [self.bin_rad] * 3)


@dataclass(frozen=True)
class RecoveryConfig:
    """Random particle injection when the filter is lost (Augmented MCL, :mod:`.recovery`).

    Attributes
    ----------
    enabled : bool
        Inject (needs an injector, usually the global initializer).
    alpha_slow, alpha_fast : float
        Rates of the slow and fast likelihood averages, ``0 < alpha_slow < alpha_fast <= 1``.
    """

    enabled: bool = False
    alpha_slow: float = 0.01
    alpha_fast: float = 0.3

    def __post_init__(self):
        s = "recovery"
        _flag(s, "enabled", self.enabled)
        _num(s, "alpha_slow", self.alpha_slow, 0.0, 1.0, lo_open=True)
        _num(s, "alpha_fast", self.alpha_fast, 0.0, 1.0, lo_open=True)
        if not self.alpha_slow < self.alpha_fast:
            raise FilterError(
                f"expected alpha_slow < alpha_fast, got {self.alpha_slow} >= {self.alpha_fast}",
                field="recovery.alpha_slow",
            )


@dataclass(frozen=True)
class HandoverConfig:
    """Global localization's hand-over to tracking, once the particle set has converged.

    While the set spans the map the filter searches (the random walk: the mean is no pose
    yet, so no velocity can be taken from it; adaptive tempering; roughening).  Once the
    standard deviations of its positions and of its rotations are both below
    ``spread_fraction`` of the initial set's (a scale of the map's free space and of the yaw
    prior) on ``frames`` frames in a row (a compact wrong mode must keep explaining new
    frames), it tracks as local mode does: the adaptive constant-velocity model takes over
    from that set (with odometry, on its increments: :func:`~cimloc.localize.motion.make_motion`),
    tempering and roughening stop, the KLD count stays.

    Attributes
    ----------
    enabled : bool
        Hand over (default off; on in :meth:`FilterConfig.for_global`).
    spread_fraction : float
        Spread of the converged set per initial spread, in (0, 1] (default 0.05).
    frames : int
        Consecutive frames the set must pass the spread test on, at least 1 (default 3).
    """

    enabled: bool = False
    spread_fraction: float = 0.05
    frames: int = 3

    def __post_init__(self):
        s = "handover"
        _flag(s, "enabled", self.enabled)
        _num(s, "spread_fraction", self.spread_fraction, 0.0, 1.0, lo_open=True)
        _int(s, "frames", self.frames, 1)


_GROUPS = {
    "pixels": PixelConfig,
    "weighting": WeightingConfig,
    "resampling": ResamplingConfig,
    "kld": KLDConfig,
    "recovery": RecoveryConfig,
    "handover": HandoverConfig,
}


@dataclass(frozen=True)
class FilterConfig:
    """Hyper-parameters of :class:`ParticleFilter`, one group per concern.

    ``FilterConfig.local(n_pixels)`` and ``FilterConfig.for_global(n_particles, n_pixels)``
    build the two usual settings; :meth:`with_overrides` changes single fields by dotted
    name (``{"kld.n_min": 50}``); :meth:`to_dict` / :meth:`from_dict` give the nested form
    written to ``metrics.json``.  Every field is checked by its group; a bad value raises
    :class:`FilterError` naming the field (``"kld.n_min"``).

    Attributes
    ----------
    pixels : PixelConfig
        Pixels per frame and the pixel budget of large particle sets.
    weighting : WeightingConfig
        Bayesian or eq. 15 weights, temperature, adaptive tempering.
    resampling : ResamplingConfig
        Resampler, ESS trigger, roughening.
    kld : KLDConfig
        KLD-adaptive particle count.
    recovery : RecoveryConfig
        Random particle injection.
    handover : HandoverConfig
        Global localization's hand-over to tracking once converged.
    """

    pixels: PixelConfig = field(default_factory=PixelConfig)
    weighting: WeightingConfig = field(default_factory=WeightingConfig)
    resampling: ResamplingConfig = field(default_factory=ResamplingConfig)
    kld: KLDConfig = field(default_factory=KLDConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    handover: HandoverConfig = field(default_factory=HandoverConfig)

    def __post_init__(self):
        for name, cls in _GROUPS.items():
            if not isinstance(getattr(self, name), cls):
                raise FilterError(f"expected a {cls.__name__}, got {getattr(self, name)!r}", field=name)

    @classmethod
    def local(
        cls,
        n_pixels: int = 256,
        *,
        weighting: str = "bayesian",
        resampler: str = "systematic",
        kld: bool = False,
        recovery: bool = False,
    ) -> FilterConfig:
        """Settings of local tracking: ``n_pixels`` pixels per frame, the other groups at their defaults."""
        return cls(
            pixels=PixelConfig(per_frame=n_pixels),
            weighting=WeightingConfig(rule=weighting),
            resampling=ResamplingConfig(method=resampler),
            kld=KLDConfig(enabled=kld),
            recovery=RecoveryConfig(enabled=recovery),
        )

    @classmethod
    def for_global(
        cls,
        n_particles: int,
        n_pixels: int = 256,
        *,
        weighting: str = "bayesian",
        resampler: str = "systematic",
        recovery: bool = False,
    ) -> FilterConfig:
        """Settings of global localization from ``n_particles`` spread over the map.

        KLD-adaptive count (at most the initial one, at least 100), a pixel budget of
        ``n_pixels // 8`` pixels per particle at the start (so the first frames cost what
        ``n_particles / 8`` fully measured particles cost, and the pixel count grows back to
        ``n_pixels`` as the set shrinks), adaptive tempering to an ESS of 10 % and
        roughening ``k = 0.2``, and the hand-over to tracking once the set has converged
        (:class:`HandoverConfig`).
        """
        _int("pixels", "per_frame", n_pixels, 1)
        _int("kld", "n_max", n_particles, 1)
        K = int(n_particles)
        return cls(
            pixels=PixelConfig(per_frame=n_pixels, budget=max(16, n_pixels // 8) * K, minimum=16),
            weighting=WeightingConfig(rule=weighting, min_ess_fraction=0.1),
            resampling=ResamplingConfig(method=resampler, roughening=0.2),
            kld=KLDConfig(enabled=True, n_min=min(100, K), n_max=K),
            recovery=RecoveryConfig(enabled=recovery),
            handover=HandoverConfig(enabled=True),
        )

    def tracking(self) -> FilterConfig:
        """The settings after the hand-over: no adaptive tempering, no roughening, the rest unchanged."""
        w, r = dataclasses.replace(self.weighting, min_ess_fraction=None), self.resampling
        return dataclasses.replace(self, weighting=w, resampling=dataclasses.replace(r, roughening=0.0))

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The nested plain form: ``{"pixels": {"per_frame": 256, ...}, "kld": {...}, ...}``."""
        return {name: dataclasses.asdict(getattr(self, name)) for name in _GROUPS}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FilterConfig:
        """Inverse of :meth:`to_dict`; missing groups and fields take their defaults."""
        if not isinstance(data, dict):
            raise FilterError(f"expected a table of groups {sorted(_GROUPS)}, got {data!r}", field="filter")
        unknown = sorted(set(data) - set(_GROUPS))
        if unknown:
            raise FilterError(f"unknown groups {unknown}; known: {sorted(_GROUPS)}", field=unknown[0])
        groups = {}
        for name, sub in data.items():
            group = _GROUPS[name]
            known = {f.name for f in dataclasses.fields(group)}
            if not isinstance(sub, dict):
                raise FilterError(f"expected a table of fields {sorted(known)}, got {sub!r}", field=name)
            bad = sorted(set(sub) - known)
            if bad:
                raise FilterError(f"no such field (known: {sorted(known)})", field=f"{name}.{bad[0]}")
            groups[name] = group(**sub)
        return cls(**groups)

    def with_overrides(self, overrides: dict[str, Any]) -> FilterConfig:
        """A copy with fields replaced; keys are dotted ``"group.field"`` (``"kld.n_min"``)."""
        d = self.to_dict()
        for key, value in overrides.items():
            group, _, name = key.partition(".")
            if group not in d or not name:
                raise FilterError(f"expected 'group.field' with a group in {sorted(_GROUPS)}", field=key)
            if name not in d[group]:
                raise FilterError(f"no such field (known: {sorted(d[group])})", field=key)
            d[group][name] = value
        return FilterConfig.from_dict(d)


__all__ = [
    "MODES",
    "WEIGHTINGS",
    "RESAMPLING_METHODS",
    "FilterError",
    "PixelConfig",
    "WeightingConfig",
    "ResamplingConfig",
    "KLDConfig",
    "RecoveryConfig",
    "HandoverConfig",
    "FilterConfig",
]
