"""Confusion matrix / IoU and label sets as data."""

from __future__ import annotations

import numpy as np
import pytest

from labelprop.labelsets import load_label_set
from labelprop.metrics import ConfusionMatrix


def test_no_prediction_counts_as_error():
    cm = ConfusionMatrix(3)
    gt = np.array([0, 0, 1, 1, 2, -1])
    pred = np.array([0, -1, 1, 0, 2, 1])  # one missing prediction, one wrong, an ignored gt
    cm.update(gt, pred)
    iou = cm.iou()
    # class 0: tp 1, gt 2 (one with no prediction), predicted 2 -> 1 / (2 + 2 - 1)
    assert iou[0] == pytest.approx(1 / 3)
    assert iou[1] == pytest.approx(1 / 2)  # tp 1, gt 2, pred 1
    assert iou[2] == pytest.approx(1.0)
    assert cm.no_prediction() == 1 and cm.total == 5


def test_absent_classes_skipped_in_miou_and_frames_accumulate():
    one = ConfusionMatrix(4)
    parts = ConfusionMatrix(4)
    rng = np.random.default_rng(0)
    gts, preds = rng.integers(0, 3, 1000), rng.integers(-1, 3, 1000)
    one.update(gts, preds)
    for g, p in zip(np.array_split(gts, 7), np.array_split(preds, 7)):
        parts.update(g, p)
    assert np.array_equal(one.matrix, parts.matrix)
    assert np.isnan(one.iou()[3])
    assert one.miou() == pytest.approx(np.mean(one.iou()[:3]))


def test_semantickitti_map_folds_moving_classes():
    ls = load_label_set("semantickitti")
    assert ls.num_classes == 19 and ls.classes[0] == "car" and ls.classes[18] == "traffic-sign"
    train = ls.to_train(np.array([10, 252, 31, 253, 60, 40, 52, 0, 1, 99, 259, 1234]))
    car, bicyclist, road, ov = 0, 6, 8, 4
    assert train.tolist() == [car, car, bicyclist, bicyclist, road, road, -1, -1, -1, -1, ov, -1]
    assert ls.dynamic_ids.tolist() == list(range(8))
    assert ls.to_raw(np.array([0, 8, 4, -1])).tolist() == [10, 40, 20, 0]
    # every class's written raw id maps back onto the class
    assert np.array_equal(ls.to_train(ls.to_raw(np.arange(19))), np.arange(19))


def test_bad_label_set_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: bad\nclasses: [a, b]\nlearning_map: {1: a, 2: c}\n")
    with pytest.raises(ValueError, match=r"bad.yaml: class 'c' is not in 'classes'"):
        load_label_set(str(path))
    with pytest.raises(ValueError, match="unknown label set 'nope'"):
        load_label_set("nope")
