"""labelprop.training: the three sample modes, loss, resume, NaN stop, checkpoint refusal, cache keys, sampling."""

from __future__ import annotations

import csv
import json
import logging
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from labelprop.errors import ConfigError
from labelprop.training.augment import Augmentation, Crop
from labelprop.training.losses import lovasz_softmax, training_loss
from labelprop.training.module import TrainingDiverged
from labelprop.training.run import sample_specs, train
from labelprop.training.samples import Sample, cache_key, load_or_generate
from labelprop.training.options import class_weights
from labelprop.training.sampling import ClassIndex, DrawSampler

from conftest import run_cli, run_in_process, write_tiny_sequence
from training_helpers import compose_train, make_registry, net_state


@pytest.fixture(scope="module")
def registry():
    return make_registry()


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    return write_tiny_sequence(tmp_path_factory.mktemp("trainseq") / "tiny", frames=5, points=1500)


def _train(seq, tmp, registry, *overrides, mode="labelprop", run="run"):
    cfg = compose_train(seq, tmp, *overrides, mode=mode)
    return train(cfg, registry, out_dir=tmp / run)


# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["labelprop", "single_scan", "pseudo_dense"])
def test_fast_dev_run_each_mode(seq, tmp_path, registry, mode):
    metrics = _train(seq, tmp_path, registry, "trainer.fast_dev_run=true", mode=mode)
    assert metrics["pipeline_mode"] == mode and metrics["train_samples"] > 0
    if mode != "labelprop":  # one sample per labelled frame
        assert metrics["train_samples"] == 5
    folder = Path(metrics["cache"]["train"])
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["format"] == "labelprop-samples/1" and manifest["num_samples"] == metrics["train_samples"]
    assert folder.name.startswith(mode + "-")
    assert np.isfinite(metrics["train_loss"])


def test_labelprop_samples_carry_ground_truth_on_every_point(seq, tmp_path, registry):
    cfg = compose_train(seq, tmp_path, "data.cache=false")
    spec, _ = sample_specs(cfg)
    store = load_or_generate(spec, cache=False, cache_dir=None, progress=False)
    labelled = store.index[:, 4]
    assert len(store) > 5 and (labelled > 10).all()
    sample = store.get(int(np.argmax((store.index[:, 1] - labelled))))
    cur = store.arrays["current"]
    assert cur.min() == 0 and cur.max() == 1  # clusters hold reference (past) points too
    # reference points carry ground truth: every point of the tiny street is labelled
    assert (store.arrays["labels"] >= 0).all() and (sample.labels >= 0).all()


def test_cluster_bounds_filter(seq, tmp_path, registry):
    cfg = compose_train(seq, tmp_path, "data.min_labelled_points=10", "data.max_labelled_points=200")
    spec, _ = sample_specs(cfg)
    store = load_or_generate(spec, cache=False, cache_dir=None, progress=False)
    stats = store.manifest["stats"]
    assert stats["too_large"] > 0 and len(store) == stats["sets"] - stats["too_large"] - stats["too_small"]
    assert ((store.index[:, 4] > 10) & (store.index[:, 4] < 200)).all()


def test_loss_falls_on_tiny_sequence(seq, tmp_path, registry):
    metrics = _train(seq, tmp_path, registry, "trainer.max_steps=60", "optim.lr=0.05", "data.batch_size=4",
                     "data.steps_per_epoch=30", "checkpoint.every_n_steps=30", "data.augment.probability=0",
                     "data.val_max_samples=20")
    rows = list(csv.DictReader((tmp_path / "run" / "logs" / "version_0" / "metrics.csv").read_text().splitlines()))
    losses = [float(r["train/loss"]) for r in rows if r.get("train/loss")]
    assert len(losses) >= 50
    first, last = np.mean(losses[:10]), np.mean(losses[-10:])
    assert last < 0.7 * first, (first, last)
    assert metrics["validation"]["miou"] > 0
    assert metrics["class_weights"][8] == pytest.approx(0.05)  # road: frequent, clipped at weight_min
    # the exported weights load through segmenter.checkpoint=PATH at inference
    from labelprop.labelsets import load_label_set
    from labelprop.stages import RunContext
    from training_helpers import TinyMLPSegmenter

    seg = TinyMLPSegmenter(checkpoint=metrics["segmenter_weights"], device="cpu")
    seg.bind(RunContext(label_set=load_label_set("semantickitti")))
    ref = net_state(Path(metrics["best_checkpoint"]))
    assert all(torch.equal(seg.network.state_dict()[k[len("network."):]], v) for k, v in ref.items())
    assert metrics["samples_per_s"] > 0 and metrics["step_time_s"] > 0


