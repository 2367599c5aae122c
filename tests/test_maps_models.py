"""HMGM and GMM learned by EM: recovery, monotone scores, scikit-learn agreement, culling bound,
files and input errors."""

import numpy as np
import pytest

from cimloc.errors import FormatError
from cimloc.maps import GMM, HMGM, MapError
from cimloc.maps.culling import cull_threshold
from cimloc.maps.gmm import parameters_from_means
from cimloc.maps.init import kmeans_pp_means
from cimloc.maps.normalizer import hmg_inverse_exponent

SIGMA, ALPHA = 0.02, 0.05


@pytest.fixture(scope="module")
def truth():
    """A known 6-component HMGM and 12,000 points drawn from it."""
    rng = np.random.default_rng(7)
    model = HMGM(6, SIGMA, ALPHA, max_iter=0)
    grid = np.array([[x, y, z] for x in (0.0, 0.6) for y in (0.0, 0.6, 1.2) for z in (0.0,)])
    model.fit(grid + rng.normal(0, 0.01, grid.shape))  # sets bounds; no EM
    model.means_ = grid + np.array([0.0, 0.0, 0.3]) * rng.random((6, 1))
    model.weights_ = np.array([0.1, 0.15, 0.2, 0.25, 0.2, 0.1])
    model._update_logc()
    X, labels = model.sample(12_000, rng=1)
    assert np.bincount(labels, minlength=6).min() > 0
    return model, X


@pytest.fixture(scope="module")
def clusters():
    rng = np.random.default_rng(0)
    centres = rng.uniform(0, 3, (8, 3))
    return np.concatenate([rng.normal(c, 0.08 + 0.1 * rng.random(3), (400, 3)) for c in centres])


def _match(est, true):
    d = np.linalg.norm(est[:, None] - true[None], axis=2)
    return d.argmin(axis=0), d.min(axis=0)


def test_hmgm_em_recovers_means_and_weights(truth):
    model, X = truth
    fit = HMGM(6, SIGMA, ALPHA, max_iter=200, random_state=3).fit(X)
    idx, dist = _match(fit.means_, model.means_)
    width = hmg_inverse_exponent(2.0, SIGMA, ALPHA)  # e^-2 half-width of a component
    assert len(set(idx.tolist())) == 6
    assert np.all(dist < 0.2 * width), dist / width
    np.testing.assert_allclose(fit.weights_[idx], model.weights_, atol=0.02)
    assert fit.converged_ and fit.n_iter_ == fit.trace_.size
    assert np.all(np.diff(fit.trace_) >= -1e-9)  # generalized EM: never decreases
    assert fit.trace_[-1] == pytest.approx(fit.score(X), rel=1e-12)
    # a proper density: the fitted model scores like the true one on its own samples
    assert fit.score(X) == pytest.approx(model.score(X), abs=0.01)


