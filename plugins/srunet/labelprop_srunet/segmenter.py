"""The ``srunet`` / ``srunet_small`` segmenters: MinkUNet on voxelised point sets."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
import torch
from torch import Tensor

import labelprop
from labelprop.registry import preset
from labelprop.backbone import NetworkSegmenter, input_features
from labelprop.errors import ConfigError, DataError
from labelprop.stages import RunContext
from labelprop.types import PointSetBatch
from labelprop_srunet.network import DEFAULT_PLANES, MinkUNet, layers_for
from labelprop_srunet.sparse import KeyLayout, SparseContext, SparseTensor


@dataclass
class VoxelBatch:
    """A prepared batch (CPU, picklable; moved to the device by ``to_device``).

    Attributes:
        keys: ``(V,)`` int64 sorted unique packed voxel keys (set index in the key).
        feats: ``(V, F)`` float32 mean input features of the points in each voxel.
        inverse: ``(P,)`` int64 voxel row of every input point.
        axis_bits / batch_bits: the :class:`KeyLayout` of ``keys``.
        num_sets: ``B``.
    """

    keys: Tensor
    feats: Tensor
    inverse: Tensor
    axis_bits: int
    batch_bits: int
    num_sets: int

    @property
    def layout(self) -> KeyLayout:
        return KeyLayout(self.axis_bits, self.batch_bits)

    def sparse_tensor(self) -> SparseTensor:
        """Stride-1 :class:`SparseTensor` with a fresh kernel-map cache."""
        ctx = SparseContext(self.layout)
        ctx.keys[(1, "")] = self.keys
        return SparseTensor(self.feats, (1, ""), ctx)


def voxelize(points: np.ndarray, lengths: np.ndarray, feats: np.ndarray, voxel_size: float, margin: int) -> VoxelBatch:
    """Centre each set, voxelise at ``voxel_size`` and average features per voxel.

    Args:
        points: ``(P, 3)`` float xyz, finite. lengths: ``(B,)`` int64 points per set.
        feats: ``(P, F)`` float32 point features. margin: voxels added around the scene.

    The centring and the division are in float64 (world coordinates far from the origin keep their
    voxel), in place on one ``(3, P)`` copy; a constant feature column (occupancy) is not averaged.
    """
    lengths = np.asarray(lengths, np.int64)
    num_sets = len(lengths)
    f = np.ascontiguousarray(feats, dtype=np.float32)
    if len(points) == 0:
        return VoxelBatch(torch.zeros(0, dtype=torch.int64), torch.from_numpy(f.reshape(0, f.shape[1])),
                          torch.zeros(0, dtype=torch.int64), 1, KeyLayout.fit(1, max(num_sets, 1)).batch_bits, num_sets)
    # (3, P) rows: every pass below reads one contiguous row per axis
    grid = np.ascontiguousarray(np.asarray(points).T, dtype=np.float64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    filled = lengths > 0
    means = np.zeros((3, num_sets))
    means[:, filled] = np.add.reduceat(grid, starts[filled], axis=1) / lengths[filled]
    grid -= means if num_sets == 1 else np.repeat(means, lengths, axis=1)
    grid /= voxel_size
    np.floor(grid, out=grid)
    cells = grid.astype(np.int64)
    cells -= (cells.min(axis=1) - margin)[:, None]
    layout = KeyLayout.fit(int(cells.max()) + margin, num_sets)
    s = layout.axis_bits
    packed = cells[0] << (2 * s)
    packed |= cells[1] << s
    packed |= cells[2]
    if num_sets > 1:
        packed |= np.repeat(np.arange(num_sets, dtype=np.int64) << (3 * s), lengths)
    keys, inverse = torch.unique(torch.from_numpy(packed), sorted=True, return_inverse=True)
    if f.shape[1] == 1 and f.size and (f == f[0, 0]).all():  # constant (occupancy): every voxel's mean
        vfeats = torch.full((len(keys), 1), float(f[0, 0]))
    else:
        vox_counts = torch.bincount(inverse, minlength=len(keys)).to(torch.float32)
        vfeats = torch.zeros(len(keys), f.shape[1]).index_add_(0, inverse, torch.from_numpy(f)) / vox_counts[:, None]
    return VoxelBatch(keys, vfeats, inverse, layout.axis_bits, layout.batch_bits, num_sets)


@labelprop.register("segmenter", "srunet")
class SRUNetSegmenter(NetworkSegmenter):
    """SRU-Net (MinkUNet18/34 family) on sparse voxels; torch only.

    Each point set is centred, voxelised at ``voxel_size``; voxel features are the
    mean of the point features; every input point gets the scores of its voxel.

    Args:
        voxel_size: voxel edge in metres (0.05 in MinkUNet/3DLabelProp).
        planes: 8 channel counts, encoder stages 1-4 then decoder stages 1-4.
        depth: 14, 18 or 34 (residual blocks per stage from MinkUNet14/18/34).
        layers: 8 explicit block counts (overrides ``depth``).
        init_dim: stem channels.
        stem_kernel: stem kernel size (odd).
        bn_momentum: BatchNorm momentum.
        merge_sets: at inference (:meth:`segment`), voxelise the batch's sets on one grid as one
            sparse tensor, so a voxel several densified clusters share is computed once and every
            copy of a point gets the same scores. A pipeline's batch is one frame's sets in one
            coordinate frame, which is what makes the merge meaningful; training batches (sets of
            different frames) are never merged. Off in ``srunet`` (the paper segments each cluster
            alone), on in ``srunet_small``.
        features: ``occupancy``, ``intensity`` or ``occupancy+intensity`` (:class:`labelprop.backbone.NetworkSegmenter`).
        checkpoint: None, a path, or a shipped name (``labelprop_srunet/checkpoints/<name>.pt``).
        device: ``cpu``, ``cuda[:i]`` or ``auto``.
        temperature: inference softmax temperature (1: off; see :class:`labelprop.backbone.NetworkSegmenter`).
    """

    checkpoint_package = "labelprop_srunet"
    checkpoint_label = "srunet"
    geometry_keys = ("voxel_size",)

    def __init__(self, voxel_size: float = 0.05, planes: Tuple[int, ...] = DEFAULT_PLANES, depth: int = 18,
                 layers: Optional[Tuple[int, ...]] = None, init_dim: int = 32, stem_kernel: int = 5,
                 bn_momentum: float = 0.1, merge_sets: bool = False, features: str = "occupancy",
                 checkpoint: Optional[str] = None, device: str = "auto", temperature: float = 1.0) -> None:
        super().__init__(features=features, checkpoint=checkpoint, device=device, temperature=temperature)
        if not voxel_size > 0:
            raise ConfigError(f"segmenter.voxel_size={voxel_size!r} must be > 0 (metres)")
        self.voxel_size = float(voxel_size)
        self.planes = tuple(int(p) for p in planes)
        self.layers = layers_for(int(depth), layers)
        self.depth = int(depth)
        self.init_dim = int(init_dim)
        self.stem_kernel = int(stem_kernel)
        self.bn_momentum = float(bn_momentum)
        self.merge_sets = bool(merge_sets)
        if len(self.planes) != 8:
            raise ConfigError(f"segmenter.planes needs 8 entries (4 down, 4 up stages), got {list(self.planes)}")
        if len(self.layers) != 8:
            raise ConfigError(f"segmenter.layers needs 8 entries (4 down, 4 up stages), got {list(self.layers)}")
        if self.stem_kernel < 1 or self.stem_kernel % 2 == 0:
            raise ConfigError(f"segmenter.stem_kernel={self.stem_kernel} must be odd")

    @property
    def margin(self) -> int:
        return (max(self.stem_kernel // 2, 1) + 1) << MinkUNet.NUM_LEVELS

    def bind(self, context: RunContext) -> None:
        """Build the network; a checkpoint whose tensors have other shapes is a ConfigError."""
        try:
            super().bind(context)
        except ConfigError:
            self.network = None  # a half-built segmenter must not look usable
            raise
        except RuntimeError as err:  # older cores: load_state_dict's RuntimeError on size mismatches
            self.network = None
            first = next((line.strip() for line in str(err).splitlines() if "size mismatch" in line), str(err)[:200])
            raise ConfigError(
                f"checkpoint {self.checkpoint} does not fit this srunet ({first}); "
                "set planes / layers / init_dim / stem_kernel / features as when it was trained"
            ) from None

    def build_network(self, num_classes: int, in_channels: int) -> MinkUNet:
        return MinkUNet(in_channels, num_classes, planes=self.planes, layers=self.layers, init_dim=self.init_dim,
                        stem_kernel=self.stem_kernel, bn_momentum=self.bn_momentum)

    def prepare(self, batch: PointSetBatch) -> VoxelBatch:
        """Centre, voxelise, average features. Raises DataError on non-finite input."""
        return self._voxelize(batch, batch.lengths)

    def prepare_scored(self, batch: PointSetBatch, rows: Optional[np.ndarray]) -> VoxelBatch:
        """:meth:`prepare`; with ``merge_sets`` the sets are voxelised as one (see the class doc)."""
        if self.merge_sets and len(batch.lengths) > 1:
            return self._voxelize(batch, np.array([len(batch)], np.int64))
        return self.prepare(batch)

    def _voxelize(self, batch: PointSetBatch, lengths: np.ndarray) -> VoxelBatch:
        points = np.asarray(batch.points)
        if not np.isfinite(points).all():  # one flat test; rows are counted only for the message
            bad = int((~np.isfinite(points).all(axis=1)).sum())
            raise DataError(f"srunet: {bad} of {len(points)} points have non-finite coordinates; "
                            "drop them before segmentation")
        feats = input_features(batch, self.features)
        if not np.isfinite(feats).all():
            bad = int((~np.isfinite(feats).all(axis=1)).sum())
            raise DataError(f"srunet: {bad} of {len(points)} points have non-finite {self.features} "
                            "features (intensity NaN/inf); clean or drop them")
        return voxelize(points, lengths, feats, self.voxel_size, self.margin)

    def forward(self, prepared: VoxelBatch) -> Tensor:
        """``(P, C)`` logits: network scores of each input point's voxel."""
        if self.network is None:
            raise ConfigError("segmenter used before bind(): build it through the pipeline")
        if prepared.keys.numel() == 0:
            p = self.network.final.weight
            return p.new_zeros((prepared.inverse.numel(), p.shape[2])) + 0.0 * p.sum()
        logits = self.network(prepared.sparse_tensor())
        return logits.index_select(0, prepared.inverse)

    def forward_scored(self, prepared: VoxelBatch, rows: Optional[np.ndarray]) -> Tensor:
        """``(R, C)`` logits of the input rows ``rows`` (None: all): the encoder on every voxel (the
        context), the decoder only where the voxels of those rows need it (:meth:`MinkUNet.forward`)."""
        if rows is None or prepared.keys.numel() == 0:
            return super().forward_scored(prepared, rows)
        take = torch.from_numpy(np.asarray(rows, np.int64)).to(prepared.inverse.device)
        voxels, at = torch.unique(prepared.inverse.index_select(0, take), sorted=True, return_inverse=True)
        return self.network(prepared.sparse_tensor(), voxels).index_select(0, at)


SRUNetSmallSegmenter = preset(
    SRUNetSegmenter, "segmenter", "srunet_small", "SRUNetSmallSegmenter",
    doc="A narrow MinkUNet14-style preset on 15 cm voxels for CPU runs and demos (same args as ``srunet``): "
        "sized for a whole 3DLabelProp frame on 2 CPU cores (figures: docs/performance.md, \"Whole frame\").",
    planes=(16, 32, 64, 64, 64, 64, 48, 48), depth=14, init_dim=16, stem_kernel=3, voxel_size=0.15,
    merge_sets=True,
)