def test_resume_equals_uninterrupted_run(seq, tmp_path, registry):
    # the cosine length is fixed explicitly: by default it follows trainer.max_steps, which the stop changes
    common = ["data.batch_size=2", "data.steps_per_epoch=4", "optim.lr=0.02", "optim.cosine_steps=7"]
    full = _train(seq, tmp_path, registry, "trainer.max_steps=7", *common, run="full")
    part = _train(seq, tmp_path, registry, "trainer.max_steps=3", *common, run="part")  # stopped mid-epoch
    assert part["global_step"] == 3
    resumed = _train(seq, tmp_path, registry, "trainer.max_steps=7", "resume=true", *common, run="part")
    assert resumed["resumed"] and resumed["global_step"] == full["global_step"] == 7
    a = torch.load(tmp_path / "full/checkpoints/last.ckpt", weights_only=True)
    b = torch.load(tmp_path / "part/checkpoints/last.ckpt", weights_only=True)
    assert a["global_step"] == b["global_step"] == 7
    for k, v in a["state_dict"].items():
        assert torch.allclose(v, b["state_dict"][k], atol=1e-6), k
    mom_a = a["optimizer_states"][0]["state"]
    mom_b = b["optimizer_states"][0]["state"]
    for k in mom_a:
        assert torch.allclose(mom_a[k]["momentum_buffer"], mom_b[k]["momentum_buffer"], atol=1e-6)
    assert a["lr_schedulers"][0]["last_epoch"] == b["lr_schedulers"][0]["last_epoch"] == 7


def test_nan_loss_stops_without_corrupting_best(seq, tmp_path, registry):
    with pytest.raises(TrainingDiverged, match="training loss is nan at step 5"):
        _train(seq, tmp_path, registry, "segmenter.nan_after=5", "trainer.max_steps=20", "data.steps_per_epoch=2")
    ckpts = tmp_path / "run" / "checkpoints"
    for name in ("best.ckpt", "last.ckpt"):
        ck = torch.load(ckpts / name, weights_only=True)
        assert ck["global_step"] <= 5
        assert all(torch.isfinite(v).all() for v in ck["state_dict"].values())
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_resume_refuses_mismatched_checkpoint(seq, tmp_path, registry):
    _train(seq, tmp_path, registry, "trainer.max_steps=2")
    with pytest.raises(ConfigError, match="backbone='tiny_mlp' but the config has backbone='tiny_mlp_b'"):
        _train(seq, tmp_path, registry, "resume=true", "segmenter=tiny_mlp_b")
    small = tmp_path / "small.yaml"
    small.write_text("name: small\nclasses: [car, road, building]\ndynamic: [car]\n"
                     "learning_map: {0: null, 10: car, 252: car, 40: road, 50: building}\n")
    with pytest.raises(ConfigError, match="num_classes=19 but the config has num_classes=3"):
        _train(seq, tmp_path, registry, "resume=true", f"dataset.label_set={small}")
    with pytest.raises(ConfigError, match="features='occupancy' but the config has features='intensity'"):
        _train(seq, tmp_path, registry, "resume=true", "data.reflectivity=with")


def test_resume_refuses_unsafe_pickle(seq, tmp_path, registry):
    last = tmp_path / "run" / "checkpoints" / "last.ckpt"
    last.parent.mkdir(parents=True)

    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    torch.save({"labelprop": {}, "payload": Evil()}, last)
    with pytest.raises(ConfigError, match="cannot be loaded safely"):
        _train(seq, tmp_path, registry, "resume=true")


