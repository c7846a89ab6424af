"""Which sample each training draw uses (the class weights of the loss are in labelprop.training.options).

Draws are numbered globally: batch ``g`` of the run (``g = global_step`` for
its first draw's batch), on rank ``r`` of ``W``, holds the draws
``(g * W + r) * B + j`` for ``j < B``. A draw's sample, augmentation and
reflectivity dropout depend on ``(seed, draw)`` only, so a resumed run sees
exactly the data of an uninterrupted one, and DDP ranks never overlap.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Iterator, List, Optional, Sequence, Tuple

import numpy as np
from torch.utils.data import Sampler

log = logging.getLogger(__name__)

SAMPLING_MODES = ("balanced", "uniform")


@dataclass
class ClassIndex:
    """Samples holding each class.

    Attributes:
        members: per class, ``(K_c,)`` int64 indices of samples with at least
            ``min_points`` labelled points of that class (empty for absent classes).
        present: ``(C',)`` int64 classes with at least one sample, the balanced cycle.
    """

    members: List[np.ndarray]
    present: np.ndarray

    @staticmethod
    def build(class_counts: np.ndarray, min_points: int = 10, class_names: Optional[Sequence[str]] = None) -> "ClassIndex":
        counts = np.asarray(class_counts)
        members = [np.flatnonzero(counts[:, c] >= max(1, min_points)).astype(np.int64) for c in range(counts.shape[1])]
        present = np.array([c for c, m in enumerate(members) if len(m)], np.int64)
        missing = [c for c, m in enumerate(members) if not len(m)]
        if missing:
            names = [class_names[c] if class_names else str(c) for c in missing]
            log.info("balanced sampling skips %d class(es) with no sample holding >= %d of their points: %s",
                     len(missing), min_points, ", ".join(names))
        return ClassIndex(members, present)


class DrawSampler(Sampler):
    """Yields ``(draw, sample_index)`` pairs for this rank; one epoch is ``steps_per_epoch`` batches.

    ``balanced``: draw ``k`` picks class ``present[k % C']`` (a cycle over the classes
    that have samples) and a sample holding it at random; ``uniform``: any sample.
    ``start_batch`` (the resumed ``global_step``) skips the batches already trained.
    """

    def __init__(self, num_samples: int, class_index: Optional[ClassIndex], batch_size: int, steps_per_epoch: int,
                 seed: int, rank: int = 0, world_size: int = 1, mode: str = "balanced", start_batch: int = 0) -> None:
        if mode not in SAMPLING_MODES:
            from labelprop.errors import ConfigError

            raise ConfigError(f"data.sampling={mode!r}: choose one of {', '.join(SAMPLING_MODES)}")
        self.num_samples = int(num_samples)
        self.class_index = class_index
        self.batch_size = int(batch_size)
        self.steps_per_epoch = int(steps_per_epoch)
        self.seed = int(seed)
        self.rank = int(rank)
        self.world_size = int(world_size)
        self.mode = mode if class_index is not None and len(class_index.present) else "uniform"
        self.start_batch = int(start_batch)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.steps_per_epoch * self.batch_size

    def draws(self, batches: Sequence[int]) -> np.ndarray:
        """``(len(batches) * B,)`` int64 draw numbers of this rank for global batch ids."""
        g = np.asarray(batches, np.int64)[:, None]
        return ((g * self.world_size + self.rank) * self.batch_size + np.arange(self.batch_size)).reshape(-1)

    def class_of(self, draw: int) -> Optional[int]:
        """The class draw ``draw`` is for under balanced sampling (None: uniform)."""
        if self.mode == "uniform":
            return None
        present = self.class_index.present
        return int(present[int(draw) % len(present)])

    def sample_of(self, draw: int) -> int:
        rng = np.random.default_rng([self.seed, 7919, int(draw)])
        target = self.class_of(draw)
        if target is None:
            return int(rng.integers(self.num_samples))
        members = self.class_index.members[target]
        return int(members[rng.integers(len(members))])

    def __iter__(self) -> Iterator[Tuple[int, int]]:
        first = self.epoch * self.steps_per_epoch
        begin = max(first, self.start_batch)
        for draw in self.draws(range(begin, first + self.steps_per_epoch)):
            yield int(draw), self.sample_of(int(draw))
