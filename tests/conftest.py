"""Shared fixtures: the shared data folder (real RGB-D Scenes v2 and TUM files) and a small sweep."""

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