def test_cache_key_invalidation(seq, tmp_path, registry):
    spec, val = sample_specs(compose_train(seq, tmp_path))
    same, _ = sample_specs(compose_train(seq, tmp_path))
    moved, _ = sample_specs(compose_train(seq, tmp_path, "propagator.d_p=0.5"))
    other_seq, _ = sample_specs(compose_train(seq, tmp_path, 'data.train_sequences=["01"]'))
    bounds, _ = sample_specs(compose_train(seq, tmp_path, "data.min_labelled_points=50"))
    assert cache_key(spec) == cache_key(same)
    assert len({cache_key(s) for s in (spec, moved, other_seq, bounds)}) == 4
    cache = tmp_path / "cache"
    first = load_or_generate(spec, True, cache, progress=False)
    stamp = (first.folder / "points.f32").stat().st_mtime_ns
    again = load_or_generate(same, True, cache, progress=False)
    assert again.folder == first.folder and (again.folder / "points.f32").stat().st_mtime_ns == stamp
    changed = load_or_generate(moved, True, cache, progress=False)
    assert changed.folder != first.folder and changed.manifest["spec"]["stages"]["propagator"]["d_p"] == 0.5
    assert sorted(p.name for p in cache.iterdir()) == sorted([first.folder.name, changed.folder.name])
    # an interrupted generation leaves no folder that could be mistaken for a finished one
    assert not any(".tmp-" in p.name for p in cache.iterdir())
    # memory-mapped store pickles without its arrays and reads the same samples
    clone = pickle.loads(pickle.dumps(first))
    assert np.array_equal(clone.get(3).points, first.get(3).points)


def test_balanced_sampler_skips_missing_class(caplog):
    counts = np.array([[50, 0, 0, 12], [0, 0, 30, 0], [5, 0, 40, 20]])  # class 1 has no sample
    with caplog.at_level(logging.INFO, logger="labelprop.training.sampling"):
        index = ClassIndex.build(counts, min_points=10, class_names=["a", "b", "c", "d"])
    assert "skips 1 class(es)" in caplog.text and ": b" in caplog.text
    assert index.present.tolist() == [0, 2, 3]
    sampler = DrawSampler(3, index, batch_size=3, steps_per_epoch=4, seed=0)
    pairs = list(sampler)
    assert len(pairs) == len(sampler) == 12
    for draw, sample in pairs:
        cls = index.present[draw % 3]
        assert counts[sample, cls] >= 10
    # ranks draw disjoint sets; a resumed sampler continues exactly where it stopped
    r0 = DrawSampler(3, index, 3, 4, 0, rank=0, world_size=2)
    r1 = DrawSampler(3, index, 3, 4, 0, rank=1, world_size=2)
    assert not {d for d, _ in r0} & {d for d, _ in r1}
    resumed = DrawSampler(3, index, 3, 4, 0, start_batch=2)
    assert list(resumed) == pairs[6:]
    nothing = ClassIndex.build(np.zeros((2, 3), np.int64))
    assert list(DrawSampler(2, nothing, 1, 2, 0))  # no class has a sample: falls back to uniform, no crash


def test_class_weights_formula():
    w = class_weights(np.array([900, 99, 1, 0]), scale=100, clip=(0.05, 50))
    p = np.array([0.9, 0.099, 0.001])
    assert np.allclose(w[:3], np.clip(1 / (100 * p), 0.05, 50), rtol=1e-5)
    assert w[3] == 50 and w[2] == 10.0


