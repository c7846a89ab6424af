"""The contract between torch backbones, inference and training.

A backbone plugin subclasses :class:`NetworkSegmenter`. It splits its work in
two so that training can run the CPU-heavy part in DataLoader workers:

* :meth:`prepare` (CPU, numpy/torch, picklable output): per batch of point
  sets, everything that does not need gradients: centring, grid sub-sampling,
  neighbour pyramids or kernel maps, input features.
* :meth:`forward` (device): the network on a prepared batch, returning
  ``(P, C)`` logits aligned with the *input* points of the batch (scores are
  projected back to every input point).

:meth:`segment` (inference) is ``softmax(forward(prepare(batch)))``.
Training (``labelprop.training``) calls ``prepare`` in workers, ``forward`` in
the LightningModule, and reads :attr:`network` for parameters.

Importing this module imports torch; the core's ``__init__`` does not.
"""

from __future__ import annotations

import abc
import importlib.resources
import time
from pathlib import Path
from typing import Any, ClassVar, Dict, List, Optional, Tuple

import numpy as np
import torch

from labelprop.errors import ConfigError
from labelprop.stages import RunContext, Segmenter
from labelprop.types import PointSetBatch, SegmentationScores

FEATURE_MODES = ("occupancy", "intensity", "occupancy+intensity")


def input_features(batch: PointSetBatch, mode: str) -> np.ndarray:
    """``(P, F)`` float32 network input features for ``mode``.

    ``occupancy``: a constant 1 (the paper's default, sensor-agnostic);
    ``intensity``: the reflectivity alone; ``occupancy+intensity``: both.
    """
    if mode not in FEATURE_MODES:
        raise ConfigError(f"features={mode!r}: choose one of {', '.join(FEATURE_MODES)}")
    ones = np.ones((len(batch), 1), np.float32)
    if mode == "occupancy":
        return ones
    if batch.intensity is None:
        raise ConfigError(f"features={mode!r} needs intensity, but this data has none; use features=occupancy")
    inten = np.asarray(batch.intensity, np.float32).reshape(-1, 1)
    return inten if mode == "intensity" else np.concatenate([ones, inten], axis=1)


def shipped_checkpoints(package: str) -> List[str]:
    """Names of the checkpoints shipped in ``<package>/checkpoints/*.pt``."""
    folder = importlib.resources.files(package) / "checkpoints"
    if not folder.is_dir():
        return []
    return sorted(p.name[:-3] for p in folder.iterdir() if p.name.endswith(".pt"))


def feature_dim(mode: str) -> int:
    return {"occupancy": 1, "intensity": 1, "occupancy+intensity": 2}[mode]


