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


EXPERIMENTS = {
    "ablation_dp": ("propagator.d_p", "0.1,0.3,0.6"),
    "ablation_kc": ("clusterer.num_clusters", "5,20,40"),
    "ablation_ns": ("accumulator.num_scans", "5,10,20,40"),
    "backbones": ("segmenter", "kpconv,srunet"),
    "baselines": ("pipeline", "labelprop,single_scan,pseudo_dense"),
    "slam_perturbations": ("odometry", "poses,noisy_poses"),
}


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_experiment_sweeps_compose(name):
    key, values = EXPERIMENTS[name]
    cfg = compose("infer", [f"experiment={name}", "dataset.root=/data"], return_hydra_config=True)
    assert str(cfg.hydra.sweeper.params[key]) == values
    # every swept value is itself a valid override
    for value in values.split(","):
        compose("infer", ["dataset.root=/data", f"{key}={value}"])


def test_every_experiment_file_is_tested():
    from pathlib import Path

    files = {p.stem for p in (Path(__file__).resolve().parents[1] / "conf" / "experiment").glob("*.yaml")}
    assert files == set(EXPERIMENTS)
