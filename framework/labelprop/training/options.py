"""The settings of ``labelprop-train`` beyond the stage groups: one dataclass per config node.

These dataclasses are the single source of the ``data``, ``optim``, ``loss`` and ``checkpoint``
nodes and of the top-level run keys: :func:`store_train_schema` (called by
:func:`labelprop.apps.common.store_configs` before any composition) stores :func:`train_schema` as
the config ``train_schema`` that ``conf/train.yaml`` starts from (so every key is typed and checked at composition), the train task builds them from the
composed config (:func:`labelprop.training.run.options_from`), and ``tools/gen_config_docs.py``
writes their table in docs/configuration.md from the ``Attributes`` below. numpy only: storing
the schema must not load torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from labelprop.errors import ConfigError
from labelprop.training.augment import Augmentation, Crop

TRAIN_SCHEMA = "train_schema"
"""ConfigStore name of :class:`TrainSettings` (the first entry of ``conf/train.yaml``'s defaults)."""

CLASS_WEIGHTS = ("frequency", "none")


def class_weights(frequencies: np.ndarray, scale: float = 100.0, clip: Tuple[float, float] = (0.05, 50.0)) -> np.ndarray:
    """``(C,)`` float32 cross-entropy weights from labelled-point counts per class.

    ``w_c = clip(1 / (scale * p_c), lo, hi)`` with ``p_c = n_c / sum(n)`` (the 2023
    code's formula, ``scale=100``, clip ``[0.05, 50]``). A class with no point gets
    ``hi`` (it never appears as a target, so its weight only matters if data change).
    """
    freq = np.asarray(frequencies, np.float64)
    total = freq.sum()
    lo, hi = float(clip[0]), float(clip[1])
    if total <= 0:
        return np.ones(len(freq), np.float32)
    p = freq / total
    with np.errstate(divide="ignore"):
        w = np.where(p > 0, 1.0 / (scale * p), hi)
    return np.clip(w, lo, hi).astype(np.float32)


@dataclass
class DataOptions:
    """The ``data`` node: which samples, how they are drawn, augmented and cached.

    Attributes:
        train_sequences: training sequences (null: ``dataset.sequences``).
        val_sequences: validation sequences (null or []: no validation; "best" is then the lowest train loss).
        sensor: sensor name recorded in the checkpoint (null: ``dataset.root``).
        min_labelled_points: labelprop mode: keep the clusters with more labelled points than this ...
        max_labelled_points: ... and fewer than this (null: no upper bound).
        batch_size: samples per batch and device (paper: 12).
        val_batch_size: validation samples per batch.
        num_workers: DataLoader workers (augmentation and the backbone's ``prepare`` run there).
        steps_per_epoch: batches per (virtual) epoch; validation and epoch checkpoints at its end.
        sampling: ``balanced`` (cycle over the classes present) or ``uniform`` (every sample alike).
        min_class_points: a sample "holds" a class with at least this many of its points.
        val_max_samples: null: every validation sample; else that many, evenly spaced.
        reflectivity: ``without`` (occupancy, the paper's), ``with``, ``dropout``, or null (keep
            ``segmenter.features``); docs/training.md, "Reflectivity modes".
        augment: the training augmentations (:class:`~labelprop.training.augment.Augmentation`).
        crop: training crops of large samples (:class:`~labelprop.training.augment.Crop`).
        cache: cache the samples on disk (false: generate them in memory in every run).
        cache_dir: the cache's root (relative to the launch directory).
    """

    train_sequences: Optional[List[str]] = None
    val_sequences: Optional[List[str]] = None
    sensor: Optional[str] = None
    min_labelled_points: int = 100
    max_labelled_points: Optional[int] = 20000
    batch_size: int = 12
    val_batch_size: int = 4
    num_workers: int = 4
    steps_per_epoch: int = 1000
    sampling: str = "balanced"
    min_class_points: int = 10
    val_max_samples: Optional[int] = None
    reflectivity: Optional[str] = "without"
    augment: Augmentation = field(default_factory=Augmentation)
    crop: Crop = field(default_factory=Crop)
    cache: bool = True
    cache_dir: str = ".cache/labelprop/samples"

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.val_batch_size < 1:
            raise ConfigError("data.batch_size and data.val_batch_size must be >= 1")
        if self.steps_per_epoch < 1:
            raise ConfigError("data.steps_per_epoch must be >= 1")
        if self.num_workers < 0:
            raise ConfigError("data.num_workers must be >= 0")


@dataclass
class OptimOptions:
    """The ``optim`` node: SGD with a per-step cosine annealing of the learning rate.

    Attributes:
        lr: initial learning rate (paper, SemanticKITTI: 0.005; nuScenes: 0.001).
        momentum: SGD momentum.
        weight_decay: SGD weight decay.
        min_lr: the learning rate at the end of the cosine.
        cosine_steps: the cosine's length in optimiser steps (null: ``trainer.max_steps``); afterwards
            the learning rate stays ``min_lr``.
    """

    lr: float = 0.005
    momentum: float = 0.98
    weight_decay: float = 1e-4
    min_lr: float = 0.0
    cosine_steps: Optional[int] = None


@dataclass
class LossOptions:
    """The ``loss`` node: Lovász-softmax + (class-weighted) cross-entropy, both ignoring -1.

    Attributes:
        lovasz_weight: weight of the Lovász-softmax term.
        ce_weight: weight of the cross-entropy term.
        class_weights: ``frequency`` (``w_c = clip(1 / (weight_scale * p_c), weight_min, weight_max)``
            from the training split's label counts) or ``none``.
        weight_scale: the formula's scale.
        weight_min: the smallest class weight.
        weight_max: the largest class weight.
    """

    lovasz_weight: float = 1.0
    ce_weight: float = 1.0
    class_weights: str = "frequency"
    weight_scale: float = 100.0
    weight_min: float = 0.05
    weight_max: float = 50.0

    def __post_init__(self) -> None:
        if self.class_weights not in CLASS_WEIGHTS:
            raise ConfigError(f"loss.class_weights={self.class_weights!r}: choose one of {', '.join(CLASS_WEIGHTS)}")

    def weights_for(self, frequencies: np.ndarray) -> Optional[np.ndarray]:
        """Cross-entropy class weights for the training split's label counts (None: unweighted)."""
        if self.class_weights == "none":
            return None
        return class_weights(frequencies, self.weight_scale, (self.weight_min, self.weight_max))


@dataclass
class CheckpointOptions:
    """The ``checkpoint`` node.

    Attributes:
        every_n_steps: ``last.ckpt`` cadence in steps (it is also written at every epoch end).
    """

    every_n_steps: int = 1000


@dataclass
class TrainSettings:
    """Every key of ``labelprop-train`` but the stage groups, ``trainer`` (Lightning's own) and ``hydra``.

    Attributes:
        seed: base seed: network initialisation, sampling, augmentations, stochastic stages.
        progress: tqdm bar while the training samples are generated.
        device: kept for symmetry with ``infer.yaml``: sample generation runs on the CPU and
            ``trainer.accelerator`` places the network.
        resume: true: continue from ``<hydra.run.dir>/checkpoints/last.ckpt``.
        overwrite: true: delete an earlier run's checkpoints, weights, metrics and logs in
            ``hydra.run.dir`` and start afresh.
        data: :class:`DataOptions`.
        optim: :class:`OptimOptions`.
        loss: :class:`LossOptions`.
        checkpoint: :class:`CheckpointOptions`.
    """

    seed: int = 0
    progress: bool = True
    device: str = "auto"
    resume: bool = False
    overwrite: bool = False
    data: DataOptions = field(default_factory=DataOptions)
    optim: OptimOptions = field(default_factory=OptimOptions)
    loss: LossOptions = field(default_factory=LossOptions)
    checkpoint: CheckpointOptions = field(default_factory=CheckpointOptions)


def train_schema() -> Dict[str, Any]:
    """The ConfigStore node of :class:`TrainSettings`: a plain mapping of its keys (so that the stage
    groups composed beside it are allowed) whose ``data``/``optim``/``loss``/``checkpoint`` values are
    structured configs (typed and closed: a misspelt key or a wrong type fails at composition)."""
    defaults = TrainSettings()
    return {f.name: (type(getattr(defaults, f.name)) if is_dataclass(getattr(defaults, f.name)) else getattr(defaults, f.name))
            for f in fields(TrainSettings)}


def store_train_schema() -> None:
    """Put :func:`train_schema` into Hydra's ConfigStore as :data:`TRAIN_SCHEMA`."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name=TRAIN_SCHEMA, node=train_schema(), provider="labelprop")
