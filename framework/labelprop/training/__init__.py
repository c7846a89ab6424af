"""labelprop.training: samples of the three pipeline modes, balanced sampling, the Lightning module and the train task.

Names are imported lazily so that ``labelprop.training.samples`` (numpy only) does not load Lightning.
See docs/training.md.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "SampleSpec": "samples", "SampleStore": "samples", "Sample": "samples", "cache_key": "samples",
    "generate_samples": "samples", "load_or_generate": "samples",
    "ClassIndex": "sampling", "DrawSampler": "sampling", "class_weights": "options",
    "Augmentation": "augment", "lovasz_softmax": "losses", "training_loss": "losses",
    "DataOptions": "options", "LabelpropDataModule": "datamodule",
    "OptimOptions": "options", "LossOptions": "options", "TrainSettings": "options",
    "SegmenterModule": "module", "TrainingDiverged": "module",
    "LastCheckpoint": "callbacks", "train": "run",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'labelprop.training' has no attribute {name!r}")
    return getattr(importlib.import_module(f"labelprop.training.{_EXPORTS[name]}"), name)
