"""``labelprop-infer ... evaluation.label_set=<pair>`` on a small synthetic run.

The tiny sequence (tests/conftest.py) has, per frame, 1000 road points (raw 40),
500 wall points (raw 50, building) and 500 moving-car points (raw 252); the
oracle segmenter in single-scan mode predicts each point's SemanticKITTI class,
so every expected number below follows from those counts.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from labelprop.labelsets import load_label_set
from labelprop.runner import RunStats

from conftest import run_in_process

FRAMES, ROAD, WALL, CAR = 4, 1000, 500, 500


def _infer(tiny_sequence, run, monkeypatch, capsys, *extra):
    """``labelprop-infer`` on the tiny sequence, its ``main`` called in this process (no interpreter start)."""
    return run_in_process(["labelprop-infer", f"dataset.root={tiny_sequence}", "pipeline=single_scan",
                           "segmenter=ground_truth", "progress=false", f"hydra.run.dir={run}", *extra],
                          monkeypatch, capsys)


def test_a_shipped_pair_scores_in_its_classes_and_ignores_unmapped_targets(tiny_sequence, tmp_path, monkeypatch,
                                                                           capsys):
    run = tmp_path / "run"
    res = _infer(tiny_sequence, run, monkeypatch, capsys, "evaluation.label_set=dglss-sk-sk")
    assert res.returncode == 0, res.stderr
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["label_set"] == "dglss-sk-sk"
    assert metrics["evaluation"] == {"label_set": "dglss-sk-sk", "source": "semantickitti",
                                     "target": "semantickitti", "unmapped_prediction_points": 0}
    assert metrics["classes"] == list(load_label_set("dglss-sk-sk").classes)
    # buildings are DGLSS background: ignored, so only road and car points are scored
    assert metrics["evaluated_points"] == FRAMES * (ROAD + CAR)
    assert metrics["iou"]["car"] == 100.0 and metrics["iou"]["drivable-surface"] == 100.0
    assert metrics["iou"]["pedestrian"] is None and metrics["miou"] == 100.0
    # prediction files hold the model's (source) raw ids
    from labelprop.io import semantickitti as skio
    pred = skio.read_labels(run / "sequences/00/predictions/000000.label")
    assert sorted(np.unique(pred).tolist()) == [10, 40, 50]


def test_a_source_class_with_no_common_class_counts_as_an_error(tiny_sequence, tmp_path):
    sk = load_label_set("semantickitti")
    source_map = {c: None for c in sk.classes}
    source_map.update(car="vehicle", road="ground")  # building has no common class
    pair = tmp_path / "toy-pair.yaml"
    pair.write_text(
        "name: toy-pair\nsource: semantickitti\ntarget: semantickitti\nclasses: [vehicle, ground, structure]\n"
        "source_map: {" + ", ".join(f"{k}: {'null' if v is None else v}" for k, v in source_map.items()) + "}\n"
        "target_map: {" + ", ".join(f"{r}: null" for r in sk.learning_map) + ", 10: vehicle, 252: vehicle, "
        "40: ground, 50: structure}\n")
    from labelprop.api import infer

    run = tmp_path / "run"
    infer([f"dataset.root={tiny_sequence}", "pipeline=single_scan", "segmenter=ground_truth", "progress=false",
           f"evaluation.label_set={pair}"], out_dir=run)
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["label_set"] == "toy-pair"
    assert metrics["evaluated_points"] == FRAMES * (ROAD + WALL + CAR)
    assert metrics["iou"] == {"vehicle": 100.0, "ground": 100.0, "structure": 0.0}
    assert metrics["miou"] == pytest.approx(200.0 / 3, abs=1e-3)
    assert metrics["no_prediction_points"] == FRAMES * WALL
    assert metrics["evaluation"]["unmapped_prediction_points"] == FRAMES * WALL
    assert metrics["accuracy"] == pytest.approx(100.0 * (ROAD + CAR) / (ROAD + WALL + CAR), abs=1e-3)


def test_a_pair_of_another_target_fails_in_one_line(tiny_sequence, tmp_path, monkeypatch, capsys):
    res = _infer(tiny_sequence, tmp_path / "run", monkeypatch, capsys, "evaluation.label_set=sk-ps")
    assert res.returncode == 1, res.stderr
    assert res.stderr.strip().splitlines()[-1] == (
        "labelprop: error: evaluation.label_set=sk-ps scores pandaset ground truth but the dataset reads "
        "semantickitti labels; choose a set whose target is semantickitti: cl-ns-sk, cl-sk-sk, dglss-sk-sk, "
        "lidog-ns-sk, lidog-sk-sk, ns-sk")
    assert not (tmp_path / "run" / "metrics.json").exists()


@pytest.mark.parametrize("name, message", [
    ("nuscenes", "evaluation.label_set=nuscenes is a native label set"),
    ("ns-sk", "segmenter=ground_truth predicts semantickitti classes, but evaluation.label_set=ns-sk scores "
              "nuscenes predictions"),
    ("nope", "evaluation.label_set: unknown label set 'nope'"),
])
def test_unusable_pairs_are_config_errors(tiny_sequence, tmp_path, name, message):
    from labelprop.api import infer
    from labelprop.errors import ConfigError

    with pytest.raises(ConfigError) as err:
        infer([f"dataset.root={tiny_sequence}", "pipeline=single_scan", "segmenter=ground_truth", "progress=false",
               f"evaluation.label_set={name}"], out_dir=tmp_path / "run")
    assert message in str(err.value)
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_run_stats_refuse_a_pair_of_another_source():
    from labelprop.errors import ConfigError

    with pytest.raises(ConfigError, match="sk-ps scores semantickitti predictions, but the pipeline predicts in "
                                          "nuscenes"):
        RunStats(load_label_set("nuscenes"), evaluation=load_label_set("sk-ps"))
