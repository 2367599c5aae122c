"""Shared fixtures: the shared data folder (real RGB-D Scenes v2 and TUM files), a small sweep and a small
banked CIM array."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("CIMLOC_NO_PROGRESS", "1")


@pytest.fixture(scope="session")
def shared_data():
    """Path of ``../shared/data``; fails (not skips) with a clear message when missing."""
    from cimloc.errors import InputError
    from cimloc.paths import shared_data_dir

    try:
        return shared_data_dir()
    except InputError as exc:
        pytest.fail(f"the shared test data is required: {exc}")


@pytest.fixture(scope="session")
def scene03_ply(shared_data):
    return shared_data / "rgbd-scenes-v2" / "03_ascii.ply"


@pytest.fixture(scope="session")
def scene03_pose(shared_data):
    return shared_data / "rgbd-scenes-v2" / "03.pose"


@pytest.fixture
def kmeans_sweep():
    """A factory of small ``kmeans-check`` sweeps (no scene, no cluster): ``kmeans_sweep(**overrides)``."""
    from cimloc.studies import Sweep

    def make(**kw):
        base = dict(
            kind="kmeans-check",
            grid={"k": (2, 4)},
            trials=2,
            scenes=("none",),
            settings={"n_points": 2000, "true_k": 4, "rounds": 1},
        )
        base.update(kw)
        return Sweep(**base)

    return make


@pytest.fixture(scope="session")
def small_banked_array():
    """Factory: ``make(bounds, n, columns=, map_seed=, seed=, bits=6, overrides=None)`` programs a random map of
    ``n`` components (means uniform in ``bounds``, Dirichlet weights, the device's widths; ``map_seed``) onto a
    banked array of the fgcim45 preset: 2 x 1 x 1 tiles, 0.3 m overlap along x, 0.9 V programming range,
    ``bits``-bit DACs, with ``overrides`` on top (``seed`` programs it)."""
    from types import SimpleNamespace

    import numpy as np

    from cimloc.cim import device_widths_m, load_preset, program_array
    from cimloc.device.card import load_default_card

    def make(bounds, n, *, columns, map_seed, seed, bits=6, overrides=None):
        card = load_default_card("nom")
        cfg = load_preset("fgcim45").with_overrides(
            {
                "dac.bits": bits,
                "columns": columns,
                "banking.enabled": True,
                "banking.tiles": [2, 1, 1],
                "banking.overlap_m": [0.3, 0.0, 0.0],
                "programming.dvth_max_V": 0.9,
                **(overrides or {}),
            }
        )
        rng = np.random.default_rng(map_seed)
        sigma, alpha = device_widths_m(card, bounds, cfg)
        hm = SimpleNamespace(
            means_=rng.uniform(bounds[0], bounds[1], (n, 3)),
            weights_=rng.dirichlet(np.ones(n)),
            sigma_=np.asarray(sigma),
            alpha_=np.asarray(alpha),
            log_norm_=np.zeros(n),
            bounds_=bounds,
            width_mode_="device",
        )
        return program_array(hm, card, cfg, seed=seed)

    return make