def test_hmgm_is_a_normalized_density(truth):
    model, _ = truth
    # importance sampling with a mixture of Cauchy products around the means: E_q[p / q] = 1
    rng = np.random.default_rng(2)
    n, scale = 300_000, 2 * np.sqrt(SIGMA * (ALPHA + SIGMA))
    U = model.means_[rng.integers(0, 6, n)] + rng.standard_cauchy((n, 3)) * scale
    z = (U[:, None, :] - model.means_[None]) / scale
    q = np.mean(np.prod(1.0 / (np.pi * scale * (1 + z**2)), axis=2), axis=1)
    ratio = np.exp(model.score_samples(U)) / q
    assert abs(ratio.mean() - 1.0) < 4 * ratio.std() / np.sqrt(n) + 1e-3


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
def test_gmm_loglik_never_decreases_and_matches_sklearn(clusters):
    from sklearn.mixture import GaussianMixture

    X = clusters
    gmm = GMM(8, max_iter=40, tol=0, random_state=0).fit(X)
    assert gmm.n_reseeded_ == 0
    assert np.all(np.diff(np.concatenate([[gmm.initial_score_], gmm.trace_])) >= -1e-10)
    means0 = kmeans_pp_means(X, 8, np.random.default_rng(5))
    for cov_type in ("full", "diag"):
        ours = GMM(8, cov_type, max_iter=25, tol=0, init=means0).fit(X)
        w0, mu0, c0 = parameters_from_means(X, means0, np.ones(len(X)), covariance_type=cov_type)
        prec = np.linalg.inv(c0) if cov_type == "full" else 1.0 / c0
        sk = GaussianMixture(
            8, covariance_type=cov_type, max_iter=25, tol=0, weights_init=w0, means_init=mu0, precisions_init=prec
        ).fit(X)
        assert ours.score(X) == pytest.approx(sk.score(X), rel=0.01)
        np.testing.assert_allclose(ours.score_samples(X), sk.score_samples(X), rtol=1e-6, atol=1e-6)


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
@pytest.mark.parametrize("iters", [1, 3])
def test_gmm_em_steps_equal_sklearns(clusters, iters):
    """The fused pass (responsibilities from the log-sum-exp's own exponentials, statistics
    accumulated per chunk, no N x M matrix) gives scikit-learn's EM steps to rounding."""
    from sklearn.mixture import GaussianMixture

    X = clusters
    means0 = kmeans_pp_means(X, 8, np.random.default_rng(3))
    w0, mu0, c0 = parameters_from_means(X, means0, np.ones(len(X)))
    ours = GMM(8, "full", max_iter=iters, tol=0, init=means0).fit(X)
    sk = GaussianMixture(
        8,
        covariance_type="full",
        max_iter=iters,
        tol=0,
        weights_init=w0,
        means_init=mu0,
        precisions_init=np.linalg.inv(c0),
    ).fit(X)
    np.testing.assert_allclose(ours.weights_, sk.weights_, rtol=1e-9)
    np.testing.assert_allclose(ours.means_, sk.means_, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ours.covariances_, sk.covariances_, rtol=1e-8, atol=1e-12)
    assert ours.trace_[-1] == pytest.approx(sk.score(X), rel=1e-10)


def test_culled_and_exhaustive_agree_within_the_bound(truth, clusters):
    from cimloc.maps.culling import REL_BOUND

    model, X = truth
    for culled in (model, GMM(8, max_iter=5, random_state=1).fit(clusters)):
        pts = np.concatenate([X[:3000], clusters[:3000], np.random.default_rng(0).uniform(-2, 5, (2000, 3))])
        culled.cull_tol = 1e-3  # a loose tolerance so culling really drops terms
        culled._tau = cull_threshold(culled.cull_tol, culled.bounds_)
        approx = culled.score_samples(pts)
        grid = culled._grid
        assert grid.dims[0] > 0  # the grid is in use and its cells list fewer
        assert grid.items.size < 0.8 * culled.n_components * (grid.start.size - 1)  # than all components
        culled.cull_tol, culled._tau = 0.0, 0.0
        exact = culled.score_samples(pts)
        assert np.all(np.isfinite(approx))
        p, q = np.exp(exact), np.exp(approx)
        tau = cull_threshold(1e-3, culled.bounds_)
        assert np.all(p - q >= -1e-12 * p)
        assert np.all(p - q <= culled.n_components * tau * (1 + 1e-9))  # absolute bound
        assert np.all(exact - approx <= np.log1p(REL_BOUND) + 1e-12)  # relative bound


def test_compiled_scores_match_numpy_eq11_mixture(truth, clusters):
    """The kernels' bounds-first evaluation (eq. 11 only where a term can matter) gives the
    exhaustive NumPy mixture, for tied and per-component widths, near and far from the map."""
    import copy

    from cimloc.maps.culling import REL_BOUND
    from cimloc.maps.hmg import log_hmg

    model, X = truth
    per = HMGM(8, np.linspace(0.03, 0.08, 8)[:, None] * np.array([1.0, 1.5, 2.0]), 0.1, max_iter=3, random_state=0).fit(
        clusters[::2]
    )
    far = np.random.default_rng(3).uniform(-3, 6, (500, 3))
    for m, pts in ((model, np.concatenate([X[:1000], far])), (per, np.concatenate([clusters[:1000], far]))):
        terms = np.stack(
            [log_hmg(pts, m.means_[j], m._sig[j], m._alp[j]) + m._logc[j] for j in range(m.n_components)], axis=1
        )
        top = terms.max(axis=1)
        expected = top + np.log(np.exp(terms - top[:, None]).sum(axis=1))
        culled = m.score_samples(pts)  # within the culling bound
        assert np.all(expected - culled >= -1e-12 * np.abs(expected))
        assert np.all(expected - culled <= np.log1p(REL_BOUND) + 1e-12)
        exhaustive = copy.copy(m)  # every component listed everywhere
        exhaustive.cull_tol, exhaustive._tau, exhaustive._grid = 0.0, 0.0, None
        np.testing.assert_allclose(exhaustive.score_samples(pts), expected, rtol=1e-12, atol=1e-12)
    # alpha = 0 (eq. 10 becomes |d| / sigma) with a subnormal offset from a mean
    kink = HMGM(2, 0.05, 0.0, max_iter=0, init=np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])).fit(
        np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.5, 0.5, 0.5]])
    )
    pts = np.array([[0.0, 0.0, 2.2e-313], [0.0, 0.0, 0.0], [0.5, 0.5, 0.5]])
    terms = np.stack([log_hmg(pts, kink.means_[j], 0.05, 0.0) + kink._logc[j] for j in range(2)], axis=1)
    np.testing.assert_allclose(kink.score_samples(pts), np.logaddexp(terms[:, 0], terms[:, 1]), rtol=1e-12)


