"""The mixture-map contract: tests every mixture model passes (GMM full and diagonal, HMGM).

:class:`cimloc.maps.contract.MixtureMap` states what the layers above read from a fitted map;
each test here runs over every model and checks that statement against the model's own
numbers recomputed here (means of log-densities, sums per particle, files read back).
"""

import numpy as np
import pytest

from cimloc.errors import FormatError
from cimloc.maps import GMM, HMGM, MapError
from cimloc.maps.contract import DensityMap, MixtureMap
from cimloc.maps.model import MixtureModel

MODELS = {
    "gmm-full": lambda seed: GMM(6, "full", max_iter=20, reg_covar=1e-4, random_state=seed),
    "gmm-diag": lambda seed: GMM(6, "diag", max_iter=20, reg_covar=1e-4, random_state=seed),
    "hmgm": lambda seed: HMGM(6, 0.05, 0.1, max_iter=20, random_state=seed),
}


@pytest.fixture(scope="module")
def cloud():
    rng = np.random.default_rng(0)
    centres = np.array([[0.3, 0.3, 0.2], [1.5, 0.4, 0.6], [0.8, 1.4, 0.9]])
    return centres[rng.integers(0, 3, 900)] + rng.normal(0.0, 0.08, (900, 3))


@pytest.fixture(scope="module", params=sorted(MODELS))
def kind(request):
    return request.param


@pytest.fixture(scope="module")
def fitted(kind, cloud):
    return MODELS[kind](0).fit(cloud)


def test_fit_gives_a_mixture_map(fitted, cloud):
    assert isinstance(fitted, MixtureMap) and isinstance(fitted, DensityMap) and isinstance(fitted, MixtureModel)
    M = fitted.n_components
    assert fitted.means_.shape == (M, 3) and np.all(np.isfinite(fitted.means_))
    assert fitted.weights_.shape == (M,) and np.all(fitted.weights_ >= 0)
    assert fitted.weights_.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(fitted.bounds_, np.stack([cloud.min(axis=0), cloud.max(axis=0)]))
    assert 1 <= fitted.n_iter_ <= 20 and fitted.trace_.shape == (fitted.n_iter_,)
    # the final parameters score what the last iteration recorded
    assert fitted.model_score(cloud) == pytest.approx(fitted.trace_[-1], rel=1e-9, abs=1e-9)
    # and better than the initial means did
    assert fitted.trace_[-1] > fitted.initial_score_


def test_score_samples_and_the_per_particle_sum(fitted, cloud):
    s = fitted.score_samples(cloud)
    assert s.shape == (len(cloud),) and s.dtype == np.float64 and np.all(np.isfinite(s))
    assert fitted.score_samples(np.zeros((0, 3))).shape == (0,)
    # points on the data score higher than points 0.5 m off it
    assert np.mean(fitted.score_samples(cloud + [0.0, 0.0, 0.5])) < np.mean(s) - 1.0
    P = cloud[:600].reshape(4, 150, 3)
    np.testing.assert_allclose(fitted.log_likelihood_sum(P), s[:600].reshape(4, 150).sum(axis=1), rtol=1e-10)
    np.testing.assert_allclose(fitted.log_likelihood_sum(P.astype(np.float32)), fitted.log_likelihood_sum(P), rtol=1e-5)


def test_model_score_is_the_weighted_mean_log_density(fitted, cloud):
    s = fitted.score_samples(cloud)
    assert fitted.model_score(cloud) == pytest.approx(np.mean(s), rel=1e-12)
    assert fitted.score(cloud) == fitted.model_score(cloud)
    w = np.random.default_rng(1).uniform(0.0, 3.0, len(cloud))
    assert fitted.model_score(cloud, w) == pytest.approx(np.average(s, weights=w), rel=1e-12)
    # an integer weight counts a point that many times
    k = np.arange(len(cloud)) % 3
    assert fitted.model_score(cloud, k.astype(float)) == pytest.approx(fitted.model_score(np.repeat(cloud, k, 0)))


def test_save_load_round_trip(fitted, cloud, tmp_path, kind):
    path = tmp_path / f"{kind}.npz"
    fitted.save(path)
    with np.load(path, allow_pickle=False) as data:  # no pickle in the file
        assert "means" in data.files
    back = type(fitted).load(path)
    assert isinstance(back, MixtureMap) and back.n_components == fitted.n_components
    for name in ("means_", "weights_", "bounds_", "trace_"):
        np.testing.assert_array_equal(getattr(back, name), getattr(fitted, name))
    assert back.n_iter_ == fitted.n_iter_ and back.converged_ == fitted.converged_
    np.testing.assert_array_equal(back.score_samples(cloud), fitted.score_samples(cloud))
    P = cloud[:300].reshape(3, 100, 3)
    np.testing.assert_array_equal(back.log_likelihood_sum(P), fitted.log_likelihood_sum(P))
    # the other model's loader refuses the file, naming the field
    other = HMGM if isinstance(fitted, GMM) else GMM
    with pytest.raises(FormatError) as ei:
        other.load(path)
    assert ei.value.field == "kind"


def test_seeded_fits_are_reproducible(kind, cloud, fitted):
    again = MODELS[kind](0).fit(cloud)
    np.testing.assert_array_equal(again.means_, fitted.means_)
    np.testing.assert_array_equal(again.weights_, fitted.weights_)
    np.testing.assert_array_equal(again.score_samples(cloud), fitted.score_samples(cloud))
    other = MODELS[kind](1).fit(cloud)
    assert not np.array_equal(other.means_, fitted.means_)


@pytest.mark.parametrize(
    ("points", "field"),
    [
        (np.zeros((10, 2)), "points"),
        (np.full((10, 3), np.nan), "points"),
        (np.zeros((3, 3)), "points"),  # fewer points than components
        ("not points", "points"),
    ],
)
def test_bad_input_is_refused_naming_the_field(kind, points, field):
    with pytest.raises(MapError) as ei:
        MODELS[kind](0).fit(points)
    assert ei.value.field == field


def test_bad_weights_and_unfitted_use(kind, fitted, cloud):
    model = MODELS[kind](0)
    with pytest.raises(MapError) as ei:
        model.score_samples(cloud)
    assert ei.value.field == "means_"
    for w in (np.ones(5), -np.ones(len(cloud)), np.zeros(len(cloud)), np.full(len(cloud), np.inf)):
        with pytest.raises(MapError) as ei:
            MODELS[kind](0).fit(cloud, sample_weight=w)
        assert ei.value.field == "sample_weight"
    bad = cloud[:20].reshape(2, 10, 3).copy()
    bad[1, 3, 2] = np.nan
    with pytest.raises(MapError) as ei:
        fitted.log_likelihood_sum(bad)
    assert ei.value.field == "points"
    with pytest.raises(MapError) as ei:
        fitted.score_samples(bad[1])
    assert ei.value.field == "points"


def test_the_base_is_abstract():
    with pytest.raises(TypeError, match="abstract"):
        MixtureModel(4, 10, 1e-5, "k-means++", 0, 0.0)
