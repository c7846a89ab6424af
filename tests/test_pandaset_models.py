"""The P64-trained PandaSet models (docs/results.md, "PandaSet") and the label-set support they need.

The label-set and checkpoint tests run anywhere; the real-data ones read the 40 PandaSet frames of
``../shared/data/real/pandaset-002-40f`` in place and skip when they are absent.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import REAL_DATA, run_in_process

from labelprop.labelsets import load_label_set

REAL_PANDASET = REAL_DATA / "pandaset-002-40f"
SHIPPED = {"labelprop": "pandaset_p64", "single_scan": "pandaset_p64_single_scan",
           "pseudo_dense": "pandaset_p64_pseudo_dense"}
LABEL_SET = "pandaset-sk-ps"


@pytest.fixture
def real_pandaset() -> Path:
    """The 40 real PandaSet frames of sequence 002; read in place, never copied."""
    pytest.importorskip("pandas", reason="dataset=pandaset needs pandas (pip install 'labelprop[pandaset]')")
    if not (REAL_PANDASET / "002" / "lidar" / "00.pkl.gz").is_file():
        pytest.skip(f"PandaSet frames not found at {REAL_PANDASET} "
                    "(set LABELPROP_REAL_DATA to the folder holding them)")
    return REAL_PANDASET


# ----------------------------------------------------------------------------- the derived label set
def test_pandaset_in_the_sk_ps_classes_is_the_pairs_target_side():
    derived, pair = load_label_set(LABEL_SET), load_label_set("sk-ps")
    assert not derived.is_cross_dataset and derived.derived_from == "sk-ps"
    assert derived.classes == pair.classes and derived.dynamic == pair.dynamic and derived.static == pair.static
    raw = np.arange(43)
    np.testing.assert_array_equal(derived.to_train(raw), pair.to_train(raw))
    # PandaSet ids, read through the pair's target map: Road and Driveway are driveable ground, smoke is ignored
    assert [derived.classes[i] for i in derived.to_train(np.array([7, 12, 41, 13, 30]))] == \
        ["driveable-ground", "driveable-ground", "manmade", "4-wheeled", "pedestrian"]
    assert derived.to_train(np.array([1]))[0] == -1
    # every class writes a PandaSet raw id that reads back as that class
    ids = np.arange(derived.num_classes)
    np.testing.assert_array_equal(derived.to_train(derived.to_raw(ids)), ids)
    assert derived.raw_ids == load_label_set("pandaset").raw_ids == "pandaset"
    assert load_label_set("semantickitti").raw_ids == "semantickitti"


def test_a_derived_set_takes_its_map_from_the_pair_only(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nfrom_pair: sk-ps\nlearning_map: {0: null}\n")
    with pytest.raises(ValueError, match="drop \\['learning_map'\\]"):
        load_label_set(str(bad))
    native = tmp_path / "native.yaml"
    native.write_text("name: native\nfrom_pair: pandaset\n")
    with pytest.raises(ValueError, match="must name a cross-dataset set"):
        load_label_set(str(native))


# ----------------------------------------------------------------------------- the checkpoint's label set
def _checkpoint(path: Path, label_set: str) -> Path:
    from labelprop.checkpoints import save_segmenter_weights
    from labelprop.registry import Registry
    from labelprop.stages import RunContext

    seg = Registry.discover().get("segmenter", "kpconv_small").cls(device="cpu")
    seg.bind(RunContext(label_set=load_label_set(label_set)))
    save_segmenter_weights(seg, path)
    return path


def _infer_cfg(checkpoint: str, *extra: str):
    from labelprop.api import compose

    return compose("infer", ["dataset=pandaset", "dataset.root=/nonexistent", "segmenter=kpconv_small",
                             f"segmenter.checkpoint={checkpoint}", *extra])


def test_a_checkpoint_trained_in_a_set_of_the_same_raw_ids_sets_the_runs_label_set(tmp_path):
    from labelprop.apps.build import checkpoint_label_set

    ckpt = str(_checkpoint(tmp_path / "m.pt", LABEL_SET))
    assert checkpoint_label_set(_infer_cfg(ckpt)) == LABEL_SET  # the reader's default is `pandaset`
    assert checkpoint_label_set(_infer_cfg(ckpt, f"dataset.label_set={LABEL_SET}")) is None  # nothing to change
    assert checkpoint_label_set(_infer_cfg(ckpt, "evaluation.label_set=sk-ps")) is None  # the user decides
    # a model of another dataset's classes is not adopted: the loader refuses it as before
    sk = str(_checkpoint(tmp_path / "sk.pt", "semantickitti"))
    assert checkpoint_label_set(_infer_cfg(sk)) is None


# ----------------------------------------------------------------------------- the shipped models on real data
@pytest.mark.parametrize("name", SHIPPED.values())
def test_shipped_pandaset_checkpoints_load_by_name_in_their_label_set(name):
    from labelprop.checkpoints import read_checkpoint
    from labelprop.registry import Registry
    from labelprop.stages import RunContext

    seg = Registry.discover().get("segmenter", "kpconv_small").cls(checkpoint=name, device="cpu")
    meta = read_checkpoint(seg.resolve_checkpoint(name))
    assert meta["label_set"] == LABEL_SET and meta["extra"]["sensor"] == "pandar64"
    seg.bind(RunContext(label_set=load_label_set(LABEL_SET)))
    assert seg.network.num_classes == 8


def _constant_miou(labels: np.ndarray, num_classes: int) -> float:
    """mIoU (%) of the best constant answer: every point gets the most frequent class (IoU n_k / N, others 0)."""
    counts = np.bincount(labels[labels >= 0], minlength=num_classes)
    return 100.0 * counts.max() / counts.sum() / int((counts > 0).sum())


@pytest.mark.parametrize("sensor", ["pandar64", "pandar_gt"])
def test_the_single_scan_model_beats_the_constant_answer_on_validation_frames(real_pandaset, sensor):
    """The single-scan model on two whole validation scans (frames 32 and 38) of each sensor.

    Floor: the best constant answer (the majority class everywhere), which is above uniform chance
    (1/8 of the points right). Margin: 10 mIoU points. The frames hold ~100k (P64) and ~60k (PFF)
    labelled points each, so the mIoU moves by far less than that between library builds; a model
    that learnt the street from P64 scores well above it on both sensors (docs/results.md), and
    one that answers a single class, or is loaded into the wrong classes, does not.
    """
    from labelprop.datasets.pandaset import PandaSetDataset
    from labelprop.metrics import ConfusionMatrix
    from labelprop.registry import Registry
    from labelprop.stages import RunContext
    from labelprop.types import PointSetBatch

    label_set = load_label_set(LABEL_SET)
    dataset = PandaSetDataset(root=str(real_pandaset), sequences=["002"], sensor=sensor, label_set=LABEL_SET)
    seg = Registry.discover().get("segmenter", "kpconv_small").cls(checkpoint=SHIPPED["single_scan"], device="cpu")
    seg.bind(RunContext(label_set=label_set))
    confusion, labels_seen = ConfusionMatrix(label_set.num_classes), []
    for frame in (32, 38):
        scan = dataset.read("002", frame)
        scores = seg.segment(PointSetBatch(points=scan.points, lengths=np.array([len(scan)]))).scores
        assert scores.shape == (len(scan), 8) and np.allclose(scores.sum(axis=1), 1.0, atol=1e-4)
        confusion.update(scan.labels, scores.argmax(axis=1))
        labels_seen.append(scan.labels)
    miou = 100.0 * confusion.miou()
    floor = _constant_miou(np.concatenate(labels_seen), label_set.num_classes)
    assert miou > floor + 10.0, (miou, floor)


def test_the_issues_command_labels_a_real_pandar_gt_frame_with_the_cluster_model(real_pandaset, tmp_path,
                                                                                monkeypatch, capsys):
    """The issue's command as written (one frame, to keep it short): the checkpoint's label set is taken.

    labelprop-infer's ``main`` runs in this process with the command's arguments (no interpreter start)."""
    out = tmp_path / "run"
    proc = run_in_process(["labelprop-infer", "dataset=pandaset", f"dataset.root={real_pandaset}",
                           'dataset.sequences=["002"]', "dataset.sensor=pandar_gt", "segmenter=kpconv_small",
                           "segmenter.checkpoint=pandaset_p64", "dataset.first_frame=30", "dataset.num_frames=1",
                           "segmenter.device=cpu", "progress=false", f"hydra.run.dir={out}"], monkeypatch, capsys)
    assert proc.returncode == 0, proc.stderr[-2000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["label_set"] == LABEL_SET and metrics["frames"] == 1
    assert metrics["no_prediction_points"] == 0 and metrics["miou"] is not None
    predictions = sorted((out / "sequences" / "002" / "predictions").glob("*.label"))
    assert len(predictions) == 1
