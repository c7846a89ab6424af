"""Clusterer ``kmeans``: seeded, vectorised, edge cases."""

from __future__ import annotations

import numpy as np
import pytest

from labelprop.builtin.clusterer import KMeansClusterer
from labelprop.errors import ConfigError
from labelprop.labelsets import load_label_set
from labelprop.stages import RunContext


def make(seed=0, **kw) -> KMeansClusterer:
    c = KMeansClusterer(**kw)
    c.bind(RunContext(label_set=load_label_set("semantickitti"), seed=seed))
    return c


def blobs(rng, centres, n=200, sigma=0.3):
    return np.concatenate([rng.normal(c, sigma, (n, 3)) for c in centres]).astype(np.float32)


def test_separated_blobs_are_recovered():
    rng = np.random.default_rng(0)
    centres = [(0, 0, 0), (20, 0, 0), (0, 20, 0), (0, 0, 20)]
    pts = blobs(rng, centres)
    res = np.arange(len(pts))
    out = make(num_clusters=4).cluster(pts, res)
    assert out.num_clusters == 4
    truth = np.repeat(np.arange(4), 200)
    # each true blob maps to exactly one cluster and vice versa (k-means++ on well-separated blobs)
    pairs = set(zip(truth.tolist(), out.cluster_id.tolist()))
    assert len(pairs) == 4
    np.testing.assert_array_equal(out.point_index, res)


def test_xyz_versus_xy_features():
    # two blobs stacked in z: xyz separates them, xy cannot
    rng = np.random.default_rng(1)
    pts = blobs(rng, [(0, 0, 0), (0, 0, 10)])
    res = np.arange(len(pts))
    truth = np.repeat([0, 1], 200)
    xyz = make(num_clusters=2).cluster(pts, res).cluster_id
    assert len(set(zip(truth.tolist(), xyz.tolist()))) == 2
    xy = make(num_clusters=2, features="xy").cluster(pts, res).cluster_id
    assert len(set(zip(truth.tolist(), xy.tolist()))) > 2


def test_seeded_and_reproducible_after_reset():
    rng = np.random.default_rng(2)
    pts = rng.uniform(-30, 30, (3000, 3)).astype(np.float32)
    res = np.arange(0, 3000, 2)
    a = make(seed=4)
    first = [a.cluster(pts, res).cluster_id for _ in range(2)]
    a.reset()
    again = [a.cluster(pts, res).cluster_id for _ in range(2)]
    for x, y in zip(first, again):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(make(seed=4).cluster(pts, res).cluster_id, first[0])


def test_fewer_points_than_clusters_none_and_non_finite():
    c = make(num_clusters=20)
    pts = np.float32([[0, 0, 0], [5, 0, 0], [0, 5, 0], [np.nan, 0, 0]])
    out = c.cluster(pts, np.array([0, 1, 2, 3]))
    assert out.num_clusters == 3 and sorted(out.cluster_id.tolist()) == [0, 1, 2]
    assert out.point_index.tolist() == [0, 1, 2]  # the non-finite point is not clustered
    none = c.cluster(pts, np.zeros(0, np.int64))
    assert none.num_clusters == 0 and len(none.point_index) == 0
    dup = c.cluster(np.zeros((5, 3), np.float32), np.arange(5))  # identical points
    assert dup.num_clusters >= 1 and (dup.cluster_id < dup.num_clusters).all()


def test_ids_are_compact():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-50, 50, (5000, 3)).astype(np.float32)
    out = make().cluster(pts, np.arange(5000))
    assert out.num_clusters == 20
    assert set(out.cluster_id.tolist()) == set(range(20))


def test_config_errors():
    with pytest.raises(ConfigError):
        KMeansClusterer(features="xyzi")
    with pytest.raises(ConfigError):
        KMeansClusterer(num_clusters=0)


@pytest.mark.parametrize("k", [20, 300])
def test_converged_kmeans_is_a_lloyd_fixed_point(k):
    """When the iterations converge, every point's nearest cluster mean (float64) is its own cluster's:
    the float32 packed-key assignment (k <= 256) and the argmin one (more centres) both hold it."""
    from labelprop.builtin.clusterer import kmeans

    rng = np.random.default_rng(8)
    centres = rng.uniform(-60, 60, (k, 3))
    x = np.concatenate([rng.normal(c, 0.5, (12, 3)) for c in centres]) + np.array([300.0, -200.0, 5.0])
    assign = kmeans(x, k, np.random.default_rng(0), max_iterations=200)
    ids = np.unique(assign)
    means = np.stack([x[assign == j].mean(axis=0) for j in ids])
    d2 = ((x[:, None, :] - means[None]) ** 2).sum(axis=-1)
    nearest = ids[d2.argmin(axis=1)]
    # a tie within float32 rounding could go either way; with these distances there is none
    np.testing.assert_array_equal(nearest, assign)


def test_incremental_centre_sums_reach_the_same_fixed_point():
    """A uniform cloud has no cluster structure, so Lloyd's iterations go on for a long time with a
    few points moving each time: the centres' sums are then updated by the points that moved. At
    convergence every point's nearest cluster mean, summed afresh in float64, must be its own."""
    from labelprop.builtin.clusterer import kmeans

    rng = np.random.default_rng(11)
    x = rng.uniform(-30, 30, (6000, 3))
    assign = kmeans(x, 20, np.random.default_rng(0), max_iterations=500)
    ids = np.unique(assign)
    assert len(ids) == 20
    means = np.stack([x[assign == j].mean(axis=0) for j in ids])
    d2 = ((x[:, None, :] - means[None]) ** 2).sum(axis=-1)
    np.testing.assert_array_equal(ids[d2.argmin(axis=1)], assign)
