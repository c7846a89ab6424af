"""LightningModule training any registered :class:`~labelprop.backbone.NetworkSegmenter`.

Loss: Lovász-softmax + class-weighted cross-entropy, both ignoring ``-1``.
Optimiser: SGD (momentum 0.98, weight decay 1e-4) with a per-step cosine
annealing of the learning rate from ``lr`` to ``min_lr`` over ``cosine_steps``.
Validation: mIoU on the label set (:class:`labelprop.metrics.ConfusionMatrix`),
summed over DDP ranks. A non-finite loss stops the run (:class:`TrainingDiverged`)
before the optimiser step, and no checkpoint is written with non-finite weights.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import pytorch_lightning as pl
import torch

from labelprop.errors import LabelpropError
from labelprop.metrics import ConfusionMatrix
from labelprop.training.losses import training_loss
from labelprop.training.options import LossOptions, OptimOptions

log = logging.getLogger(__name__)


class TrainingDiverged(LabelpropError):
    """The loss (or the weights) became NaN/Inf; the run stops, existing checkpoints are kept intact."""


class SegmenterModule(pl.LightningModule):
    """Trains ``segmenter.network``; the checkpoint carries ``labelprop`` metadata (backbone, classes...).

    Class weights come from the datamodule's training split in :meth:`setup` (so they are computed
    where the data is, after Lightning's ``prepare_data``).

    Args:
        segmenter: a bound NetworkSegmenter (its network is this module's ``network``).
        options: the optimiser's settings (``cosine_steps`` resolved: not None).
        loss: the loss's settings.
        metadata: the checkpoint's ``labelprop`` entry (checked on resume and at inference).
        class_names: label-set class names, for the per-class report.
    """

    def __init__(self, segmenter: Any, options: OptimOptions, loss: LossOptions, metadata: Dict[str, Any],
                 class_names: Sequence[str]) -> None:
        super().__init__()
        self.segmenter = segmenter
        self.network = segmenter.network
        self.options = options
        self.loss = loss
        self.metadata = dict(metadata)
        self.class_names = list(class_names)
        self.register_buffer("class_weights", None, persistent=False)
        self._confusion = ConfusionMatrix(len(self.class_names))
        self.val_report: Optional[Dict[str, Any]] = None
        self.step_times: List[float] = []
        self.samples_seen = 0
        self._t_batch: Optional[float] = None

    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None)
        if stage == "fit" and dm is not None and hasattr(dm, "class_frequencies"):
            weights = self.loss.weights_for(dm.class_frequencies())
            self.class_weights = None if weights is None else torch.as_tensor(weights, dtype=torch.float32)

    def _loss(self, logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        o = self.loss
        return training_loss(logits, labels, self.class_weights, o.lovasz_weight, o.ce_weight)

    # ----- training -----------------------------------------------------------------------
    def on_train_batch_start(self, batch: Any, batch_idx: int) -> None:
        self._t_batch = time.perf_counter()

    def training_step(self, batch: Dict[str, Any], batch_idx: int) -> torch.Tensor:
        logits = self.segmenter.forward(batch["prepared"])
        labels = batch["labels"]
        if logits.shape[0] != labels.shape[0]:
            raise LabelpropError(f"backbone returned {logits.shape[0]} rows for {labels.shape[0]} input points; "
                                 "forward() must return logits aligned with the batch's input points")
        loss = self._loss(logits, labels)
        if not torch.isfinite(loss):
            raise TrainingDiverged(
                f"training loss is {loss.item()} at step {self.global_step}; stopped before the optimiser step. "
                "Checkpoints written so far are intact; lower optim.lr or enable trainer.gradient_clip_val")
        self.log("train/loss", loss.detach(), prog_bar=True, batch_size=int(batch["lengths"].numel()))
        self.log("train/lr", self.trainer.optimizers[0].param_groups[0]["lr"], batch_size=1)
        return loss

    def on_train_batch_end(self, outputs: Any, batch: Any, batch_idx: int) -> None:
        if self._t_batch is not None:
            self.step_times.append(time.perf_counter() - self._t_batch)
        self.samples_seen += int(batch["lengths"].numel())

    def configure_optimizers(self) -> Dict[str, Any]:
        o = self.options
        opt = torch.optim.SGD(self.network.parameters(), lr=o.lr, momentum=o.momentum, weight_decay=o.weight_decay)
        steps = max(1, int(o.cosine_steps))
        ratio = o.min_lr / o.lr if o.lr > 0 else 0.0

        def factor(step: int) -> float:  # cosine from 1 to min_lr/lr over `steps`, then flat
            t = min(step, steps) / steps
            return ratio + (1.0 - ratio) * 0.5 * (1.0 + math.cos(math.pi * t))

        sched = torch.optim.lr_scheduler.LambdaLR(opt, factor)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step", "frequency": 1}}

    # ----- validation ---------------------------------------------------------------------
    def on_validation_epoch_start(self) -> None:
        self._confusion = ConfusionMatrix(len(self.class_names))

    def validation_step(self, batch: Dict[str, Any], batch_idx: int) -> None:
        logits = self.segmenter.forward(batch["prepared"])
        labels = batch["labels"]
        loss = self._loss(logits, labels)
        self.log("val/loss", loss, sync_dist=True, batch_size=int(batch["lengths"].numel()))
        pred = logits.argmax(dim=1)
        self._confusion.update(labels.cpu().numpy(), pred.cpu().numpy())

    def on_validation_epoch_end(self) -> None:
        matrix = torch.as_tensor(self._confusion.matrix, dtype=torch.float64, device=self.device)
        if self.trainer.world_size > 1:
            matrix = self.trainer.strategy.reduce(matrix, reduce_op="sum")
        cm = ConfusionMatrix(len(self.class_names), matrix.cpu().numpy().round().astype(np.int64))
        report = cm.report(self.class_names)
        self.val_report = dict(report, step=int(self.global_step))
        miou = report["miou"] if report["miou"] is not None else 0.0
        self.log("val/miou", float(miou), prog_bar=True, sync_dist=False, batch_size=1)

    # ----- checkpoints --------------------------------------------------------------------
    def on_save_checkpoint(self, checkpoint: Dict[str, Any]) -> None:
        bad = [k for k, v in self.network.state_dict().items() if v.is_floating_point() and not torch.isfinite(v).all()]
        if bad:
            raise TrainingDiverged(f"weights became non-finite ({', '.join(bad[:3])}) at step {self.global_step}; "
                                   "refusing to write a corrupted checkpoint")
        checkpoint["labelprop"] = dict(self.metadata)
