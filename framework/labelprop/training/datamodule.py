"""LightningDataModule over the samples of the three pipeline modes.

``prepare_data`` (local rank 0) generates or reuses the cached samples;
``setup`` opens them (or, with ``cache=false``, generates them in memory in each
process). Training batches come from :class:`~labelprop.training.sampling.DrawSampler`
(class-balanced, deterministic per draw, sharded by rank); each DataLoader
worker augments its samples and runs the segmenter's CPU ``prepare``.
"""

from __future__ import annotations

import copy
import logging
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

import numpy as np
import pytorch_lightning as pl
import torch
from torch.utils.data import DataLoader, Dataset

from labelprop.errors import ConfigError
from labelprop.training.augment import Augmentation, Crop
from labelprop.training.options import DataOptions
from labelprop.training.sampling import ClassIndex, DrawSampler
from labelprop.training.samples import Sample, SampleSpec, SampleStore, concat_samples, load_or_generate

log = logging.getLogger(__name__)


class TrainDraws(Dataset):
    """Map-style dataset indexed by ``(draw, sample_index)``; crops (optional), augments and applies
    reflectivity dropout. ``sampler`` tells each draw's target class (the crop centre's class)."""

    def __init__(self, store: SampleStore, augment: Augmentation, seed: int, reflectivity: Optional[str],
                 crop: Optional[Crop] = None, sampler: Optional[DrawSampler] = None) -> None:
        self.store, self.augment, self.seed, self.reflectivity = store, augment, int(seed), reflectivity
        self.crop, self.sampler = crop or Crop(), sampler

    def __len__(self) -> int:
        return len(self.store)

    def __getitem__(self, item: Any) -> Sample:
        draw, index = int(item[0]), int(item[1])
        sample = self.store.get(index)
        if self.crop.enabled:
            target = self.sampler.class_of(draw) if self.sampler is not None else None
            sample = self.crop.apply(sample, self.seed, draw, target)
        return self.augment.apply(sample, self.seed, draw, self.reflectivity)


class EvalSamples(Dataset):
    """The given samples of a store, unaugmented (validation uses the training sensor's reflectivity)."""

    def __init__(self, store: SampleStore, indices: np.ndarray) -> None:
        self.store, self.indices = store, np.asarray(indices, np.int64)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int) -> Sample:
        return self.store.get(int(self.indices[i]))


class PrepareCollate:
    """Stacks samples into one :class:`PointSetBatch` and runs the segmenter's ``prepare`` (in the worker).

    Holds a shallow copy of the segmenter without its network, so workers never
    receive the weights. Returns a dict: ``prepared`` (backbone-specific),
    ``labels`` ``(P,)`` int64, ``is_current`` ``(P,)`` bool, ``lengths`` ``(B,)`` int64.
    """

    def __init__(self, segmenter: Any, in_worker: bool = False) -> None:
        seg = copy.copy(segmenter)
        seg.network = None
        if in_worker and hasattr(seg, "neighbor_workers"):  # one thread per DataLoader worker (KPConv's KD-trees)
            seg.neighbor_workers = 1
        self.segmenter = seg

    def __call__(self, samples: Sequence[Sample]) -> Dict[str, Any]:
        batch = concat_samples([s.to_batch() for s in samples])
        prepared = self.segmenter.prepare(batch)
        return {"prepared": prepared, "labels": torch.from_numpy(batch.labels.astype(np.int64)),
                "is_current": torch.from_numpy(batch.is_current.astype(bool)),
                "lengths": torch.from_numpy(batch.lengths.astype(np.int64))}