def test_lovasz_ignores_unlabelled_points():
    torch.manual_seed(0)
    logits = torch.randn(50, 4, requires_grad=True)
    labels = torch.randint(0, 4, (50,))
    probas = torch.softmax(logits, 1)
    base = lovasz_softmax(probas, labels)
    labels_ign = torch.cat([labels, torch.full((20,), -1)])
    probas_ign = torch.cat([probas, torch.softmax(torch.randn(20, 4), 1)])
    assert torch.allclose(base, lovasz_softmax(probas_ign, labels_ign))
    perfect = torch.nn.functional.one_hot(labels, 4).float()
    assert lovasz_softmax(perfect, labels).item() == pytest.approx(0.0, abs=1e-7)
    # brute force for one class: Lovász equals 1 - IoU on a hard (0/1) prediction
    hard = torch.nn.functional.one_hot((labels + (torch.arange(50) % 5 == 0).long()) % 4, 4).float()
    pred = hard.argmax(1)
    ious = [((pred == c) & (labels == c)).sum() / ((pred == c) | (labels == c)).sum() for c in labels.unique()]
    assert lovasz_softmax(hard, labels).item() == pytest.approx(1 - float(torch.stack(ious).mean()), abs=1e-6)
    loss = training_loss(logits, labels_ign[:50])
    loss.backward()
    assert torch.isfinite(logits.grad).all()
    assert training_loss(logits, torch.full((50,), -1)).item() == 0.0


def test_augmentation_seeded_switchable_and_reflectivity_dropout():
    rng = np.random.default_rng(0)
    s = Sample(points=rng.normal(size=(100, 3)).astype(np.float32), intensity=rng.uniform(size=100).astype(np.float32),
               labels=np.zeros(100, np.int64), is_current=np.ones(100, bool))
    aug = Augmentation()
    a, b = aug.apply(s, 0, 7, None), aug.apply(s, 0, 7, None)
    assert np.array_equal(a.points, b.points)
    off = Augmentation(rotation=False, scale=False, noise=False)
    assert np.allclose(off.apply(s, 0, 7, None).points, s.points, atol=1e-6)
    moved = [not np.allclose(aug.apply(s, 0, d, None).points, s.points) for d in range(40)]
    assert 0 < sum(moved) < 40
    dropped = [np.all(aug.apply(s, 0, d, "dropout").intensity == 1.0) for d in range(200)]
    assert 0.35 < np.mean(dropped) < 0.65
    assert not any(np.all(aug.apply(s, 0, d, "with").intensity == 1.0) for d in range(20))


def test_crop_keeps_a_ball_around_a_point_of_the_draws_class():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-20, 20, size=(5000, 3)).astype(np.float32)
    labels = np.where(pts[:, 0] > 15, 3, 0).astype(np.int64)  # class 3: a thin slab at x > 15
    labels[:50] = -1
    s = Sample(points=pts, intensity=np.arange(5000, dtype=np.float32), labels=labels, is_current=np.ones(5000, bool))
    crop = Crop(radius=4.0, max_points=100000)
    for draw in range(10):
        c = crop.apply(s, 0, draw, target_class=3)
        rows = c.intensity.astype(np.int64)  # intensity carried each point's row: the crop is a subset
        assert np.array_equal(pts[rows], c.points) and np.array_equal(labels[rows], c.labels)
        # the crop is exactly the 4 m ball around some point of class 3
        ball_of = [set(np.flatnonzero(np.square(pts - pts[i]).sum(1) <= 16.0)) for i in np.flatnonzero(labels == 3)]
        assert set(rows.tolist()) in ball_of
    assert np.array_equal(crop.apply(s, 0, 4, 3).points, crop.apply(s, 0, 4, 3).points)  # seeded by (seed, draw)
    capped = Crop(radius=100.0, max_points=300).apply(s, 0, 0, None)
    assert len(capped.points) == 300
    assert Crop().apply(s, 0, 0, 3) is s  # disabled by default
    with pytest.raises(ConfigError, match="crop.radius"):
        Crop(radius=0.0)


def test_single_scan_training_with_crops(seq, tmp_path, registry):
    metrics = _train(seq, tmp_path, registry, "data.crop.radius=3.0", "data.crop.max_points=200", "trainer.max_steps=2",
                     mode="single_scan")
    assert metrics["train_samples"] == 5 and np.isfinite(metrics["train_loss"])
    with pytest.raises(ConfigError, match="crop.max_points"):
        _train(seq, tmp_path, registry, "data.crop.radius=3.0", "data.crop.max_points=0", "trainer.max_steps=1",
               mode="single_scan", run="bad")


