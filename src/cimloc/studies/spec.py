"""A sweep specification and its expansion into cells with stable ids and their own seeds.

A :class:`Sweep` names a kind of study (``precision``, ``variability``, ...), a grid of
parameters (their cartesian product), a number of trials, the scenes and the
localization modes, the settings shared by every cell, and a base seed.  It expands to
:class:`Cell` objects.  A cell's id is a hash of everything that defines it, so the same
cell has the same id (and the same result file) in every run, whatever the order of the
grid; its seeds are drawn from ``numpy.random.SeedSequence(base_seed, spawn_key=...)``
keyed by that id, so the same cell always gets the same numbers.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cimloc.localize.config import MODES
from cimloc.studies.errors import StudyError

Scalar = int | float | str | bool


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def _check_scalar(name: str, value: Any) -> Scalar:
    if isinstance(value, (np.integer,)):
        value = int(value)
    elif isinstance(value, (np.floating,)):
        value = float(value)
    if not isinstance(value, (int, float, str, bool)):
        raise StudyError(
            f"value {value!r} of type {type(value).__name__} is not a JSON scalar (expected int, float, str or bool)",
            field=name,
        )
    if isinstance(value, float) and not np.isfinite(value):
        raise StudyError(f"value {value!r} is not finite", field=name)
    return value


def _seed_from_key(base_seed: int, key: str) -> int:
    """A 63-bit seed from ``SeedSequence(base_seed, spawn_key=<words of sha256(key)>)``."""
    digest = hashlib.sha256(key.encode()).digest()
    words = tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))
    ss = np.random.SeedSequence(int(base_seed), spawn_key=words)
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


@dataclass(frozen=True)
class Cell:
    """One task of a sweep: one point of the grid, on one scene, in one mode, one trial.

    Attributes
    ----------
    kind : str
        The sweep kind whose cell function computes it.
    params : dict
        The grid values of this cell (``{"param": "dac", "bits": 8}``).
    scene, mode : str
        The scene spec (``synthetic``, ``scene03`` or a dataset path) and ``local``/``global``.
    trial : int
        Trial index, 0-based.
    settings : dict
        Settings shared by every cell of the sweep (frames, particles, pixels, ...).
    id : str
        16 hex digits of ``sha256`` of the canonical JSON of all of the above.
    seed : int
        The cell's own seed (keyed by ``id``): different for every cell.
    trial_seed : int
        Seed keyed by ``(scene, mode, trial)`` only: the same for every grid point of a trial,
        for common random numbers (the filter's noise draws are then the same whatever the
        bit width or sigma, so the sweep compares like with like).
    """

    kind: str
    params: dict[str, Scalar]
    scene: str
    mode: str
    trial: int
    settings: dict[str, Any]
    id: str
    seed: int
    trial_seed: int

    def rng(self) -> np.random.Generator:
        """A fresh generator from the cell's own seed."""
        return np.random.default_rng(self.seed)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Sweep:
    """A sweep: kind, grid (cartesian product), trials, scenes, modes, shared settings, base seed."""

    kind: str
    grid: dict[str, tuple[Scalar, ...]]
    trials: int = 1
    scenes: tuple[str, ...] = ("synthetic",)
    modes: tuple[str, ...] = ("local",)
    settings: dict[str, Any] = field(default_factory=dict)
    base_seed: int = 0

    def __post_init__(self):
        if not self.kind or not isinstance(self.kind, str):
            raise StudyError(f"kind {self.kind!r} is not a name", field="kind")
        grid = {}
        for name, values in dict(self.grid).items():
            values = tuple(values) if isinstance(values, (list, tuple)) else (values,)
            if not values:
                raise StudyError("empty list of values", field=name)
            checked = tuple(_check_scalar(name, v) for v in values)
            if len(set(map(_canonical, checked))) != len(checked):
                raise StudyError(f"repeated values in {list(checked)}", field=name)
            grid[str(name)] = checked
        object.__setattr__(self, "grid", grid)
        if not isinstance(self.trials, (int, np.integer)) or self.trials < 1:
            raise StudyError(f"{self.trials!r} is not a positive number of trials", field="trials")
        object.__setattr__(self, "trials", int(self.trials))
        scenes = tuple(str(s) for s in self.scenes)
        if not scenes or len(set(scenes)) != len(scenes):
            raise StudyError(f"need one or more distinct scenes, got {list(scenes)}", field="scenes")
        object.__setattr__(self, "scenes", scenes)
        modes = tuple(str(m) for m in self.modes)
        bad = [m for m in modes if m not in MODES]
        if not modes or bad or len(set(modes)) != len(modes):
            raise StudyError(f"modes {list(modes)}: expected distinct values from {list(MODES)}", field="modes")
        object.__setattr__(self, "modes", modes)
        try:
            _canonical(self.settings)
        except TypeError as exc:
            raise StudyError(f"settings are not JSON-serialisable ({exc})", field="settings") from None
        object.__setattr__(self, "base_seed", int(self.base_seed))

    def to_dict(self) -> dict[str, Any]:
        """The specification as plain JSON data (what the manifest stores)."""
        return {
            "kind": self.kind,
            "grid": {k: list(v) for k, v in self.grid.items()},
            "trials": self.trials,
            "scenes": list(self.scenes),
            "modes": list(self.modes),
            "settings": dict(self.settings),
            "base_seed": self.base_seed,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Sweep:
        missing = [k for k in ("kind", "grid") if k not in d]
        if missing:
            raise StudyError(f"sweep specification lacks {missing}", field=missing[0])
        return cls(
            kind=d["kind"],
            grid={k: tuple(v) for k, v in d["grid"].items()},
            trials=d.get("trials", 1),
            scenes=tuple(d.get("scenes", ("synthetic",))),
            modes=tuple(d.get("modes", ("local",))),
            settings=d.get("settings", {}),
            base_seed=d.get("base_seed", 0),
        )

    def param_is_text(self, name: str) -> bool:
        """Whether grid parameter ``name`` holds any string (its result column is then text)."""
        return any(isinstance(v, str) for v in self.grid[name])

    def cells(self) -> list[Cell]:
        """Expand to cells: scenes x modes x grid (in the given order) x trials."""
        names = list(self.grid)
        out = []
        for scene, mode in itertools.product(self.scenes, self.modes):
            for values in itertools.product(*(self.grid[n] for n in names)):
                params = dict(zip(names, values))
                for trial in range(self.trials):
                    out.append(make_cell(self.kind, params, scene, mode, trial, self.settings, self.base_seed))
        return out


def resolved_defaults(settings: dict[str, Any], defaults: Mapping[str, Any]) -> dict[str, Any]:
    """The values a kind's cells take from its ``defaults`` because ``settings`` lack them (name-sorted).

    They change numbers without being part of the cell id, so a results folder records
    them and a resumed sweep is checked against them (:meth:`cimloc.studies.store.ResultStore.open`).
    """
    out = {k: defaults[k] for k in sorted(defaults) if k not in settings}
    try:
        return json.loads(_canonical(out))
    except TypeError as exc:
        raise StudyError(f"defaults are not JSON-serialisable ({exc})", field="defaults") from None


def make_cell(
    kind: str, params: dict[str, Scalar], scene: str, mode: str, trial: int, settings: dict[str, Any], base_seed: int
) -> Cell:
    """Build one cell, computing its stable id and its two seeds."""
    ident = {"kind": kind, "params": params, "scene": scene, "mode": mode, "trial": int(trial), "settings": settings}
    cell_id = hashlib.sha256(_canonical(ident).encode()).hexdigest()[:16]
    seed = _seed_from_key(base_seed, "cell:" + cell_id)
    trial_seed = _seed_from_key(base_seed, "trial:" + _canonical([kind, scene, mode, int(trial)]))
    return Cell(
        kind=kind,
        params=dict(params),
        scene=scene,
        mode=mode,
        trial=int(trial),
        settings=dict(settings),
        id=cell_id,
        seed=seed,
        trial_seed=trial_seed,
    )
