"""Clusterer ``kmeans``: seeded, vectorised K-means on the residual points.

k-means++ initialisation (a loop over the K_c centres, vectorised over points),
then Lloyd iterations (numpy, float64, one matrix product per iteration) until the assignment
stops changing or ``max_iterations``. Empty clusters are re-seeded with the
point farthest from its centre. Fewer residual points than K_c gives at most
one cluster per distinct point; no residual point gives ``Clusters.none()``.
"""

from __future__ import annotations

import numpy as np

from labelprop.errors import ConfigError
from labelprop.registry import register
from labelprop.stages import Clusterer
from labelprop.types import Clusters

FEATURES = {"xyz": (0, 1, 2), "xy": (0, 1)}


def kmeans(x: np.ndarray, k: int, rng: np.random.Generator, max_iterations: int = 20) -> np.ndarray:
    """Cluster ``x`` ``(R, D)`` float into at most ``k`` groups; returns ``(R,)`` int64 ids in ``0..k-1``."""
    r = len(x)
    x = x.astype(np.float64)
    x = x - x.mean(axis=0)
    k = int(min(k, r))
    # k-means++ seeding
    centres = np.empty((k, x.shape[1]), np.float64)
    xn = np.einsum("ij,ij->i", x, x)

    buf = np.empty(r, np.float64)  # buffers reused across iterations: fresh multi-MB arrays cost page faults

    def sq_dist(c: np.ndarray) -> np.ndarray:  # |x - c|^2 = |x|^2 - 2 x.c + |c|^2: one matrix-vector product
        np.matmul(x, c, out=buf)
        np.multiply(buf, 2.0, out=buf)
        np.subtract(xn, buf, out=buf)
        np.add(buf, float(c @ c), out=buf)
        return np.maximum(buf, 0.0, out=buf)

    centres[0] = x[rng.integers(r)]
    d2 = sq_dist(centres[0]).copy()
    for c in range(1, k):
        total = d2.sum()
        idx = rng.integers(r) if total <= 0 else int(np.searchsorted(np.cumsum(d2), rng.random() * total))
        centres[c] = x[min(idx, r - 1)]
        np.minimum(d2, sq_dist(centres[c]), out=d2)
    cf = centres
    assign = np.full(r, -1, np.int64)
    new = np.empty(r, np.int64)
    score = np.empty((r, k), np.float64)
    rows = np.arange(r)
    cols = [np.ascontiguousarray(x[:, d]) for d in range(x.shape[1])]
    for _ in range(max(1, int(max_iterations))):
        # argmin_c |x - c|^2 = argmin_c (|c|^2 - 2 x.c): one (R, D) x (D, K) product instead of D broadcast
        # passes over the (R, K) matrix (float64 on centred points: no cancellation worth a wrong centre)
        np.matmul(x, -2.0 * cf.T, out=score)
        score += (cf * cf).sum(axis=1)
        score.argmin(axis=1, out=new)
        if np.array_equal(new, assign):
            break
        assign, new = new, assign
        counts = np.bincount(assign, minlength=k)
        nonempty = counts > 0
        for d, col in enumerate(cols):
            sums = np.bincount(assign, weights=col, minlength=k)
            cf[nonempty, d] = sums[nonempty] / counts[nonempty]
        empty = np.flatnonzero(~nonempty)
        if len(empty):  # re-seed empty clusters with the worst-fitted points
            err = score[rows, assign] + xn
            far = np.argsort(-err)[: len(empty)]
            cf[empty[: len(far)]] = x[far]
    return assign


@register("clusterer", "kmeans")
class KMeansClusterer(Clusterer):
    """Args:
    num_clusters: K_c (paper: 20).
    features: ``xyz`` (default) or ``xy`` (the 2023 code) world coordinates.
    max_iterations: Lloyd iterations at most (the 2023 code's mlpack default: 20).
    seed: added to the run's ``context.seed``; each call uses the next stream of
        that seed, so a sequence is reproducible from ``reset``.
    """

    def __init__(self, num_clusters: int = 20, features: str = "xyz", max_iterations: int = 20, seed: int = 0) -> None:
        if int(num_clusters) < 1:
            raise ConfigError(f"clusterer.num_clusters={num_clusters}: must be >= 1")
        if features not in FEATURES:
            raise ConfigError(f"clusterer.features={features!r}: choose one of {', '.join(FEATURES)}")
        if int(max_iterations) < 1:
            raise ConfigError(f"clusterer.max_iterations={max_iterations}: must be >= 1")
        self.num_clusters = int(num_clusters)
        self.features = features
        self.max_iterations = int(max_iterations)
        self.seed = int(seed)
        self._calls = 0

    def reset(self) -> None:
        self._calls = 0

    def cluster(self, points: np.ndarray, residual: np.ndarray) -> Clusters:
        """``points`` ``(N, 3)`` world frame, ``residual`` ``(R,)`` int64 -> :class:`Clusters`."""
        residual = np.asarray(residual, np.int64).reshape(-1)
        if len(residual):
            residual = residual[np.isfinite(points[residual]).all(axis=1)]
        base = 0 if self.context is None else int(self.context.seed)
        rng = np.random.default_rng([base, self.seed, self._calls])
        self._calls += 1
        if not len(residual):
            return Clusters.none()
        x = np.asarray(points, np.float64)[residual][:, FEATURES[self.features]]
        assign = kmeans(x, self.num_clusters, rng, self.max_iterations)
        used, ids = np.unique(assign, return_inverse=True)
        return Clusters(point_index=residual, cluster_id=ids.astype(np.int64), num_clusters=len(used))
