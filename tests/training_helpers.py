"""Test doubles for the training tests: a tiny per-point MLP backbone and simple geometric stages.

They stand in for kpconv/srunet and voxel_window/radius_vote/kmeans/subvoxel
(written elsewhere); the tests exercise the contracts, not these stages.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np
import torch
from scipy.spatial import cKDTree

from labelprop.apps.common import store_configs
from labelprop.backbone import NetworkSegmenter, input_features
from labelprop.registry import Registry, register
from labelprop.stages import Accumulator, Clusterer, Densifier, Propagator
from labelprop.types import Clusters, PointSetBatch, Propagation, ReferenceCloud, Scan


def centred(batch: PointSetBatch) -> np.ndarray:
    """``(P, 3)`` float32 xyz minus the mean of each set."""
    sid = batch.set_index
    counts = np.maximum(batch.lengths, 1).astype(np.float64)
    means = np.stack([np.bincount(sid, weights=batch.points[:, k], minlength=batch.num_sets) for k in range(3)], 1)
    return (batch.points - (means / counts[:, None])[sid]).astype(np.float32)


@register("segmenter", "tiny_mlp")
class TinyMLPSegmenter(NetworkSegmenter):
    """Per-point MLP on centred xyz + input features. ``nan_after``: forward returns NaN from that call on."""

    def __init__(self, hidden: int = 16, features: str = "occupancy", checkpoint: Optional[str] = None,
                 device: str = "auto", nan_after: int = -1) -> None:
        super().__init__(features=features, checkpoint=checkpoint, device=device)
        self.hidden = int(hidden)
        self.nan_after = int(nan_after)
        self.calls = 0

    def build_network(self, num_classes: int, in_channels: int) -> torch.nn.Module:
        h = self.hidden
        return torch.nn.Sequential(torch.nn.Linear(3 + in_channels, h), torch.nn.ReLU(), torch.nn.Linear(h, h),
                                   torch.nn.ReLU(), torch.nn.Linear(h, num_classes))

    def prepare(self, batch: PointSetBatch) -> Dict[str, torch.Tensor]:
        x = np.concatenate([centred(batch), input_features(batch, self.features)], axis=1)
        return {"x": torch.from_numpy(np.ascontiguousarray(x, np.float32))}

    def forward(self, prepared: Dict[str, torch.Tensor]) -> torch.Tensor:
        out = self.network(prepared["x"])
        if self.network.training:
            self.calls += 1
            if 0 <= self.nan_after < self.calls:
                out = out * float("nan")
        return out


@register("segmenter", "tiny_mlp_b")
class OtherTinyMLPSegmenter(TinyMLPSegmenter):
    """The same network under another backbone name (for checkpoint refusal)."""


@register("accumulator", "test_window")
class WindowAccumulator(Accumulator):
    """The last ``window`` inserted scans, all points kept."""

    def __init__(self, window: int = 5) -> None:
        self.window = int(window)
        self.scans: List[tuple] = []

    def reset(self) -> None:
        self.scans = []

    def reference(self) -> ReferenceCloud:
        if not self.scans:
            return ReferenceCloud.empty()
        pts, lab, conf, fr, inten = (np.concatenate(x) for x in zip(*self.scans))
        return ReferenceCloud(points=pts, labels=lab, confidences=conf, frames=fr, intensity=inten)

    def insert(self, points, labels, confidences, frame, pose, intensity=None) -> None:
        inten = np.zeros(len(points), np.float32) if intensity is None else intensity.astype(np.float32)
        self.scans.append((points.astype(np.float32), labels.astype(np.int64), confidences.astype(np.float32),
                           np.full(len(points), frame, np.int64), inten))
        self.scans = self.scans[-self.window:]


@register("propagator", "test_nearest")
class NearestPropagator(Propagator):
    """Nearest reference point within ``d_p`` gives its label when static."""

    def __init__(self, d_p: float = 0.3) -> None:
        self.d_p = float(d_p)

    def propagate(self, reference: ReferenceCloud, points: np.ndarray) -> Propagation:
        dist, idx = cKDTree(reference.points).query(points, distance_upper_bound=self.d_p)
        hit = np.isfinite(dist)
        labels = np.full(len(points), -1, np.int64)
        labels[hit] = reference.labels[idx[hit]]
        dyn = self.context.label_set.is_dynamic
        labels[(labels >= 0) & dyn[np.clip(labels, 0, None)]] = -1
        return Propagation(labels, (labels >= 0).astype(np.float32))


@register("clusterer", "test_grid")
class GridClusterer(Clusterer):
    """Residual points grouped by xy cells of ``cell`` metres."""

    def __init__(self, cell: float = 8.0) -> None:
        self.cell = float(cell)

    def cluster(self, points: np.ndarray, residual: np.ndarray) -> Clusters:
        if len(residual) == 0:
            return Clusters.none()
        keys = np.floor(points[residual, :2] / self.cell).astype(np.int64)
        _, cid = np.unique(keys, axis=0, return_inverse=True)
        cid = cid.reshape(-1)
        return Clusters(residual.astype(np.int64), cid.astype(np.int64), int(cid.max()) + 1)


@register("densifier", "test_box")
class BoxDensifier(Densifier):
    """Each cluster plus the reference points inside its bounding box grown by ``margin``."""

    def __init__(self, margin: float = 1.0) -> None:
        self.margin = float(margin)

    def densify(self, points: np.ndarray, scan: Scan, clusters: Clusters, reference: ReferenceCloud) -> PointSetBatch:
        parts: Dict[str, List[np.ndarray]] = {k: [] for k in ("p", "i", "l", "s", "r", "c")}
        lengths = []
        inten = scan.intensity if scan.intensity is not None else np.zeros(len(scan), np.float32)
        labels = scan.labels if scan.labels is not None else np.full(len(scan), -1, np.int64)
        for c in range(clusters.num_clusters):
            cur = clusters.point_index[clusters.cluster_id == c]
            lo, hi = points[cur].min(0) - self.margin, points[cur].max(0) + self.margin
            ref = np.flatnonzero(((reference.points >= lo) & (reference.points <= hi)).all(1)) if len(reference) \
                else np.zeros(0, np.int64)
            parts["p"] += [points[cur], reference.points[ref]]
            parts["i"] += [inten[cur], (reference.intensity if reference.intensity is not None
                                        else np.zeros(len(reference), np.float32))[ref]]
            parts["l"] += [labels[cur], reference.labels[ref]]
            parts["s"] += [cur, np.full(len(ref), -1, np.int64)]
            parts["r"] += [np.full(len(cur), -1, np.int64), ref]
            parts["c"] += [np.ones(len(cur), bool), np.zeros(len(ref), bool)]
            lengths.append(len(cur) + len(ref))
        if not lengths:
            return PointSetBatch(np.zeros((0, 3), np.float32), np.zeros(0, np.int64), np.zeros(0, np.float32),
                                 np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, bool))
        cat = {k: np.concatenate(v) for k, v in parts.items()}
        return PointSetBatch(points=cat["p"].astype(np.float32), lengths=np.array(lengths), intensity=cat["i"].astype(np.float32),
                             labels=cat["l"].astype(np.int64), scan_index=cat["s"], reference_index=cat["r"],
                             is_current=cat["c"])


TEST_STAGES = [("segmenter", "tiny_mlp", TinyMLPSegmenter), ("segmenter", "tiny_mlp_b", OtherTinyMLPSegmenter),
               ("accumulator", "test_window", WindowAccumulator), ("propagator", "test_nearest", NearestPropagator),
               ("clusterer", "test_grid", GridClusterer), ("densifier", "test_box", BoxDensifier)]


def make_registry() -> Registry:
    """The installed plugins plus the test doubles, their config nodes stored for Hydra."""
    registry = Registry.discover(strict=False)
    for kind, name, cls in TEST_STAGES:
        registry.add(kind, name, cls, distribution="tests")
    store_configs(registry)
    return registry




def compose_train(root: Path, tmp: Path, *overrides: str, mode: str = "labelprop") -> Any:
    """The ``train`` config for the tiny sequence at ``root`` with fast, small settings."""
    from hydra import compose, initialize_config_module

    base = [
        f"dataset.root={root}", 'dataset.sequences=["00"]', f"pipeline={mode}", "segmenter=tiny_mlp",
        "odometry=poses", "accumulator=test_window", "propagator=test_nearest", "clusterer=test_grid",
        "densifier=test_box", "trainer=cpu_debug", "trainer.max_steps=4", "data.num_workers=0",
        "data.batch_size=2", "data.val_batch_size=4", "data.steps_per_epoch=4", f"data.cache_dir={tmp / 'cache'}",
        "data.min_labelled_points=10", "progress=false", 'data.val_sequences=["00"]', "data.val_max_samples=6",
        "checkpoint.every_n_steps=1",
    ]
    with initialize_config_module(config_module="labelprop.conf", version_base="1.3"):
        return compose("train", overrides=base + list(overrides))


def net_state(ckpt: Path) -> Dict[str, torch.Tensor]:
    state = torch.load(ckpt, map_location="cpu", weights_only=True)["state_dict"]
    return {k: v for k, v in state.items() if k.startswith("network.")}
