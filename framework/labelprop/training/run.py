"""The ``labelprop-train`` task: config -> samples, module, Trainer; checkpoints, resume, metrics.json.

Run directory layout (``hydra.run.dir``, default ``runs/train/<date_time.microseconds-pid-random>``)::

    config.yaml                 resolved config (written by run_app)
    checkpoints/last.ckpt       Lightning checkpoint, every ``checkpoint.every_n_steps`` and at epoch ends
    checkpoints/best.ckpt       best ``val/miou`` (or lowest train loss without validation)
    segmenter_best.pt           best weights in the labelprop format: ``segmenter.checkpoint=PATH``
    metrics.json                best/last figures, validation report, throughput
    logs/                       CSV logs of Lightning

Every file is written under a temporary name and renamed into place. ``labelprop-train`` refuses a run
dir that already holds these outputs unless ``resume=true`` (continue it) or ``overwrite=true`` (remove
them, then start afresh).
"""

from __future__ import annotations

import dataclasses
import logging
import time
import typing
import warnings
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

from labelprop.errors import ConfigError
from labelprop.io.atomic import write_json

log = logging.getLogger(__name__)

META_KEYS = ("backbone", "num_classes", "label_set", "features")


def _plain(node: Any) -> Any:
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(node, (DictConfig, ListConfig)):
        return OmegaConf.to_container(node, resolve=True)
    return node


def _stage_cfg(cfg: Any, kind: str) -> Optional[Dict[str, Any]]:
    node = cfg.get(kind)
    return None if node is None else _plain(node)


def options_from(cls: type, node: Optional[Dict[str, Any]], path: str = "", strict: bool = False,
                 **values: Any) -> Any:
    """The dataclass ``cls`` built from a config mapping: each field from the key of its name when
    ``node`` has it (a nested dataclass from its sub-mapping, where every key must be a field), else
    its default; ``values`` win. With ``strict``, a key of ``node`` that is no field of ``cls`` is an
    error; without, it is left to its other readers.
    Values are converted to the field's type, so the dataclass, not a copy here, says what each
    setting is. ``path``: the node's name in the config, for the error."""
    node = dict(node or {})
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(node) - names) if strict else []
    if unknown:
        raise ConfigError(f"{path}.{unknown[0]}: no such setting; choose one of {', '.join(sorted(names))}")
    hints = typing.get_type_hints(cls)
    kwargs: Dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name in values:
            kwargs[f.name] = values[f.name]
        elif f.name in node:
            kwargs[f.name] = _converted(hints[f.name], node[f.name], f"{path}.{f.name}")
    return cls(**kwargs)


def _converted(hint: Any, value: Any, path: str) -> Any:
    """``value`` as the type ``hint`` says: a dataclass from a mapping, ``Optional[T]`` keeps None, and
    ``int``, ``float``, ``bool``, ``str`` are converted (other types are passed through)."""
    if value is None:
        return None
    if typing.get_origin(hint) is typing.Union:  # Optional[T]
        hint = next(a for a in typing.get_args(hint) if a is not type(None))
    if dataclasses.is_dataclass(hint):
        return options_from(hint, value, path=path, strict=True)
    return hint(value) if hint in (int, float, bool, str) else value