def test_reflectivity_with_trains_on_intensity(seq, tmp_path, registry):
    metrics = _train(seq, tmp_path, registry, "data.reflectivity=dropout", "trainer.max_steps=2", mode="single_scan")
    assert metrics["features"] == "intensity" and metrics["reflectivity"] == "dropout"
    ck = torch.load(metrics["segmenter_weights"], weights_only=True)
    assert ck["features"] == "intensity" and ck["extra"]["reflectivity"] == "dropout"


def test_cli_reports_missing_root(tmp_path, monkeypatch, capsys):
    res = run_in_process(["labelprop-train", f"hydra.run.dir={tmp_path / 'r'}"], monkeypatch, capsys)
    assert res.returncode != 0
    assert res.stderr.strip().splitlines()[-1].startswith("labelprop: error:")


def test_a_missing_dataset_root_is_reported_before_lightning_is_imported(tmp_path, monkeypatch, registry):
    """A missing or wrong data setting costs the user no Lightning import (~5 s) before its error."""
    import sys

    from labelprop.api import compose
    from labelprop.training.run import train

    cfg = compose("train", ["dataset=semantickitti"], registry=registry)
    monkeypatch.setitem(sys.modules, "pytorch_lightning", None)  # importing it now raises ImportError
    with pytest.raises(ConfigError, match="missing value for dataset.root"):
        train(cfg, registry, out_dir=tmp_path / "run")
    assert not (tmp_path / "run").exists()  # nothing written for a run that cannot start


def test_ddp_two_processes_on_cpu(seq, tmp_path, registry):
    metrics = _train(seq, tmp_path, registry, "trainer.accelerator=cpu", "trainer.devices=2",
                     "trainer.strategy=ddp_spawn", "trainer.max_steps=3", "data.steps_per_epoch=3")
    ck = torch.load(tmp_path / "run/checkpoints/last.ckpt", weights_only=True)
    assert ck["global_step"] == 3 and metrics["world_size"] == 2
    assert (tmp_path / "run" / "metrics.json").exists()


def test_dropout_checkpoint_runs_with_occupancy_on_other_sensors(seq, tmp_path, registry):
    from labelprop.labelsets import load_label_set
    from labelprop.stages import RunContext
    from training_helpers import TinyMLPSegmenter

    ctx = RunContext(label_set=load_label_set("semantickitti"))
    drop = _train(seq, tmp_path, registry, "data.reflectivity=dropout", "trainer.max_steps=1", mode="single_scan",
                  run="drop")
    TinyMLPSegmenter(features="occupancy", checkpoint=drop["segmenter_weights"], device="cpu").bind(ctx)
    TinyMLPSegmenter(features="intensity", checkpoint=drop["segmenter_weights"], device="cpu").bind(ctx)
    with_ = _train(seq, tmp_path, registry, "data.reflectivity=with", "trainer.max_steps=1", mode="single_scan",
                   run="with")
    with pytest.raises(ConfigError, match="features='intensity' but the config has features='occupancy'"):
        TinyMLPSegmenter(features="occupancy", checkpoint=with_["segmenter_weights"], device="cpu").bind(ctx)


def test_crashed_run_resumes_to_the_uninterrupted_result(seq, tmp_path, registry):
    """A run that dies mid-epoch (here: a fault injected at step 5) resumes from last.ckpt to the same weights."""
    from labelprop.errors import LabelpropError

    common = ["data.batch_size=2", "data.steps_per_epoch=3", "optim.lr=0.02", "optim.cosine_steps=8",
              "trainer.max_steps=8"]
    _train(seq, tmp_path, registry, *common, run="full")
    with pytest.raises(LabelpropError):  # the app prints it as one line
        _train(seq, tmp_path, registry, *common, "segmenter.nan_after=5", run="crash")
    assert torch.load(tmp_path / "crash/checkpoints/last.ckpt", weights_only=True)["global_step"] == 5
    _train(seq, tmp_path, registry, *common, "resume=true", run="crash")
    a = net_state(tmp_path / "full/checkpoints/last.ckpt")
    b = net_state(tmp_path / "crash/checkpoints/last.ckpt")
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)


