"""SRU-Net's inference fast path (scores copied to the current points only, sets merged on request)
against the plain forward."""

from __future__ import annotations

import numpy as np
import pytest

from labelprop.backbone import scored_rows
from labelprop.labelsets import load_label_set
from labelprop.stages import RunContext
from labelprop.types import PointSetBatch
from labelprop_srunet import SRUNetSmallSegmenter

TINY = dict(planes=(8, 16, 16, 16, 16, 16, 16, 16), init_dim=8, voxel_size=0.1, device="cpu")


def _segmenter(merge_sets: bool) -> SRUNetSmallSegmenter:
    seg = SRUNetSmallSegmenter(merge_sets=merge_sets, **TINY)
    seg.bind(RunContext(load_label_set("semantickitti"), seed=0))
    return seg


def _overlapping_batch(rng: np.random.Generator) -> PointSetBatch:
    """Two densified sets of one frame that share 300 points, as neighbouring clusters do."""
    shared = rng.uniform(0, 4, (300, 3))
    pts = np.concatenate([rng.uniform(0, 4, (500, 3)), shared, shared, rng.uniform(2, 6, (400, 3))]).astype(np.float32)
    scan_index = np.where(rng.random(len(pts)) < 0.4, rng.integers(0, 600, len(pts)), -1).astype(np.int64)
    scan_index[800:1100] = scan_index[500:800]  # the same points carry the same scan rows
    return PointSetBatch(points=pts, lengths=np.array([800, 700]), scan_index=scan_index)


def test_current_rows_match_the_full_forward():
    seg = _segmenter(merge_sets=False)
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.uniform(0, 4, (800, 3)), rng.uniform(0, 4, (700, 3)) + 50.0]).astype(np.float32)
    scan_index = np.where(rng.random(1500) < 0.4, rng.integers(0, 600, 1500), -1).astype(np.int64)
    batch = PointSetBatch(points=pts, lengths=np.array([800, 700]), scan_index=scan_index)
    rows = scored_rows(batch)
    fast, plain = seg.segment(batch).scores, seg.segment_reference(batch).scores
    np.testing.assert_allclose(fast[rows], plain[rows], rtol=0, atol=1e-5)
    assert not np.delete(fast, rows, axis=0).any()


def test_merged_sets_are_the_plain_forward_of_their_union():
    """merge_sets is exactly one set made of every row; a point in two sets gets one answer."""
    seg = _segmenter(merge_sets=True)
    batch = _overlapping_batch(np.random.default_rng(1))
    union = PointSetBatch(points=batch.points, lengths=np.array([len(batch)]), scan_index=batch.scan_index)
    rows = scored_rows(batch)
    fast, plain = seg.segment(batch).scores, seg.segment_reference(union).scores
    np.testing.assert_allclose(fast[rows], plain[rows], rtol=0, atol=1e-5)
    both = np.intersect1d(rows, np.arange(500, 800))
    assert len(both) > 0
    np.testing.assert_array_equal(fast[both], fast[both + 300])


@pytest.mark.parametrize("merge_sets", [False, True])
def test_training_never_merges_sets(merge_sets):
    """Training batches hold sets of different frames: prepare() keeps them apart either way."""
    seg = _segmenter(merge_sets)
    batch = _overlapping_batch(np.random.default_rng(2))
    assert seg.prepare(batch).num_sets == 2
