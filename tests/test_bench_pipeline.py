"""The whole-frame benchmark (suite ``pipeline``) at tiny size: its keys, and figures that agree with each other."""

from __future__ import annotations

import json

import numpy as np
import pytest

from labelprop.apps.bench import available_suites
from labelprop.bench import pipeline as bench
from labelprop.errors import ConfigError


def test_suite_is_registered():
    assert available_suites()["pipeline"].value == "labelprop.bench.pipeline:run"


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    from conftest import write_tiny_sequence

    root = tmp_path_factory.mktemp("pipeline_bench")
    write_tiny_sequence(root / "tiny", frames=4, points=3000)
    return bench.run(sequence_root=str(root / "tiny"), frames=4, num_scans=2, warmup=1, threads=1,
                     out_dir=str(root / "out")), root


def test_keys_and_consistent_figures(figures):
    fig, root = figures
    assert fig["segmenter"] == "srunet_small" and fig["device"] == "cpu"
    assert set(fig["methods"]) == {"labelprop", "single_scan", "pseudo_dense"}
    assert json.loads((root / "out" / "pipeline.json").read_text())["methods"].keys() == fig["methods"].keys()
    expected_stages = {
        "labelprop": {"odometry", "accumulator", "propagator", "clusterer", "densifier", "segmenter", "fuser"},
        "single_scan": {"segmenter", "fuser"},
        "pseudo_dense": {"odometry", "accumulator", "segmenter", "fuser"},
    }
    for name, m in fig["methods"].items():
        assert m["checkpoint"] == bench.DEFAULT_CHECKPOINTS[name]
        assert m["frames"] == 4 and m["frames_measured"] == 3
        assert set(m["ms_per_frame_median"]) == expected_stages[name] | {"other"}
        # every stage's mean and the unclaimed rest add up to the mean frame (same frames, same clock)
        assert sum(m["ms_per_frame_mean"].values()) == pytest.approx(m["frame_ms_mean"], rel=1e-9, abs=1e-6)
        assert m["ms_per_frame_mean"]["other"] >= -1e-6
        assert m["frame_cpu_ms_median"] > 0
        # Hz is frames over the measured frames' wall time: the mean frame's reciprocal
        assert m["hz"] == pytest.approx(1000.0 / m["frame_ms_mean"], rel=1e-9)
        # the segmenter's own steps fit in the segmenter stage
        steps = m["segmenter_steps_ms_median"]
        assert set(steps) == {"prepare", "forward", "scores"}
        assert sum(steps.values()) <= m["ms_per_frame_median"]["segmenter"] * 1.05 + 0.5
        assert m["peak_memory_mb"] > 0 and 0 <= m["miou"] <= 100
        assert m["scan_points_median"] == 3000
        cal = m["network_calibration"]
        assert cal["points"] > 0 and 0 <= cal["ece"] <= 1
        assert sum(r["points"] for r in cal["reliability"]) == cal["points"]
    # the baselines propagate nothing; single-scan sends exactly the scan, pseudo-dense the scan and its reference
    single, dense, lp = (fig["methods"][k] for k in ("single_scan", "pseudo_dense", "labelprop"))
    assert single["propagated_share"] == 0 and dense["propagated_share"] == 0
    assert single["network_points_median"] == 3000
    assert dense["network_points_median"] > 3000
    assert 0 <= lp["propagated_share"] <= 1
    # odometry timed apart: the dataset poses and KISS-ICP, with its error against them
    assert set(fig["odometry"]) == {"poses", "kiss_icp"}
    assert fig["odometry"]["poses"]["frames"] == 4 and fig["odometry"]["poses"]["ms_median"] >= 0
    assert fig["odometry"]["kiss_icp"]["translation_error_m_median"] >= 0
    # the table a person reads names every method with its Hz
    text = bench.summary(fig)
    for name, m in fig["methods"].items():
        assert f"{name:<13s} {m['hz']:6.2f}" in text
    # the picture beside the figures: one bar group per stage and the frame, a legend row per method
    from labelprop.viz import read_png

    img = read_png(root / "out" / "pipeline.png")
    assert img.ndim == 3 and img.shape[2] == 3 and img.shape[1] > 300
    np.testing.assert_array_equal(img, bench.chart(fig))
    # the machine's speed around the methods, as in the geometric suite
    assert fig["calibration_ms"]["start"] > 0 and fig["calibration_ms"]["end"] > 0
    assert f"{fig['calibration_ms']['start']:.1f} ms before the methods" in text