def test_training_sweep_runs_jobs_in_parallel_with_the_joblib_launcher(seq, tmp_path):
    # the "sweeps run in parallel through a Hydra launcher plugin": two jobs in two worker processes
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher", reason="hydra-joblib-launcher not installed")
    sweep = tmp_path / "sweep"
    res = run_cli(["labelprop-train", "-m", f"dataset.root={seq}", "pipeline=single_scan", "segmenter=srunet_small",
                   "trainer.fast_dev_run=true", "trainer.accelerator=cpu", "data.num_workers=0", "data.batch_size=1",
                   f"data.cache_dir={tmp_path / 'cache'}", "progress=false", "seed=0,1", "hydra/launcher=joblib",
                   "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={sweep}"], timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Joblib.Parallel(n_jobs=2" in (res.stdout + res.stderr)
    seeds = sorted(json.loads((sweep / job / "metrics.json").read_text())["seed"] for job in ("0", "1"))
    assert seeds == [0, 1]


def test_options_come_from_their_dataclasses():
    """The train task builds its option dataclasses from the config by their fields (no copy of each
    setting): values converted to the fields' types, nested groups checked key by key, defaults kept."""
    from labelprop.errors import ConfigError
    from labelprop.training.options import DataOptions, LossOptions, OptimOptions
    from labelprop.training.run import options_from

    data = {"batch_size": "3", "val_max_samples": None, "augment": {"noise_sigma": 0.01}, "crop": {"radius": 4},
            "train_sequences": ["00"]}
    opts = options_from(DataOptions, data, path="data", strict=True)
    assert opts.batch_size == 3 and opts.val_max_samples is None and opts.train_sequences == ["00"]
    assert opts.augment.noise_sigma == 0.01 and opts.augment.rotation is True and opts.crop.radius == 4.0
    assert opts.num_workers == DataOptions().num_workers
    with pytest.raises(ConfigError, match="data.augment.nosie_sigma"):
        options_from(DataOptions, {"augment": {"nosie_sigma": 0.01}}, path="data")
    with pytest.raises(ConfigError, match="data.bach_size"):
        options_from(DataOptions, {"bach_size": 3}, path="data", strict=True)
    optim = options_from(OptimOptions, {"lr": 0.01}, cosine_steps=7)
    assert (optim.lr, optim.cosine_steps, optim.momentum) == (0.01, 7, 0.98)
    with pytest.raises(ConfigError, match="loss.class_weights"):
        options_from(LossOptions, {"class_weights": "inverse"}, path="loss")


def test_train_config_is_the_dataclasses():
    """conf/train.yaml writes no setting of its own: the composed data/optim/loss/checkpoint nodes and
    run keys are exactly the dataclasses' defaults, and the schema types them, so a misspelt key or a
    wrong type fails at composition, before any sample is generated."""
    import dataclasses

    from hydra.errors import ConfigCompositionException
    from omegaconf import OmegaConf

    from labelprop.api import compose
    from labelprop.training.options import TrainSettings

    cfg = compose("train", ["dataset.root=/nonexistent"])
    expected = dataclasses.asdict(TrainSettings())
    assert {k: OmegaConf.to_container(cfg[k]) if OmegaConf.is_config(cfg[k]) else cfg[k] for k in expected} == expected
    assert compose("train", ["dataset.root=/x", "data.augment.noise_sigma=0.02"]).data.augment.noise_sigma == 0.02
    for bad in ("data.batch_size=twelve", "data.bach_size=3", "optim.learning_rate=0.1"):
        with pytest.raises(ConfigCompositionException):
            compose("train", ["dataset.root=/x", bad])
