"""Training the real backbones (kpconv_small, srunet_small) for a few steps; skipped when not installed."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from labelprop.training.run import train

from conftest import write_tiny_sequence
from training_helpers import compose_train, make_registry

BACKBONES = ("kpconv_small", "srunet_small")


@pytest.fixture(scope="module")
def registry():
    return make_registry()


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    return write_tiny_sequence(tmp_path_factory.mktemp("bbseq") / "tiny", frames=3, points=1000)


@pytest.mark.parametrize("backbone", BACKBONES)
@pytest.mark.parametrize("mode", ["labelprop", "single_scan", "pseudo_dense"])
def test_real_backbone_fast_dev_run(seq, tmp_path, registry, backbone, mode):
    if backbone not in registry.names("segmenter"):
        pytest.skip(f"segmenter {backbone} is not installed")
    cfg = compose_train(seq, tmp_path, f"segmenter={backbone}", "trainer.fast_dev_run=true", "data.batch_size=1",
                        "data.val_batch_size=1", mode=mode)
    metrics = train(cfg, registry, out_dir=tmp_path / "run")
    assert metrics["backbone"] == backbone and metrics["train_samples"] > 0
    assert metrics["train_loss"] is not None and metrics["train_loss"] == metrics["train_loss"]  # finite, not NaN


REAL_STAGES = {"accumulator": "voxel_window", "propagator": "radius_vote", "clusterer": "kmeans", "densifier": "subvoxel"}


def test_labelprop_samples_with_real_geometric_stages(seq, tmp_path, registry):
    missing = [f"{k}={v}" for k, v in REAL_STAGES.items() if v not in registry.names(k)]
    if missing:
        pytest.skip(f"not installed yet: {', '.join(missing)}")
    cfg = compose_train(seq, tmp_path, "trainer.fast_dev_run=true",
                        *[f"{k}={v}" for k, v in REAL_STAGES.items()], "data.min_labelled_points=0")
    metrics = train(cfg, registry, out_dir=tmp_path / "run")
    assert metrics["train_samples"] > 0 and metrics["pipeline_mode"] == "labelprop"


@pytest.mark.slow
def test_cli_trains_and_resumes_with_default_stages(seq, tmp_path, registry, monkeypatch, capsys):
    """``labelprop-train`` end to end (single_scan, kpconv_small): run, stop, resume=true continues the run.

    The first run calls the app's ``main`` in this process (no second ~10 s interpreter start with torch and
    Lightning); the resume is a new ``labelprop-train`` process, as after a stopped run."""
    from conftest import run_cli, run_in_process
    import json

    missing = [f"{k}={v}" for k, v in REAL_STAGES.items() if v not in registry.names(k)]
    if missing or "kpconv_small" not in registry.names("segmenter"):
        pytest.skip("default stages or kpconv_small not installed")
    run = tmp_path / "run"
    args = ["labelprop-train", f"dataset.root={seq}", 'dataset.sequences=["00"]', "segmenter=kpconv_small",
            "pipeline=single_scan",
            "trainer=cpu_debug", "data.num_workers=0", "data.batch_size=2", "data.steps_per_epoch=2",
            'data.val_sequences=["00"]', "data.val_max_samples=2", "data.min_labelled_points=0",
            f"data.cache_dir={tmp_path / 'cache'}", "progress=false", f"hydra.run.dir={run}"]
    first = run_in_process(args + ["trainer.max_steps=1", "optim.cosine_steps=2"], monkeypatch, capsys)
    assert first.returncode == 0, first.stderr[-2000:]
    second = run_cli(args + ["trainer.max_steps=2", "optim.cosine_steps=2", "resume=true"], timeout=300)
    assert second.returncode == 0, second.stderr[-2000:]
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["resumed"] and metrics["global_step"] == 2
    assert (run / "segmenter_best.pt").is_file() and (run / "config.yaml").is_file()
    assert sorted(p.name for p in (run / "logs").iterdir()) == ["version_0", "version_1"]
    ck = torch.load(run / "segmenter_best.pt", weights_only=True)
    assert ck["backbone"] == "kpconv_small" and ck["num_classes"] == 19
    assert all(torch.isfinite(v).all() for v in ck["state_dict"].values() if v.is_floating_point())
    from labelprop.labelsets import load_label_set
    from labelprop.stages import RunContext

    seg = registry.get("segmenter", "kpconv_small").cls(checkpoint=str(run / "segmenter_best.pt"), device="cpu")
    seg.bind(RunContext(label_set=load_label_set("semantickitti")))  # what segmenter.checkpoint=PATH does