class LabelpropDataModule(pl.LightningDataModule):
    """Samples for ``pipeline.mode`` in {labelprop, single_scan, pseudo_dense}.

    Args:
        train_spec / val_spec: what decides each split's samples (val None: no validation).
        segmenter: the bound NetworkSegmenter (its ``prepare`` runs in workers).
        options: batch sizes, sampling, augmentation, cache.
        seed: base seed of sampling and augmentation.
        progress: a tqdm bar while samples are generated (on the main process).
    """

    def __init__(self, train_spec: SampleSpec, val_spec: Optional[SampleSpec], segmenter: Any,
                 options: DataOptions, seed: int = 0, progress: bool = True) -> None:
        super().__init__()
        self.train_spec, self.val_spec = train_spec, val_spec
        self.segmenter = segmenter
        self.options = options
        self.seed = int(seed)
        self.progress = bool(progress)
        self.train_store: Optional[SampleStore] = None
        self.val_store: Optional[SampleStore] = None
        self.class_index: Optional[ClassIndex] = None

    # ----- data ---------------------------------------------------------------------
    def _load(self, spec: SampleSpec) -> SampleStore:
        o = self.options
        return load_or_generate(spec, o.cache, Path(o.cache_dir), progress=self.progress and self._is_main())

    def _is_main(self) -> bool:
        return self.trainer is None or self.trainer.global_rank == 0

    def prepare_data(self) -> None:
        if self.options.cache and self.train_store is None:
            self._load(self.train_spec)
            if self.val_spec is not None:
                self._load(self.val_spec)

    def setup(self, stage: Optional[str] = None) -> None:
        if self.train_store is None:
            self.train_store = self._load(self.train_spec)
            if len(self.train_store) == 0:
                raise ConfigError(
                    f"no training samples: the {self.train_spec.mode} generation kept none (bounds "
                    f"{self.train_spec.min_labelled_points} < labelled < {self.train_spec.max_labelled_points}); "
                    "check dataset.root/sequences or relax data.min_labelled_points / max_labelled_points")
            names = self.train_store.manifest.get("class_names")
            self.class_index = ClassIndex.build(self.train_store.class_counts, self.options.min_class_points, names)
            if self.options.reflectivity in ("with", "dropout") and not self.train_store.has_intensity:
                raise ConfigError(f"data.reflectivity={self.options.reflectivity} but the dataset has no intensity; "
                                  "use data.reflectivity=without")
        if self.val_store is None and self.val_spec is not None:
            self.val_store = self._load(self.val_spec)

    def class_frequencies(self) -> np.ndarray:
        self.setup("fit")
        return self.train_store.class_frequencies()

    def transfer_batch_to_device(self, batch: Dict[str, Any], device: torch.device, dataloader_idx: int) -> Dict[str, Any]:
        """Move a collated batch: ``prepared`` through the segmenter's ``to_device``, the rest as tensors."""
        out = dict(batch)
        out["prepared"] = self.segmenter.to_device(batch["prepared"], device)
        for key in ("labels", "is_current", "lengths"):
            out[key] = batch[key].to(device)
        return out

    # ----- loaders ------------------------------------------------------------------
    def _rank_world(self) -> tuple:
        trainer = self.trainer
        if trainer is None:
            return 0, 1
        return int(trainer.global_rank), int(trainer.world_size)

    def _loader(self, dataset: Dataset, batch_size: int, sampler=None) -> DataLoader:
        o = self.options
        return DataLoader(dataset, batch_size=batch_size, sampler=sampler, shuffle=False, drop_last=False,
                          num_workers=o.num_workers, collate_fn=PrepareCollate(self.segmenter, in_worker=o.num_workers > 0),
                          persistent_workers=o.num_workers > 0, pin_memory=False)

    def train_sampler(self, start_batch: int = 0) -> DrawSampler:
        rank, world = self._rank_world()
        o = self.options
        return DrawSampler(len(self.train_store), self.class_index, o.batch_size, o.steps_per_epoch, self.seed,
                           rank=rank, world_size=world, mode=o.sampling, start_batch=start_batch)

    def train_dataloader(self) -> DataLoader:
        self.setup("fit")
        start = 0
        if self.trainer is not None:  # after a resume: the batches already trained are skipped
            start = int(self.trainer.global_step) * int(self.trainer.accumulate_grad_batches)
        sampler = self.train_sampler(start)
        o = self.options
        dataset = TrainDraws(self.train_store, o.augment, self.seed, o.reflectivity, crop=o.crop, sampler=sampler)
        return self._loader(dataset, o.batch_size, sampler)

    def val_indices(self) -> np.ndarray:
        """Validation samples of this rank: all (or ``val_max_samples`` evenly spaced), sharded by rank."""
        n = len(self.val_store)
        idx = np.arange(n, dtype=np.int64)
        cap = self.options.val_max_samples
        if cap is not None and cap < n:
            idx = np.unique(np.linspace(0, n - 1, int(cap)).round().astype(np.int64))
        rank, world = self._rank_world()
        if world > 1 and len(idx) % world:  # equal shards: every rank runs as many validation batches
            idx = np.resize(idx, -(-len(idx) // world) * world)  # (repeats a few samples, like DistributedSampler)
        return idx[rank::world]

    def val_dataloader(self) -> Any:
        self.setup("fit")
        if self.val_store is None or len(self.val_store) == 0:
            return []
        return self._loader(EvalSamples(self.val_store, self.val_indices()), self.options.val_batch_size)
