"""k-means++ seeding of the mixtures' means against scikit-learn's ``kmeans_plusplus`` (the oracle).

Both draw the first centre by sample weight and every next one greedily among
``2 + log(k)`` D^2-weighted candidates.  Over many seeds, the distribution of where the
centres fall among four well-separated clusters of unequal sizes and distances, and the
expected potential of the seeding, must agree with scikit-learn's within the sampling error.
"""

import numpy as np
import pytest
from scipy.stats import chi2_contingency
from sklearn.cluster import kmeans_plusplus

from cimloc.maps.init import kmeans_pp_means
from cimloc.maps.kernels import threads_for

CENTRES = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 8.0, 0.0], [10.0, 10.0, 3.0]])
SIZES = (500, 250, 150, 100)
SEEDS = 1000


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    labels = np.repeat(np.arange(4), SIZES)
    X = CENTRES[labels] + rng.normal(0.0, 0.1, (labels.size, 3))
    weights = rng.uniform(1.0, 3.0, labels.size)
    return X, weights


def _cluster(centres):
    return np.argmin(((centres[:, None, :] - CENTRES[None]) ** 2).sum(-1), axis=1)


def _potential(X, w, centres):
    return float(np.dot(w, ((X[:, None, :] - centres[None]) ** 2).sum(-1).min(axis=1)))


def _seedings(X, w, k):
    with threads_for(X.shape[0] * k):  # as the fit runs it
        ours = [kmeans_pp_means(X, k, np.random.default_rng(s), w) for s in range(SEEDS)]
    theirs = [kmeans_plusplus(X, k, sample_weight=w, random_state=s)[0] for s in range(SEEDS)]
    return ours, theirs


def _counts(seedings, cells):
    out = np.zeros(cells, dtype=np.int64)
    for c in seedings:
        lab = _cluster(c)
        out[lab[0] * 4 + lab[1] if cells == 16 else lab[0]] += 1
    return out


@pytest.mark.parametrize("weighted", [False, True])
def test_first_two_centres_fall_where_sklearns_do(data, weighted):
    X, w = data
    w = w if weighted else np.ones(len(X))
    ours, theirs = _seedings(X, w, 2)
    # every centre is a data point
    assert all(np.all(np.isin(c, X)) for c in ours[:50])
    # the first centre: in cluster c with probability its share of the weight (binomial, 4 sigma)
    share = np.bincount(np.repeat(np.arange(4), SIZES), weights=w) / w.sum()
    first = _counts(ours, 4) / SEEDS
    assert np.all(np.abs(first - share) <= 4 * np.sqrt(share * (1 - share) / SEEDS))
    # the (first, second) cluster pair: the same distribution as scikit-learn's
    a, b = _counts(ours, 16), _counts(theirs, 16)
    assert a[[0, 5, 10, 15]].sum() == 0 and b[[0, 5, 10, 15]].sum() == 0  # never twice in one cluster
    used = (a + b) > 0
    _, p, _, _ = chi2_contingency(np.stack([a[used], b[used]]))
    assert p > 1e-3, (a, b)
    # and far from what plain weight sampling of the second centre would give (the D^2 rule acts)
    plain = np.outer(share, share).ravel()
    np.fill_diagonal(plain.reshape(4, 4), 0.0)
    plain = plain / plain.sum() * SEEDS
    assert np.abs(a - plain).max() > 10 * np.sqrt(plain.max())


def test_expected_potential_matches_sklearn(data):
    X, w = data
    ours, theirs = _seedings(X, w, 4)
    po = np.array([_potential(X, w, c) for c in ours])
    pt = np.array([_potential(X, w, c) for c in theirs])
    se = np.sqrt(po.var(ddof=1) / SEEDS + pt.var(ddof=1) / SEEDS)
    assert abs(po.mean() - pt.mean()) < 4 * se, (po.mean(), pt.mean(), se)
    # the share of seedings that put one centre in each of the four clusters agrees too
    hit_o = np.mean([len(set(_cluster(c))) == 4 for c in ours])
    hit_t = np.mean([len(set(_cluster(c))) == 4 for c in theirs])
    pooled = (hit_o + hit_t) / 2
    assert abs(hit_o - hit_t) <= 4 * np.sqrt(2 * pooled * (1 - pooled) / SEEDS)
    # and it is far above the 4! * prod(shares) of four draws by weight alone
    share = np.bincount(np.repeat(np.arange(4), SIZES), weights=w) / w.sum()
    assert hit_o > 5 * 24 * np.prod(share)


def test_surface_components_counts_one_per_16_cm_square_of_a_voxelized_wall():
    """A 4 m x 2.56 m wall sampled densely and voxelized at 2 cm holds 10.24 m^2: 400 components."""
    from cimloc.datasets.pointcloud import voxel_downsample
    from cimloc.maps.errors import MapError
    from cimloc.maps.init import SURFACE_PER_COMPONENT_M2, surface_components

    rng = np.random.default_rng(0)
    wall = np.column_stack([rng.uniform(0, 4.0, 400_000), np.zeros(400_000), rng.uniform(0, 2.56, 400_000)])
    voxels = voxel_downsample(wall, 0.02).points
    assert abs(len(voxels) - 200 * 128) <= 200  # the plane fills its voxels: area / voxel^2
    assert SURFACE_PER_COMPONENT_M2 == pytest.approx(0.0256)
    assert surface_components(len(voxels), 0.02) == pytest.approx(4.0 * 2.56 / 0.0256, abs=3)
    # the same surface at 4 cm voxels gives the same count
    assert surface_components(len(voxel_downsample(wall, 0.04).points), 0.04) == pytest.approx(400, abs=3)
    assert surface_components(0, 0.02) == 1
    for bad, field in (((-1, 0.02), "n_voxels"), ((2.5, 0.02), "n_voxels"), ((10, 0.0), "voxel_m")):
        with pytest.raises(MapError) as e:
            surface_components(*bad)
        assert e.value.field == field
