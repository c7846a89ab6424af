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

from typing import Optional, Tuple

import numpy as np

from labelprop.errors import ConfigError, DataError
from labelprop.geometry import run_starts, sort_stable, take_rows
from labelprop.registry import register
from labelprop.stages import Fuser
from labelprop.types import FusedLabels, PointSetBatch, Propagation, SegmentationScores


def max_scores_per_point(
    num_points: int, index: np.ndarray, scores: np.ndarray, rows: Optional[np.ndarray] = None
) -> Tuple[np.ndarray, np.ndarray]:
    """Per-class maximum of score rows grouped by ``index`` ``(P,)`` in ``[0, num_points)``.

    ``scores`` is ``(P, C)``, entry ``i`` being row ``i``; or, with ``rows`` ``(P,)`` int64, any
    ``(Q, C)`` array whose row ``rows[i]`` belongs to entry ``i`` (no copy of the selected rows).
    Returns ``(covered (K,) int64 point ids, fused (K, C) float32)``. Vectorised:
    one sort, a row copy for every point, then one ``np.maximum`` pass per extra covering set.
    """
    if len(index) == 0:
        return np.zeros(0, np.int64), np.zeros((0, scores.shape[1] if scores.ndim == 2 else 0), np.float32)
    sorted_index, order = sort_stable(index)
    if rows is not None:
        order = np.asarray(rows, np.int64)[order]  # entries in index order -> their score rows
    starts = run_starts(sorted_index)
    size = np.diff(np.r_[starts, len(index)])
    # most points lie in one set: copy their rows; the points covered several times then take the
    # maximum with their 2nd, 3rd, ... row in turn (a point is in few sets, so a few passes over ever
    # fewer points: 4x faster than a reduceat over 10k short segments)
    scores = np.ascontiguousarray(scores, np.float32)
    fused = take_rows(scores, order[starts])
    multi = np.flatnonzero(size > 1)
    rank = 1
    while len(multi):
        fused[multi] = np.maximum(fused[multi], take_rows(scores, order[starts[multi] + rank]))
        rank += 1
        multi = multi[size[multi] > rank]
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
            on_scan = np.flatnonzero(batch.scan_index >= 0)  # the reference points of the sets carry no label
            covered, fused = max_scores_per_point(num_points, batch.scan_index[on_scan], scores.scores, rows=on_scan)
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