def sample_specs(cfg: Any, data: Optional[Any] = None) -> tuple:
    """(train spec, val spec or None) from the composed config; ``data``: its ``data`` node already read
    into :class:`~labelprop.training.options.DataOptions` (read here when None)."""
    from labelprop.training.options import DataOptions
    from labelprop.training.samples import GENERATION_STAGES, SampleSpec

    mode = str(cfg.pipeline.mode)
    if mode not in GENERATION_STAGES:
        raise ConfigError(f"pipeline.mode={mode!r}: choose labelprop, single_scan or pseudo_dense")
    if cfg.get("dataset") is None:
        raise ConfigError("no dataset chosen; set dataset=<name> dataset.root=...")
    dataset = _plain(cfg.dataset)
    if dataset.get("root") in (None, "???"):
        raise ConfigError("missing value for dataset.root; set it on the command line, e.g. dataset.root=...")
    dataset["root"] = str(Path(str(dataset["root"])).expanduser().resolve())  # the key must not depend on the cwd
    stages = {k: _stage_cfg(cfg, k) for k in GENERATION_STAGES[mode]}
    if data is None:
        data = options_from(DataOptions, _plain(cfg.data), path="data", strict=True)

    def spec(sequences: Optional[List[str]]) -> SampleSpec:
        ds = dict(dataset)
        if sequences is not None:
            ds["sequences"] = [str(s) for s in sequences]
        return SampleSpec(mode=mode, dataset=ds, stages=stages, min_labelled_points=data.min_labelled_points,
                          max_labelled_points=data.max_labelled_points, seed=int(cfg.seed))

    train = spec(data.train_sequences)
    val = spec(data.val_sequences) if data.val_sequences else None
    return train, val


def build_segmenter(cfg: Any, label_set: Any, registry: Any = None):
    """Instantiate and bind the trained segmenter (CPU; Lightning moves it)."""
    from labelprop.backbone import NetworkSegmenter
    from labelprop.registry import build
    from labelprop.stages import RunContext
    from labelprop.training.augment import features_for

    if cfg.get("segmenter") is None:
        names = registry.names("segmenter") if registry is not None else []
        trainable = [n for n in names if registry is not None and issubclass(registry.get("segmenter", n).cls, NetworkSegmenter)]
        raise ConfigError(f"no segmenter chosen; set segmenter=<backbone> (installed: {', '.join(trainable) or 'none'})")
    seg_cfg = _plain(cfg.segmenter)
    features = features_for(cfg.data.get("reflectivity"), seg_cfg.get("features", "occupancy"))
    overrides = {"device": "cpu"} if "device" in seg_cfg else {}
    if "features" in seg_cfg:
        overrides["features"] = features
    segmenter = build(seg_cfg, **overrides)
    if not isinstance(segmenter, NetworkSegmenter):
        raise ConfigError(f"segmenter {type(segmenter).__name__} has no network to train; choose a backbone "
                          "(a NetworkSegmenter, e.g. segmenter=kpconv_small)")
    segmenter.bind(RunContext(label_set=label_set, seed=int(cfg.seed), device="cpu"))
    return segmenter


def check_resume_checkpoint(path: Path, metadata: Dict[str, Any]) -> None:
    """Refuse a checkpoint made with another backbone, class count, label set or features (weights_only read)."""
    from labelprop.checkpoints import read_checkpoint

    ckpt = read_checkpoint(path)
    meta = ckpt.get("labelprop")
    if not isinstance(meta, dict):
        raise ConfigError(f"checkpoint {path} has no labelprop metadata; it was not written by labelprop-train")
    for key in META_KEYS + ("classes",):
        got, want = meta.get(key), metadata.get(key)
        if got != want:
            raise ConfigError(f"checkpoint {path} was made with {key}={got!r} but the config has {key}={want!r}; "
                              "resume only with the config of that run (see its config.yaml)")


def _throughput(module: Any, batch_size: int, world: int) -> Dict[str, Optional[float]]:
    times = module.step_times[2:] if len(module.step_times) > 4 else module.step_times
    if not times:
        return {"step_time_s": None, "samples_per_s": None}
    step = float(np.median(times))
    return {"step_time_s": round(step, 5), "samples_per_s": round(batch_size * world / step, 3)}


