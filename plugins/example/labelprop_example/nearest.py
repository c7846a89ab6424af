"""Propagator ``nearest_neighbour``: each current point takes the label of its nearest reference point.

A deliberately simple alternative to ``radius_vote`` (no vote, one neighbour),
useful as an ablation and as a template: the constructor arguments become the
config fields (``propagator=nearest_neighbour propagator.radius=0.2``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

import labelprop
from labelprop.stages import Propagator
from labelprop.types import Propagation, ReferenceCloud


@labelprop.register("propagator", "nearest_neighbour")
class NearestNeighbourPropagator(Propagator):
    """Args:
    radius: neighbours farther than this (metres) do not count.
    d_p: the distance scale of the confidence ``c_i * exp(-d^2 / d_p^2)``.
    min_confidence: propagate only when the confidence exceeds this.
    """

    def __init__(self, radius: float = 0.3, d_p: float = 0.3, min_confidence: float = 0.5) -> None:
        if radius <= 0 or d_p <= 0:
            raise labelprop.ConfigError("propagator.radius and propagator.d_p must be positive")
        self.radius = radius
        self.d_p = d_p
        self.min_confidence = min_confidence

    def propagate(self, reference: ReferenceCloud, points: np.ndarray) -> Propagation:
        n = len(points)
        out = Propagation.unlabelled(n)
        if n == 0 or len(reference) == 0:
            return out
        dist, idx = cKDTree(reference.points).query(points, k=1, distance_upper_bound=self.radius)
        found = np.isfinite(dist)
        ref = idx[found]
        conf = reference.confidences[ref] * np.exp(-(dist[found] ** 2) / self.d_p**2)
        labels = reference.labels[ref]
        static = labels >= 0
        static[static] = ~self.context.label_set.is_dynamic[labels[static]]
        keep = static & (conf > self.min_confidence)
        where = np.flatnonzero(found)[keep]
        out.labels[where] = labels[keep]
        out.confidences[where] = conf[keep].astype(np.float32)
        return out