def test_hmgm_backs_off_newton_steps_that_lower_q():
    """Narrow widths on wide clusters make full Newton steps overshoot: those components are
    backed off (checked by the next E-step) and the model score still never decreases."""
    rng = np.random.default_rng(0)
    centres = rng.uniform(0, 3, (8, 3))
    X = np.concatenate([rng.normal(c, 0.08 + 0.1 * rng.random(3), (400, 3)) for c in centres])
    model = HMGM(30, 0.005, 0.001, max_iter=40, tol=0, random_state=0).fit(X)
    assert model.n_backoffs_ > 0
    assert np.all(np.diff(model.trace_) >= -1e-9)
    assert model.trace_[-1] == pytest.approx(model.score(X), rel=1e-12)


def test_log_likelihood_sum_is_eq12_per_particle(truth):
    model, X = truth
    P = X[:600].reshape(4, 150, 3) + np.array([0.0, 0.01, 0.5, 3.0])[:, None, None]
    ll = model.log_likelihood_sum(P)
    expected = [model.score_samples(P[k]).sum() for k in range(4)]
    np.testing.assert_allclose(ll, expected, rtol=1e-12)
    assert np.all(np.isfinite(ll)) and ll[0] > ll[3]


def test_sample_weights_count_points(clusters):
    X = clusters[::4]
    rep = np.repeat(np.arange(len(X)), 3)
    means0 = kmeans_pp_means(X, 5, np.random.default_rng(1))
    a = GMM(5, max_iter=10, tol=0, init=means0).fit(X, sample_weight=np.full(len(X), 3.0))
    b = GMM(5, max_iter=10, tol=0, init=means0).fit(X[rep])
    np.testing.assert_allclose(a.means_, b.means_, atol=1e-9)
    h = HMGM(5, 0.05, 0.1, max_iter=10, tol=0, init=means0).fit(X, sample_weight=np.full(len(X), 3.0))
    k = HMGM(5, 0.05, 0.1, max_iter=10, tol=0, init=means0).fit(X[rep])
    np.testing.assert_allclose(h.means_, k.means_, atol=1e-9)


def test_per_component_widths_and_device_mode(clusters):
    X = clusters[::2]
    sig = np.linspace(0.03, 0.08, 8)[:, None] * np.array([1.0, 1.5, 2.0])
    alp = np.full((8, 3), 0.1)
    model = HMGM(8, sig, alp, max_iter=20, random_state=0).fit(X)
    assert model.log_norm_.shape == (8,) and len(np.unique(model.log_norm_)) == 8
    assert not model.tied_widths and np.all(np.diff(model.trace_) >= -1e-9)

    class Card:
        sigma_V, alpha_V = 0.017, 1.08

    dev = HMGM.from_device_card(Card(), [10.0, 10.0, 20.0], n_components=4, max_iter=3).fit(X)
    assert dev.width_mode == "device" and dev.device_["sigma_V"] == 0.017
    np.testing.assert_allclose(dev.sigma_, 0.017 / np.array([10.0, 10.0, 20.0]))
    with pytest.raises(MapError, match="sigma_V"):
        HMGM.from_device_card(object(), [1.0, 1.0, 1.0])


