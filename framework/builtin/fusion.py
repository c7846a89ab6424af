"""Fuser ``network_override``: merge network scores with propagated labels.

1. Overlapping point sets fuse by per-class maximum (a point may sit in
   several densified clusters).
2. ``rule="override"`` (the paper): the network label replaces the propagated
   one on every current point a set covers, since the network is the more
   reliable of the two.
   ``rule="confidence"`` (the 2023 code): the network wins where its score
   exceeds ``override_threshold`` or the propagated confidence; else the
   propagated label stays.
3. Points neither propagated nor covered keep -1, which the metrics count as errors.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

from labelprop.errors import ConfigError, DataError
from labelprop.geometry import expand_ranges, run_starts, sort_stable, take_rows
from labelprop.registry import register
from labelprop.stages import Fuser
from labelprop.types import FusedLabels, PointSetBatch, Propagation, SegmentationScores


def max_scores_per_point(
    num_points: int, index: np.ndarray, scores: np.ndarray
) -> Tuple[np.ndarray, np.ndarray]:
    """Per-class maximum of ``scores`` ``(P, C)`` grouped by ``index`` ``(P,)`` in ``[0, num_points)``.

    Returns ``(covered (K,) int64 point ids, fused (K, C) float32)``. Vectorised:
    one sort, a row copy for points in one set, ``np.maximum.reduceat`` over the others.
    """
    if len(index) == 0:
        return np.zeros(0, np.int64), np.zeros((0, scores.shape[1] if scores.ndim == 2 else 0), np.float32)
    sorted_index, order = sort_stable(index)
    starts = run_starts(sorted_index)
    size = np.diff(np.r_[starts, len(index)])
    # most points lie in one set: copy their rows, reduce only the points covered several times
    scores = np.ascontiguousarray(scores, np.float32)
    fused = take_rows(scores, order[starts])
    multi = np.flatnonzero(size > 1)
    if len(multi):
        rows = expand_ranges(starts[multi], size[multi])
        fused[multi] = np.maximum.reduceat(take_rows(scores, order[rows]),
                                           np.r_[0, np.cumsum(size[multi])[:-1]], axis=0)
    return sorted_index[starts], fused


@register("fuser", "network_override")
class NetworkOverrideFuser(Fuser):
    """Args:
    rule: ``override`` (paper) or ``confidence`` (2023 code).
    override_threshold: with ``confidence``, network scores above it always win (0.3 in the 2023 SK config).
    """

    def __init__(self, rule: str = "override", override_threshold: float = 0.3) -> None:
        if rule not in ("override", "confidence"):
            raise ConfigError(f"fuser.rule={rule!r}: choose 'override' or 'confidence'")
        self.rule = rule
        self.override_threshold = float(override_threshold)

    def fuse(
        self, num_points: int, propagation: Propagation, batch: PointSetBatch, scores: SegmentationScores
    ) -> FusedLabels:
        if len(propagation.labels) != num_points:
            raise DataError(f"fuser: propagation covers {len(propagation.labels)} points, the scan has {num_points}")
        if len(batch) and (scores.scores.ndim != 2 or len(scores.scores) != len(batch)):
            raise DataError(
                f"fuser: the segmenter returned {len(scores.scores)} score rows for a batch of {len(batch)} points"
            )
        labels = propagation.labels.copy()
        confidences = propagation.confidences.copy()
        source = np.where(labels >= 0, FusedLabels.SOURCE_PROPAGATION, FusedLabels.SOURCE_NONE).astype(np.int8)
        if len(batch) and batch.scan_index is not None:
            on_scan = batch.scan_index >= 0
            covered, fused = max_scores_per_point(num_points, batch.scan_index[on_scan], scores.scores[on_scan])
            net_labels, net_conf = SegmentationScores(fused).labels_and_confidences()
            has_pred = net_labels >= 0
            if self.rule == "override":
                take = has_pred
            else:
                comp = np.where(net_conf > self.override_threshold, 1.0, net_conf)
                take = has_pred & ((comp >= confidences[covered]) | (labels[covered] < 0))
            idx = covered[take]
            labels[idx] = net_labels[take]
            confidences[idx] = net_conf[take]
            source[idx] = FusedLabels.SOURCE_NETWORK
        return FusedLabels(labels=labels, confidences=confidences, source=source)