class NetworkSegmenter(Segmenter):
    """A segmenter backed by a ``torch.nn.Module`` (KPConv, SRU-Net, ...).

    Subclasses set ``self.network`` in :meth:`build_network` (called from
    :meth:`bind`, when the class count is known) and implement :meth:`prepare`
    and :meth:`forward`.

    Common args every backbone accepts:
        features: ``occupancy`` (default), ``intensity`` or ``occupancy+intensity``.
        checkpoint: None, a path to a checkpoint, or a shipped name (e.g. ``demo``).
        device: ``cpu``, ``cuda``, ``cuda:1`` or ``auto`` (CUDA when available).
        temperature: inference scores are ``softmax(logits / temperature)``; 1 (the default)
            is the plain softmax of the paper. A post-hoc calibration, off by default: below 1
            sharpens the confidences the propagation rule reads, above 1 flattens them; fit it
            on validation frames (:func:`labelprop.bench.pipeline.fit_temperature`), never on
            the evaluation data. Training ignores it.
    """

    thread_safe = True
    """:meth:`segment` only reads the batch, writes only its own ``step_seconds`` and leaves torch's
    thread count alone, so the fuser's score-free part may run beside it (:meth:`Fuser.prepare_fuse`);
    a subclass whose ``prepare`` or ``forward`` breaks that must set it False."""
    network: Optional[torch.nn.Module] = None
    checkpoint_package: ClassVar[Optional[str]] = None
    """Package whose ``checkpoints/*.pt`` are the shipped checkpoints (e.g. ``labelprop_kpconv``)."""
    checkpoint_label: ClassVar[str] = "segmenter"
    """How error messages name the backbone."""
    geometry_keys: ClassVar[Tuple[str, ...]] = ()
    """Attributes that fix the network's input geometry (grid sizes, radii): weights trained with one
    value are meaningless with another although every tensor shape fits, so checkpoints record them
    and loading checks them (:mod:`labelprop.checkpoints`)."""
    step_seconds: Dict[str, float]
    """Seconds of each step of the last :meth:`segment` call (empty before the first)."""

    def __init__(self, features: str = "occupancy", checkpoint: Optional[str] = None, device: str = "auto",
                 temperature: float = 1.0) -> None:
        if features not in FEATURE_MODES:
            raise ConfigError(f"segmenter.features={features!r}: choose one of {', '.join(FEATURE_MODES)}")
        if not float(temperature) > 0:
            raise ConfigError(f"segmenter.temperature={temperature!r} must be > 0 (1: the plain softmax)")
        self.temperature = float(temperature)
        self.features = features
        self.checkpoint = checkpoint
        self.device_name = device
        self.step_seconds = {}

    # ----- to implement ---------------------------------------------------------------
    @abc.abstractmethod
    def build_network(self, num_classes: int, in_channels: int) -> torch.nn.Module:
        """Create the module (weights random) for ``num_classes`` outputs."""

    @abc.abstractmethod
    def prepare(self, batch: PointSetBatch) -> Any:
        """CPU pre-processing of a batch; the result must be picklable and movable by :meth:`to_device`."""

    @abc.abstractmethod
    def forward(self, prepared: Any) -> torch.Tensor:
        """``(P, C)`` logits for the batch's input points (gradients flow)."""

    def to_device(self, prepared: Any, device: torch.device) -> Any:
        """Move a prepared batch to ``device`` (default: every tensor attribute/entry)."""
        return _move(prepared, device)

    def resolve_checkpoint(self, name: str) -> Path:
        """Map ``segmenter.checkpoint`` to a file.

        A value with a path separator or a suffix is a path. A plain name (``demo``) is a
        checkpoint shipped as ``<checkpoint_package>/checkpoints/<name>.pt``; an unknown one
        is a ConfigError listing the shipped names.
        """
        if "/" in name or "\\" in name or Path(name).suffix or self.checkpoint_package is None:
            return Path(name).expanduser()
        shipped = shipped_checkpoints(self.checkpoint_package)
        if name not in shipped:
            raise ConfigError(
                f"segmenter.checkpoint={name!r} is not a shipped {self.checkpoint_label} checkpoint; shipped: "
                f"{', '.join(shipped) or '(none)'}; or give a path to a .pt/.ckpt file"
            )
        return Path(str(importlib.resources.files(self.checkpoint_package) / "checkpoints" / f"{name}.pt"))

    # ----- provided -------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        name = self.device_name
        if name == "auto":
            name = "cuda" if torch.cuda.is_available() else "cpu"
        if name.startswith("cuda") and not torch.cuda.is_available():
            raise ConfigError(f"segmenter.device={self.device_name!r} but no CUDA device is available; use device=cpu")
        return torch.device(name)

    def bind(self, context: RunContext) -> None:
        super().bind(context)
        if self.network is None:
            self.network = self.build_network(context.label_set.num_classes, self.in_channels)
            if self.checkpoint:
                from labelprop.checkpoints import load_segmenter_weights

                load_segmenter_weights(self, self.resolve_checkpoint(self.checkpoint))
            self.network.to(self.device)

    def geometry(self) -> Dict[str, float]:
        """The :attr:`geometry_keys` values, as a checkpoint records them."""
        return {key: float(getattr(self, key)) for key in self.geometry_keys}

    @property
    def in_channels(self) -> int:
        return feature_dim(self.features)

    # ----- inference ------------------------------------------------------------------
    def prepare_scored(self, batch: PointSetBatch, rows: Optional[np.ndarray]) -> Any:
        """:meth:`prepare` for a call that needs the scores of the batch rows ``rows`` only ((R,)
        int64 ascending; None: every row). Backbones override it, with :meth:`forward_scored`, to skip
        work the other rows alone need; the default prepares the whole batch."""
        return self.prepare(batch)

    def forward_scored(self, prepared: Any, rows: Optional[np.ndarray]) -> torch.Tensor:
        """``(R, C)`` logits of the rows ``rows`` (None: ``(P, C)``, every row) of a batch prepared by
        :meth:`prepare_scored` with the same ``rows``. The default runs :meth:`forward` and selects."""
        logits = self.forward(prepared)
        if rows is None:
            return logits
        return logits.index_select(0, torch.from_numpy(np.asarray(rows, np.int64)).to(logits.device))

    def segment(self, batch: PointSetBatch) -> SegmentationScores:
        """Class probabilities of the batch's current points (:func:`scored_rows`), under
        ``torch.inference_mode``; rows of reference points are all zero ("no prediction": no fuser
        reads them). :meth:`segment_reference` is the same on every row, the plain way. The seconds of
        each step of the last call are in :attr:`step_seconds` (``prepare``, ``forward``, ``scores``)."""
        if self.network is None:
            raise ConfigError("segmenter used before bind(): build it through the pipeline")
        num_classes = self.context.label_set.num_classes
        if len(batch) == 0:
            self.step_seconds = {}
            return SegmentationScores(np.zeros((0, num_classes), np.float32))
        self.network.eval()
        rows = scored_rows(batch)
        tick = time.perf_counter
        with torch.inference_mode():
            t0 = tick()
            prepared = self.to_device(self.prepare_scored(batch, rows), self.device)
            t1 = tick()
            logits = self.forward_scored(prepared, rows)
            if logits.is_cuda:
                torch.cuda.synchronize(logits.device)
            t2 = tick()
            probs = self._softmax(logits).cpu().numpy()
        if rows is None:
            scores = probs
        else:
            scores = np.zeros((len(batch), probs.shape[1]), np.float32)
            scores[rows] = probs
        self.step_seconds = {"prepare": t1 - t0, "forward": t2 - t1, "scores": tick() - t2}
        return SegmentationScores(scores)

    def segment_reference(self, batch: PointSetBatch) -> SegmentationScores:
        """``softmax(forward(prepare(batch)))`` on every row: what :meth:`segment` computes, kept plain
        to hold the fast path to (its current rows agree with these)."""
        if self.network is None:
            raise ConfigError("segmenter used before bind(): build it through the pipeline")
        if len(batch) == 0:
            return SegmentationScores(np.zeros((0, self.context.label_set.num_classes), np.float32))
        self.network.eval()
        with torch.no_grad():
            logits = self.forward(self.to_device(self.prepare(batch), self.device))
            return SegmentationScores(self._softmax(logits).cpu().numpy())

    def _softmax(self, logits: torch.Tensor) -> torch.Tensor:
        logits = logits.float()
        return torch.softmax(logits if self.temperature == 1.0 else logits / self.temperature, dim=1)


def scored_rows(batch: PointSetBatch) -> Optional[np.ndarray]:
    """``(R,)`` int64 ascending rows of ``batch`` whose scores a fuser reads: its current points
    (``scan_index >= 0``); None when that is every row (or the batch does not say)."""
    if batch.scan_index is None:
        return None
    rows = np.flatnonzero(np.asarray(batch.scan_index) >= 0)
    return None if len(rows) == len(batch) else rows


def _move(obj: Any, device: torch.device) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.to(device, non_blocking=True)
    if isinstance(obj, dict):
        return {k: _move(v, device) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_move(v, device) for v in obj)
    if hasattr(obj, "__dataclass_fields__"):
        import dataclasses

        return dataclasses.replace(obj, **{f: _move(getattr(obj, f), device) for f in obj.__dataclass_fields__})
    return obj