def test_reseeds_empty_components():
    rng = np.random.default_rng(0)
    X = np.concatenate([rng.normal(0, 0.05, (500, 3)), rng.normal(2, 0.05, (500, 3))])
    init = np.array([[0, 0, 0], [2, 2, 2], [50, 50, 50.0], [0.01, 0, 0]])  # one far away
    model = GMM(4, max_iter=20, init=init, random_state=0).fit(X)
    assert model.n_reseeded_ >= 1
    assert np.all(np.linalg.norm(model.means_ - 1.0, axis=1) < 2.0)


def test_save_load_round_trip_and_bad_files(tmp_path, truth, clusters):
    model, X = truth
    h = HMGM(6, SIGMA, ALPHA, max_iter=5, random_state=0).fit(X)
    g = GMM(4, "diag", max_iter=5, random_state=0).fit(clusters)
    for m, cls in ((h, HMGM), (g, GMM)):
        path = tmp_path / f"{cls.__name__}.npz"
        m.save(path)
        back = cls.load(path)
        assert np.array_equal(back.means_, m.means_) and np.array_equal(back.weights_, m.weights_)
        assert np.array_equal(back.trace_, m.trace_) and back.n_iter_ == m.n_iter_
        assert np.array_equal(back.score_samples(X[:500]), m.score_samples(X[:500]))
    with pytest.raises(FormatError, match="kind"):
        GMM.load(tmp_path / "HMGM.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(FormatError, match="junk.npz"):
        HMGM.load(tmp_path / "junk.npz")
    # tampered widths: log_norm no longer matches
    data = dict(np.load(tmp_path / "HMGM.npz"))
    data["sigma"] = data["sigma"] * 2
    np.savez(tmp_path / "tampered.npz", **data)
    with pytest.raises(FormatError, match="log_norm"):
        HMGM.load(tmp_path / "tampered.npz")


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((0, 3)), "at least 1"),
        (np.array([[0.0, np.nan, 1.0]] * 10), "not finite"),
        (np.zeros((3, 3)), "fewer than"),
        (np.zeros((10, 2)), r"\(P, 3\)"),
        (np.zeros(30), r"\(P, 3\)"),
    ],
)
def test_bad_input_raises(bad, match):
    for model in (HMGM(4, SIGMA, ALPHA), GMM(4)):
        with pytest.raises(MapError, match=match):
            model.fit(bad)


def test_bad_hyperparameters_and_unfitted():
    with pytest.raises(MapError, match="n_components"):
        HMGM(0)
    with pytest.raises(MapError, match="sigma"):
        HMGM(4, sigma=-1.0)
    with pytest.raises(MapError, match="covariance_type"):
        GMM(4, "spherical")
    with pytest.raises(MapError, match="not fitted"):
        GMM(4).score_samples(np.zeros((2, 3)))
    with pytest.raises(MapError, match="sample_weight"):
        GMM(1).fit(np.zeros((5, 3)), sample_weight=np.ones(4))


def test_hmgm_fit_rtol_stays_within_its_tolerance(truth):
    """``fit_rtol`` drops E-step terms below that share of a point's density: 0 is the exact fit
    bit for bit, 1e-6 moves the fit by no more than the tolerance allows."""
    _, X = truth
    kw = dict(max_iter=8, tol=0, init="k-means++", random_state=4)
    exact = HMGM(6, SIGMA, ALPHA, **kw).fit(X)
    zero = HMGM(6, SIGMA, ALPHA, fit_rtol=0.0, **kw).fit(X)
    np.testing.assert_array_equal(zero.means_, exact.means_)
    np.testing.assert_array_equal(zero.trace_, exact.trace_)
    approx = HMGM(6, SIGMA, ALPHA, fit_rtol=1e-6, **kw).fit(X)
    assert approx._fit_skip < exact._fit_skip
    np.testing.assert_allclose(approx.means_, exact.means_, rtol=0, atol=1e-6)
    np.testing.assert_allclose(approx.weights_, exact.weights_, rtol=0, atol=1e-6)
    # the trace is the approximate E-step's score: at most rtol low against the exact score of the same model
    assert 0.0 <= approx.score(X) - approx.trace_[-1] <= -np.log1p(-1e-6)
    assert approx.score(X) == pytest.approx(exact.score(X), abs=1e-6)
    with pytest.raises(MapError, match="fit_rtol"):
        HMGM(6, SIGMA, ALPHA, fit_rtol=0.5)