def train(cfg: Any, registry: Any = None, out_dir: Optional[Path] = None) -> Dict[str, Any]:
    """Train per ``cfg`` into ``out_dir`` (default: the working directory; ``labelprop-train`` gives
    its run dir); returns (and writes there) the metrics dict."""
    from labelprop.labelsets import load_label_set
    from labelprop.training.options import DataOptions, LossOptions, OptimOptions

    # the data settings first: a wrong or missing one is reported before Lightning's ~5 s import
    options = options_from(DataOptions, _plain(cfg.data), path="data", strict=True)
    train_spec, val_spec = sample_specs(cfg, options)
    try:
        label_set = load_label_set(train_spec.dataset.get("label_set", "semantickitti"))
    except ValueError as err:
        raise ConfigError(str(err)) from None

    import pytorch_lightning as pl
    import torch
    from pytorch_lightning.callbacks import ModelCheckpoint
    from pytorch_lightning.loggers import CSVLogger

    from labelprop.checkpoints import read_checkpoint, save_segmenter_weights, segmenter_metadata
    from labelprop.training.callbacks import LastCheckpoint
    from labelprop.training.checkpoint_io import AtomicCheckpointIO
    from labelprop.training.datamodule import LabelpropDataModule
    from labelprop.training.module import SegmenterModule

    out = Path(out_dir) if out_dir is not None else Path.cwd()
    out.mkdir(parents=True, exist_ok=True)
    ckpt_dir = out / "checkpoints"
    seed = int(cfg.seed)
    pl.seed_everything(seed, workers=True, verbose=False)  # before the segmenter: its initial weights
    segmenter = build_segmenter(cfg, label_set, registry)

    # samples are generated by Lightning's prepare_data (local rank 0, then a barrier) and opened in setup
    dm = LabelpropDataModule(train_spec, val_spec, segmenter, options, seed=seed, progress=bool(cfg.progress))

    tcfg = _plain(cfg.trainer)
    max_steps = int(tcfg.get("max_steps", -1))
    cosine = cfg.optim.get("cosine_steps")
    cosine = int(cosine) if cosine is not None else (max_steps if max_steps > 0 else options.steps_per_epoch)
    optim = options_from(OptimOptions, _plain(cfg.optim), path="optim", strict=True, cosine_steps=cosine)
    loss = options_from(LossOptions, _plain(cfg.loss), path="loss", strict=True)

    metadata = segmenter_metadata(segmenter)
    metadata.update({"classes": list(label_set.classes), "reflectivity": options.reflectivity,
                     "sensor": str(options.sensor or train_spec.dataset.get("root", "")),
                     "seed": seed, "pipeline_mode": train_spec.mode})
    module = SegmenterModule(segmenter, optim, loss, metadata, label_set.classes)

    ckpt_path = None
    if bool(cfg.get("resume", False)):
        last = ckpt_dir / "last.ckpt"
        if not last.is_file():
            raise ConfigError(f"resume=true but {last} does not exist; point hydra.run.dir at the interrupted run")
        check_resume_checkpoint(last, metadata)
        ckpt_path = str(last)
        log.info("resuming from %s", last)

    has_val = val_spec is not None
    every = int(cfg.checkpoint.every_n_steps)
    best_cb = ModelCheckpoint(dirpath=ckpt_dir, filename="best", monitor="val/miou" if has_val else "train/loss",
                              mode="max" if has_val else "min", save_top_k=1, save_last=False,
                              enable_version_counter=False, save_on_train_epoch_end=not has_val)
    last_cb = LastCheckpoint(ckpt_dir / "last.ckpt", every_n_steps=every)
    trainer_kwargs = dict(tcfg)
    trainer_kwargs.setdefault("plugins", [AtomicCheckpointIO()])  # every .ckpt written atomically
    trainer_kwargs.update(
        default_root_dir=str(out), callbacks=[best_cb, last_cb], use_distributed_sampler=False,
        logger=CSVLogger(str(out), name="logs", version=_log_version(out / "logs")), enable_model_summary=False,
    )
    if not has_val:
        trainer_kwargs["limit_val_batches"] = 0
    try:
        trainer = pl.Trainer(**trainer_kwargs)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"trainer settings: {err}") from None

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        # our sampler resumes mid-epoch from global_step (see labelprop.training.sampling); Lightning cannot know
        warnings.filterwarnings("ignore", message=".*resuming from a checkpoint that ended before the epoch ended.*")
        if ckpt_path is not None:  # resuming: the checkpoints of the run it continues are expected there
            warnings.filterwarnings("ignore", message=".*Checkpoint directory .* exists and is not empty.*")
        trainer.fit(module, datamodule=dm, ckpt_path=ckpt_path, weights_only=True)
    seconds = time.perf_counter() - t0
    if dm.train_store is None and options.cache:  # ddp_spawn: this process did not set up the data
        dm.setup("fit")
    weights = module.class_weights
    if weights is None and dm.train_store is not None and loss.class_weights == "frequency":
        weights = torch.as_tensor(loss.weights_for(dm.class_frequencies()))

    metrics: Dict[str, Any] = {
        "seed": seed, "pipeline_mode": train_spec.mode, "backbone": metadata["backbone"], "features": metadata["features"],
        "reflectivity": options.reflectivity,
        "train_samples": len(dm.train_store) if dm.train_store is not None else None,
        "val_samples": len(dm.val_store) if dm.val_store is not None else (None if val_spec is not None else 0),
        "global_step": int(trainer.global_step), "epochs": int(trainer.current_epoch),
        "train_loss": _metric(trainer, "train/loss"), "fit_seconds": round(seconds, 3),
        "world_size": int(trainer.world_size), "resumed": ckpt_path is not None,
        "class_weights": None if weights is None else [round(float(w), 4) for w in weights.tolist()],
        "cache": {"train": str(dm.train_store.folder) if dm.train_store is not None and dm.train_store.folder else None,
                  "val": str(dm.val_store.folder) if dm.val_store is not None and dm.val_store.folder else None},
    }
    metrics.update(_throughput(module, options.batch_size, int(trainer.world_size)))
    if trainer.global_rank != 0:
        return metrics
    if (ckpt_dir / "last.ckpt").is_file():  # authoritative under ddp_spawn, where this process did not train
        metrics["global_step"] = int(read_checkpoint(ckpt_dir / "last.ckpt").get("global_step", metrics["global_step"]))
    best_path = Path(best_cb.best_model_path) if best_cb.best_model_path else ckpt_dir / "last.ckpt"
    if not best_path.is_file():
        best_path = ckpt_dir / "last.ckpt"
    metrics["best_checkpoint"] = str(best_path) if best_path.is_file() else None
    metrics["last_checkpoint"] = str(ckpt_dir / "last.ckpt") if (ckpt_dir / "last.ckpt").is_file() else None
    metrics["best_score"] = None if best_cb.best_model_score is None else round(float(best_cb.best_model_score), 4)
    metrics["best_monitor"] = best_cb.monitor
    metrics["validation"] = module.val_report
    if best_path.is_file():  # export the best weights in the labelprop format
        state = read_checkpoint(best_path)["state_dict"]
        net_state = {k[len("network."):]: v for k, v in state.items() if k.startswith("network.")}
        segmenter.network.load_state_dict(net_state)
        export = out / "segmenter_best.pt"
        save_segmenter_weights(segmenter, export, extra={k: metadata[k] for k in ("classes", "reflectivity", "sensor",
                                                                                    "pipeline_mode")}
                               | {"step": metrics["global_step"], "best_score": metrics["best_score"]})
        metrics["segmenter_weights"] = str(export)
    write_json(out / "metrics.json", metrics)
    log.info("training done: step %d, %s=%s; weights %s", metrics["global_step"], best_cb.monitor,
             metrics["best_score"], metrics.get("segmenter_weights"))
    return metrics


def _log_version(folder: Path) -> str:
    """``version_<n>``: a new CSV log folder per launch, so a resumed run keeps the earlier logs."""
    n = len(list(folder.glob("version_*"))) if folder.is_dir() else 0
    return f"version_{n}"


def _metric(trainer: Any, key: str) -> Optional[float]:
    value = trainer.callback_metrics.get(key)
    return None if value is None else round(float(value), 6)
