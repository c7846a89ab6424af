"""The shipped demo checkpoints load by name, offline, and give probabilities."""

import numpy as np
import pytest

from labelprop.labelsets import load_label_set
from labelprop.registry import Registry
from labelprop.stages import RunContext
from labelprop.types import PointSetBatch

SHIPPED = [("kpconv_small", "demo", "occupancy"), ("kpconv_small", "demo_single_scan", "occupancy"),
           ("kpconv_small", "demo_pseudo_dense", "occupancy"), ("srunet_small", "demo", "occupancy"),
           ("srunet_small", "demo_single_scan", "occupancy"), ("srunet_small", "demo_pseudo_dense", "occupancy"),
           ("srunet_small", "demo_single_scan_reflectivity", "intensity"),
           ("srunet_small", "demo_single_scan_reflectivity_dropout", "intensity"),
           ("srunet_small", "demo_single_scan_reflectivity_dropout", "occupancy"),
           ("srunet_small", "demo_hdl32", "occupancy"), ("srunet_small", "demo_hdl32_single_scan", "occupancy")]


@pytest.mark.parametrize("backbone,name,features", SHIPPED)
def test_shipped_checkpoint_loads_by_name(backbone, name, features):
    registry = Registry.discover()
    if backbone not in registry.names("segmenter"):
        pytest.skip(f"segmenter {backbone} is not installed")
    segmenter = registry.get("segmenter", backbone).cls(checkpoint=name, device="cpu", features=features)
    segmenter.bind(RunContext(label_set=load_label_set("semantickitti")))
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.uniform(-3, 3, (400, 3)), rng.uniform(-3, 3, (300, 3))]).astype(np.float32)
    pts[:, 2] *= 0.3
    intensity = rng.uniform(0, 1, len(pts)).astype(np.float32)
    scores = segmenter.segment(PointSetBatch(points=pts, lengths=np.array([400, 300]), intensity=intensity)).scores
    assert scores.shape == (700, 19)
    assert np.allclose(scores.sum(axis=1), 1.0, atol=1e-4)
    if backbone == "srunet_small":  # trained at the preset's grid, and saying so (refused at another)
        from labelprop.checkpoints import read_checkpoint

        assert read_checkpoint(segmenter.resolve_checkpoint(name))["geometry"] == {"voxel_size": 0.15}


@pytest.mark.parametrize("backbone,key,other", [("srunet_small", "voxel_size", 0.05),
                                                ("kpconv_small", "first_subsampling_dl", 0.12)])
def test_a_checkpoint_refuses_another_grid_than_it_was_trained_on(backbone, key, other, tmp_path):
    """Every tensor shape fits at another grid size, so only the recorded geometry can catch it."""
    from labelprop.checkpoints import save_segmenter_weights
    from labelprop.errors import ConfigError

    registry = Registry.discover()
    if backbone not in registry.names("segmenter"):
        pytest.skip(f"segmenter {backbone} is not installed")
    cls = registry.get("segmenter", backbone).cls
    context = RunContext(label_set=load_label_set("semantickitti"))
    trained = cls(device="cpu")
    trained.bind(context)
    save_segmenter_weights(trained, tmp_path / "w.pt")
    same = cls(device="cpu", checkpoint=str(tmp_path / "w.pt"))
    same.bind(context)  # the training geometry loads
    with pytest.raises(ConfigError, match=rf"trained with segmenter\.{key}=.* but the config has {other:g}"):
        cls(device="cpu", checkpoint=str(tmp_path / "w.pt"), **{key: other}).bind(context)