def test_propagation_shrinks_the_network_input(figures):
    """With the oracle segmenter the reference labels are confident, so 3DLabelProp propagates and sends
    fewer points to the network than there are in the scan's neighbourhood (the method's promise)."""
    _, root = figures
    fig = bench.run(sequence_root=str(root / "tiny"), frames=4, num_scans=2, warmup=1, methods=["labelprop"],
                    odometry=[], checkpoints={"labelprop": ""}, segmenter="ground_truth",
                    out_dir=str(root / "oracle"))
    lp = fig["methods"]["labelprop"]
    assert lp["propagated_share"] > 0.5
    assert lp["segmenter_steps_ms_median"] == {}  # the oracle records no network steps


def test_bad_options_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown method"):
        bench.run(sequence_root=str(tmp_path), methods=["nope"])
    with pytest.raises(ConfigError, match="warmup"):
        bench.run(sequence_root=str(tmp_path), frames=3, warmup=3)


def test_calibration_bins_and_ece():
    cal = bench.Calibration(bins=10)
    # 100 points at confidence 0.95, 90 right: calibrated; 100 at 0.55, 25 right: 0.30 over-confident
    conf = np.r_[np.full(100, 0.95), np.full(100, 0.55)].astype(np.float32)
    truth = np.zeros(200, np.int64)
    labels = np.r_[np.zeros(90), np.ones(10), np.zeros(25), np.ones(75)].astype(np.int64)
    truth_with_ignored = np.r_[truth, -1]
    cal.update(np.r_[conf, 0.99], np.r_[labels, 0], truth_with_ignored)  # the ignored point is not counted
    fig = cal.figures()
    assert fig["points"] == 200
    assert fig["ece"] == pytest.approx(0.5 * 0.05 + 0.5 * 0.30, abs=1e-6)
    assert fig["accuracy"] == pytest.approx(115 / 200)
    assert fig["above_half_share"] == 1.0
    rows = {tuple(r["bin"]): r for r in fig["reliability"]}
    assert rows[(0.9, 1.0)]["points"] == 100 and rows[(0.9, 1.0)]["accuracy"] == pytest.approx(0.9)
    assert rows[(0.5, 0.6)]["accuracy"] == pytest.approx(0.25)
    assert rows[(0.0, 0.1)]["accuracy"] is None
    assert bench.Calibration().figures() == {"points": 0}


def test_fit_temperature_recovers_the_temperature_that_made_the_scores():
    """Labels drawn from softmax(z); the scores handed over are softmax(z * 2) (too sharp) or
    softmax(z / 2) (too flat): the fit finds T = 2 and 0.5, which undo them."""
    rng = np.random.default_rng(0)
    z = rng.normal(0, 2.0, (20000, 5))
    p_true = np.exp(z) / np.exp(z).sum(1, keepdims=True)
    y = (p_true.cumsum(1) > rng.random((20000, 1))).argmax(1)
    for factor, expected in ((2.0, 2.0), (0.5, 0.5)):
        shown = np.exp(z * factor) / np.exp(z * factor).sum(1, keepdims=True)
        assert bench.fit_temperature(shown.astype(np.float32), y) == pytest.approx(expected, rel=0.08)
    with pytest.raises(ConfigError, match="no labelled"):
        bench.fit_temperature(p_true[:2], np.array([-1, -1]))
