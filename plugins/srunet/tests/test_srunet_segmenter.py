"""The srunet segmenters: registration, config, batching, overfitting, bad input, checkpoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from labelprop.errors import ConfigError, DataError
from labelprop.labelsets import load_label_set
from labelprop.registry import Registry, config_node
from labelprop.stages import RunContext
from labelprop.types import PointSetBatch
from labelprop_srunet import SRUNetSegmenter, SRUNetSmallSegmenter
from labelprop_srunet.network import count_parameters


@pytest.fixture(scope="module")
def label_set():
    return load_label_set("semantickitti")


def tiny(label_set, **kw) -> SRUNetSmallSegmenter:
    """An even narrower preset so the tests stay fast on 2 cores."""
    args = dict(planes=(8, 16, 16, 16, 16, 16, 16, 16), init_dim=8, voxel_size=0.1, device="cpu")
    args.update(kw)
    seg = SRUNetSmallSegmenter(**args)
    seg.bind(RunContext(label_set, seed=0))
    return seg


def labelled_cluster(seed: int = 0, n: int = 1500):
    """Ground plane (class 0), a wall (class 1) and a pole (class 2) in a 4 m cluster, world frame."""
    rng = np.random.default_rng(seed)
    k = n // 3
    ground = np.c_[rng.uniform(0, 4, k), rng.uniform(0, 4, k), rng.normal(0, 0.01, k)]
    wall = np.c_[rng.uniform(0, 4, k), np.full(k, 3.5) + rng.normal(0, 0.01, k), rng.uniform(0.1, 2.5, k)]
    ang = rng.uniform(0, 2 * np.pi, n - 2 * k)
    pole = np.c_[1.5 + 0.1 * np.cos(ang), 1.5 + 0.1 * np.sin(ang), rng.uniform(0.1, 2.5, n - 2 * k)]
    pts = np.concatenate([ground, wall, pole]).astype(np.float32) + np.float32([1000.0, -2000.0, 30.0])
    labels = np.repeat(np.array([0, 1, 2]), [k, k, n - 2 * k]).astype(np.int64)
    return pts, labels


def test_registered_through_the_entry_point() -> None:
    reg = Registry.discover()
    for name, cls in (("srunet", SRUNetSegmenter), ("srunet_small", SRUNetSmallSegmenter)):
        entry = reg.get("segmenter", name)
        assert entry.cls is cls and entry.distribution == "labelprop-srunet"
    node = config_node(SRUNetSegmenter)()
    assert node.voxel_size == 0.05 and list(node.planes) == [32, 64, 128, 256, 256, 128, 96, 96]
    assert node.depth == 18 and node.layers is None and node.stem_kernel == 5


def test_parameter_counts(label_set) -> None:
    # MinkUNet18 / MinkUNet34C at 19 classes (MinkowskiEngine reports 37.9M for 34C)
    seg = SRUNetSegmenter(device="cpu")
    seg.bind(RunContext(label_set))
    assert count_parameters(seg.network) == 21_696_147
    seg = SRUNetSegmenter(device="cpu", depth=34)
    seg.bind(RunContext(label_set))
    assert count_parameters(seg.network) == 37_847_955
    with pytest.raises(ConfigError, match="depth"):
        SRUNetSegmenter(depth=20)
    with pytest.raises(ConfigError, match="8 entries"):
        SRUNetSegmenter(planes=(32, 64))
    with pytest.raises(ConfigError, match="voxel_size"):
        SRUNetSegmenter(voxel_size=0.0)


def test_every_point_gets_scores_and_sets_are_independent(label_set) -> None:
    seg = tiny(label_set, merge_sets=False)
    a, _ = labelled_cluster(0, 600)
    b, _ = labelled_cluster(1, 900)
    batch = PointSetBatch(points=np.concatenate([a, b + 50.0]), lengths=np.array([len(a), len(b)]))
    scores = seg.segment(batch).scores
    assert scores.shape == (1500, label_set.num_classes)
    np.testing.assert_allclose(scores.sum(1), 1.0, rtol=1e-5)
    # stacked clusters do not see each other (batch index in the key) and each set is centred:
    # the same cluster alone, translated anywhere, gives the same scores
    alone = seg.segment(PointSetBatch(points=a - 1000.0, lengths=np.array([len(a)]))).scores
    np.testing.assert_allclose(scores[: len(a)], alone, rtol=1e-4, atol=1e-5)


def test_overfits_a_small_labelled_cluster(label_set) -> None:
    torch.manual_seed(0)
    seg = tiny(label_set)
    pts, labels = labelled_cluster(0, 900)
    batch = PointSetBatch(points=pts, lengths=np.array([len(pts)]), labels=labels)
    prepared = seg.prepare(batch)
    target = torch.from_numpy(labels)
    opt = torch.optim.Adam(seg.network.parameters(), lr=0.01)
    seg.network.train()
    for _ in range(60):
        loss = torch.nn.functional.cross_entropy(seg.forward(prepared), target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if loss.item() < 0.02:
            break
    assert loss.item() < 0.05, loss.item()
    seg.network.eval()
    acc = (seg.segment(batch).labels == labels).mean()
    assert acc > 0.98, acc


def test_bad_input(label_set) -> None:
    seg = tiny(label_set)
    c = label_set.num_classes
    # empty batch (and an empty set inside a batch)
    assert seg.segment(PointSetBatch(points=np.zeros((0, 3), np.float32), lengths=np.array([0]))).scores.shape == (0, c)
    prepared = seg.prepare(PointSetBatch(points=np.zeros((0, 3), np.float32), lengths=np.array([0, 0])))
    assert seg.forward(prepared).shape == (0, c)
    pts, _ = labelled_cluster(0, 300)
    out = seg.segment(PointSetBatch(points=pts, lengths=np.array([0, 300, 0]))).scores
    assert out.shape == (300, c) and np.isfinite(out).all()
    # a single point: eval and training mode both give finite logits
    one = PointSetBatch(points=np.ones((1, 3), np.float32), lengths=np.array([1]))
    assert np.isfinite(seg.segment(one).scores).all()
    seg.network.train()
    logits = seg.forward(seg.prepare(one))
    assert logits.shape == (1, c) and torch.isfinite(logits).all()
    logits.sum().backward()
    seg.network.eval()
    # non-finite coordinates or features: a clear DataError
    bad = pts.copy()
    bad[5, 1] = np.nan
    with pytest.raises(DataError, match="1 of 300 points have non-finite coordinates"):
        seg.segment(PointSetBatch(points=bad, lengths=np.array([300])))
    inten = np.ones(300, np.float32)
    inten[3] = np.inf
    seg_i = tiny(label_set, features="intensity")
    with pytest.raises(DataError, match="non-finite intensity"):
        seg_i.segment(PointSetBatch(points=pts, lengths=np.array([300]), intensity=inten))


def test_checkpoints(label_set, tmp_path: Path) -> None:
    from labelprop.checkpoints import save_segmenter_weights

    seg = tiny(label_set)
    path = tmp_path / "w.pt"
    save_segmenter_weights(seg, path)
    again = SRUNetSmallSegmenter(planes=(8, 16, 16, 16, 16, 16, 16, 16), init_dim=8, voxel_size=0.1, device="cpu",
                                 checkpoint=str(path))
    again.bind(RunContext(label_set))
    for (k, v), w in zip(seg.network.state_dict().items(), again.network.state_dict().values()):
        assert torch.equal(v, w), k
    # a checkpoint made for another class count is refused with a clear message
    payload = torch.load(path, weights_only=True)
    payload["num_classes"] = 7
    torch.save(payload, tmp_path / "seven.pt")
    other = SRUNetSmallSegmenter(planes=(8, 16, 16, 16, 16, 16, 16, 16), init_dim=8, device="cpu",
                                 checkpoint=str(tmp_path / "seven.pt"))
    with pytest.raises(ConfigError, match="num_classes=7"):
        other.bind(RunContext(label_set))
    # the wrong width: missing/unexpected keys are reported
    wide = SRUNetSmallSegmenter(device="cpu", voxel_size=0.1, checkpoint=str(path))
    with pytest.raises(ConfigError, match="does not fit this"):
        wide.bind(RunContext(label_set))
    assert wide.network is None
    # names: plain names are shipped package data; unknown ones list what is shipped
    with pytest.raises(ConfigError, match="not a shipped srunet checkpoint"):
        seg.resolve_checkpoint("nope")
    assert seg.resolve_checkpoint("runs/x.pt") == Path("runs/x.pt")
    assert seg.resolve_checkpoint("x.ckpt") == Path("x.ckpt")


def test_cuda_forward_matches_cpu(label_set) -> None:
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device: the torch-only sparse conv is checked on CPU only here")
    seg = tiny(label_set)
    pts, _ = labelled_cluster(0, 800)
    batch = PointSetBatch(points=pts, lengths=np.array([800]))
    cpu = seg.segment(batch).scores
    seg.device_name = "cuda"
    seg.network.to("cuda")
    gpu = seg.segment(batch).scores
    np.testing.assert_allclose(cpu, gpu, rtol=1e-3, atol=1e-4)
