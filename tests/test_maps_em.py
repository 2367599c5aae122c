"""The EM driver and the model score of eq. 13: the score equals scikit-learn's ``score`` for the same
Gaussian mixture, and ``run_em`` stops exactly where its relative tolerance says, never on a re-seeding
iteration, with a trace that a NumPy EM of a 1-D mixture makes rise."""

import numpy as np
import pytest
from scipy.stats import norm
from sklearn.mixture import GaussianMixture

from cimloc.maps import GMM
from cimloc.maps.em import EMResult, model_score, run_em


@pytest.fixture(scope="module")
def sk_mixture():
    rng = np.random.default_rng(3)
    X = np.concatenate([rng.normal([0.0, 0.0, 0.0], 0.05, (300, 3)), rng.normal([0.4, 0.1, -0.2], 0.08, (200, 3))])
    gm = GaussianMixture(2, covariance_type="full", random_state=0).fit(X)
    return gm, X


def test_model_score_is_scikit_learns_score_for_the_same_mixture(sk_mixture):
    gm, X = sk_mixture
    ll = gm.score_samples(X)
    assert model_score(ll) == pytest.approx(gm.score(X), rel=1e-13)
    # cimloc's GMM with scikit-learn's parameters gives the same log-densities and score
    ours = GMM(2, max_iter=0).fit(X)
    ours.weights_ = gm.weights_.copy()
    ours.means_ = np.ascontiguousarray(gm.means_)
    ours._set_covariances(gm.covariances_)
    ours._grid = None
    np.testing.assert_allclose(ours.score_samples(X), ll, rtol=1e-10, atol=1e-10)
    assert ours.model_score(X) == pytest.approx(gm.score(X), rel=1e-10)


def test_the_weighted_model_score_is_the_weighted_mean_by_hand():
    ll = np.array([-1.0, 2.0, 0.5, 4.0])
    w = np.array([1.0, 0.0, 3.0, 2.0])
    assert model_score(ll, w) == pytest.approx((-1.0 + 0.0 + 1.5 + 8.0) / 6.0, rel=1e-15)
    assert model_score(ll, np.full(4, 0.25)) == pytest.approx(ll.mean(), rel=1e-15)
    assert model_score(ll) == pytest.approx(1.375, rel=1e-15)


class _Scripted:
    """An EM whose e-pass returns the scores of a script (constant log-densities) and whose
    M-step asks for the re-seeding that the script says."""

    def __init__(self, scores, reseeds=()):
        self.scores = list(scores)
        self.reseeds = dict(reseeds)  # iteration (1-based) -> components to re-seed
        self.passes = 0
        self.steps = 0
        self.reseeded = []

    def e_pass(self):
        s = self.scores[self.passes]
        self.passes += 1
        return np.full(5, s), None

    def m_step(self, stats):
        self.steps += 1
        return np.asarray(self.reseeds.get(self.steps, []), dtype=np.int64)

    def reseed(self, bad, loglik):
        self.reseeded.append((self.steps, bad.tolist()))

    def run(self, max_iter, tol):
        return run_em(self.e_pass, self.m_step, self.reseed, np.ones(5), max_iter, tol, "test")


def test_run_em_stops_at_the_first_change_within_its_relative_tolerance():
    # changes: 5.0, 0.5, 0.05, 0.004 (relative to |score| = 100.0 ... at tol 1e-4: 0.01 allowed)
    scores = [-110.0, -105.0, -100.5, -100.45, -100.446, -100.4459]
    em = _Scripted(scores)
    res = em.run(max_iter=20, tol=1e-4)
    assert isinstance(res, EMResult)
    assert res.converged and res.n_iter == 4 and res.n_reseeded == 0
    assert res.initial_score == -110.0
    np.testing.assert_array_equal(res.trace, [-105.0, -100.5, -100.45, -100.446])
    assert em.passes == 5  # one pass per iteration plus the first


def test_run_em_uses_a_floor_of_one_near_zero_scores_and_stops_at_max_iter():
    # |score| < 1: the allowed change is tol * 1, not tol * |score|
    res = _Scripted([0.001, 0.0021, 0.0025, 0.0026]).run(max_iter=5, tol=5e-4)
    assert res.converged and res.n_iter == 2
    res = _Scripted([0.0, 1.0, 2.0, 3.0, 4.0]).run(max_iter=3, tol=1e-3)
    assert not res.converged and res.n_iter == 3 and res.trace.tolist() == [1.0, 2.0, 3.0]
    res = _Scripted([1.0]).run(max_iter=0, tol=1e-3)
    assert not res.converged and res.n_iter == 0 and res.trace.size == 0 and res.initial_score == 1.0


def test_a_reseeding_iteration_never_counts_as_converged():
    em = _Scripted([-1.0, -1.0, -1.0, -1.0], reseeds={1: [2, 0], 2: [1]})
    res = em.run(max_iter=10, tol=1e-3)
    assert res.converged and res.n_iter == 3 and res.n_reseeded == 3
    assert em.reseeded == [(1, [2, 0]), (2, [1])]


def test_a_numpy_em_of_a_1d_mixture_rises_and_its_final_parameters_score_the_last_trace_entry():
    rng = np.random.default_rng(11)
    x = np.concatenate([rng.normal(-1.0, 0.3, 400), rng.normal(1.5, 0.5, 600)])
    p = {"w": np.array([0.5, 0.5]), "mu": np.array([-0.2, 0.2]), "sd": np.array([1.0, 1.0])}

    def logdens():
        return np.log(p["w"]) + norm.logpdf(x[:, None], p["mu"], p["sd"])

    def e_pass():
        lj = logdens()
        ll = np.logaddexp.reduce(lj, axis=1)
        return ll, np.exp(lj - ll[:, None])

    def m_step(r):
        n = r.sum(0)
        p["w"] = n / n.sum()
        p["mu"] = (r * x[:, None]).sum(0) / n
        p["sd"] = np.sqrt((r * (x[:, None] - p["mu"]) ** 2).sum(0) / n)
        return np.array([], dtype=np.int64)

    res = run_em(e_pass, m_step, lambda bad, ll: None, np.ones(x.size), 200, 1e-9, "1d")
    assert res.converged and res.n_iter < 200
    assert np.all(np.diff(np.concatenate([[res.initial_score], res.trace])) >= -1e-12)  # EM never lowers it
    assert res.trace[-1] == pytest.approx(np.logaddexp.reduce(logdens(), axis=1).mean(), rel=1e-14)
    gm = GaussianMixture(2, tol=1e-10, max_iter=1000, means_init=[[-0.2], [0.2]], random_state=0).fit(x[:, None])
    assert res.trace[-1] == pytest.approx(gm.score(x[:, None]), abs=1e-6)
