"""The shipped demo checkpoints load by name, offline, and give probabilities."""

import numpy as np
import pytest

from labelprop.labelsets import load_label_set
from labelprop.registry import Registry
from labelprop.stages import RunContext
from labelprop.types import PointSetBatch

SHIPPED = [("kpconv_small", "demo"), ("kpconv_small", "demo_single_scan"), ("kpconv_small", "demo_pseudo_dense"),
           ("srunet_small", "demo"), ("srunet_small", "demo_single_scan")]


@pytest.mark.parametrize("backbone,name", SHIPPED)
def test_shipped_checkpoint_loads_by_name(backbone, name):
    registry = Registry.discover()
    if backbone not in registry.names("segmenter"):
        pytest.skip(f"segmenter {backbone} is not installed")
    segmenter = registry.get("segmenter", backbone).cls(checkpoint=name, device="cpu")
    segmenter.bind(RunContext(label_set=load_label_set("semantickitti")))
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.uniform(-3, 3, (400, 3)), rng.uniform(-3, 3, (300, 3))]).astype(np.float32)
    pts[:, 2] *= 0.3
    scores = segmenter.segment(PointSetBatch(points=pts, lengths=np.array([400, 300]))).scores
    assert scores.shape == (700, 19)
    assert np.allclose(scores.sum(axis=1), 1.0, atol=1e-4)
