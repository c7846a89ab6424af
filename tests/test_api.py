"""The in-process API composes the same config tree as the console scripts."""

import pytest

from labelprop.api import compose, infer
from labelprop.errors import PluginError


def test_compose_and_infer_in_process(tiny_sequence, tmp_path):
    cfg = compose("infer", [f"dataset.root={tiny_sequence}", "pipeline=single_scan"])
    assert cfg.pipeline.mode == "single_scan" and cfg.segmenter._target_.endswith("GroundTruthSegmenter")
    metrics = infer([f"dataset.root={tiny_sequence}", "pipeline=single_scan", "progress=false"], out_dir=tmp_path)
    assert metrics["miou"] == 100.0 and (tmp_path / "metrics.json").exists()
    assert len(list((tmp_path / "sequences/00/predictions").glob("*.label"))) == 4


def test_unknown_stage_in_api_raises():
    with pytest.raises(PluginError, match="unknown odometry 'nope'"):
        compose("infer", ["odometry=nope"])
