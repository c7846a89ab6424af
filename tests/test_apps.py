"""The Hydra apps end to end: overrides, validation, multirun, run-dir files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from labelprop.io import semantickitti as skio

from conftest import run_cli, run_in_process


def test_infer_ground_truth_on_real_scans(real_kitti, tmp_path, monkeypatch, capsys):
    """The foundation's done-when: six real scans, three labelled, oracle segmenter, mIoU 100."""
    run = tmp_path / "run"
    res = run_in_process([
        "labelprop-infer", "dataset=semantickitti", f"dataset.root={real_kitti}", 'dataset.sequences=["00"]',
        "pipeline=single_scan", "odometry=poses", "segmenter=ground_truth", f"hydra.run.dir={run}",
    ], monkeypatch, capsys)
    assert res.returncode == 0, res.stderr
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["miou"] == 100.0
    assert metrics["frames"] == 6 and metrics["frames_labelled"] == 3 and metrics["frames_unlabelled"] == 3
    assert metrics["unlabelled_frames_skipped_in_metric"] == ["00/000003", "00/000004", "00/000005"]
    assert "3 frame(s) without labels skipped in the metric" in res.stderr + res.stdout
    labels = sorted((run / "sequences/00/predictions").glob("*.label"))
    assert [p.stem for p in labels] == [f"{i:06d}" for i in range(6)]
    # predictions are SemanticKITTI raw ids, one per point of the scan
    pred = skio.read_labels(labels[0])
    gt = skio.read_labels(real_kitti / "sequences/00/labels/000000.label")
    assert len(pred) == len(gt)
    assert (run / "config.yaml").read_text().count("root: " + str(real_kitti)) == 1


def test_type_errors_and_unknown_keys_fail_at_composition(tiny_sequence, tmp_path, monkeypatch, capsys):
    # one console-script process (its whole stderr is the one line); the other answers in this process
    bad_type = run_in_process(["labelprop-infer", f"dataset.root={tiny_sequence}", "fuser.override_threshold=abc",
                               f"hydra.run.dir={tmp_path / 'a'}"], monkeypatch, capsys)
    assert bad_type.returncode != 0
    assert "override_threshold" in bad_type.stderr and "abc" in bad_type.stderr
    assert not (tmp_path / "a" / "metrics.json").exists()
    unknown = run_in_process(["labelprop-infer", f"dataset.root={tiny_sequence}", "fuser.not_a_key=1",
                              f"hydra.run.dir={tmp_path / 'b'}"], monkeypatch, capsys)
    assert unknown.returncode != 0 and "not_a_key" in unknown.stderr
    missing_root = run_cli(["labelprop-infer", f"hydra.run.dir={tmp_path / 'c'}"])
    assert missing_root.returncode == 1
    assert missing_root.stderr.strip() == (
        "labelprop: error: missing value for dataset.root; set it on the command line, e.g. dataset.root=..."
    )
    no_tree = run_in_process(["labelprop-infer", f"dataset.root={tmp_path / 'nowhere'}",
                              f"hydra.run.dir={tmp_path / 'd'}"], monkeypatch, capsys)
    assert no_tree.returncode == 1 and "no 'sequences' folder" in no_tree.stderr.strip().splitlines()[-1]


def test_multirun_sweep_writes_one_run_dir_per_job(tiny_sequence, tmp_path, monkeypatch, capsys):
    sweep = tmp_path / "sweep"
    res = run_in_process(["labelprop-infer", "-m", f"dataset.root={tiny_sequence}", "pipeline=single_scan",
                          "fuser.rule=override,confidence", f"hydra.sweep.dir={sweep}", "progress=false"],
                         monkeypatch, capsys)
    assert res.returncode == 0, res.stderr
    for job in ("0", "1"):
        metrics = json.loads((sweep / job / "metrics.json").read_text())
        assert metrics["miou"] == 100.0
    assert "rule: confidence" in (sweep / "1" / "config.yaml").read_text()


def test_data_error_is_one_line(tmp_path, monkeypatch, capsys):
    seq = tmp_path / "sequences/00"
    skio.write_points(seq / "velodyne/000000.bin", np.zeros((5, 3), np.float32))
    skio.write_labels(seq / "labels/000000.label", np.zeros(4, np.uint32))
    res = run_in_process(["labelprop-infer", f"dataset.root={tmp_path}", "pipeline=single_scan",
                          f"hydra.run.dir={tmp_path / 'run'}"], monkeypatch, capsys)
    assert res.returncode == 1
    assert res.stderr.strip().splitlines()[-1].startswith("labelprop: error: ")
    assert "000000.label: 4 labels but its scan has 5 points" in res.stderr
    assert "Traceback" not in res.stderr


@pytest.mark.parametrize("app", ["labelprop-plugins"])
def test_help(app):
    res = run_cli([app, "--help"])
    assert res.returncode == 0 and "usage" in res.stdout.lower()
