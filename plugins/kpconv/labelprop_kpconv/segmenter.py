"""Segmenters ``kpconv`` (KPFCNN, paper defaults) and ``kpconv_small`` (narrow CPU/demo preset)."""

from __future__ import annotations

import logging
from typing import Optional, Tuple

import numpy as np
import torch

from labelprop.backbone import NetworkSegmenter, input_features
from labelprop.errors import ConfigError
from labelprop.registry import preset, register
from labelprop.stages import RunContext
from labelprop.types import PointSetBatch

from labelprop_kpconv.layers import AGGREGATIONS, INFLUENCES
from labelprop_kpconv.network import ARCHITECTURE, KPFCNN, num_levels
from labelprop_kpconv.pyramid import Pyramid, build_pyramid

log = logging.getLogger(__name__)

DEFAULT_LIMITS: Tuple[int, ...] = (40, 40, 40, 40, 40)
"""Neighbour caps per level (a fixed choice; see ``pyramid.calibrate_neighbor_limits``)."""


@register("segmenter", "kpconv")
class KPConvSegmenter(NetworkSegmenter):
    """KPConv (KPFCNN, rigid kernels) over batches of point sets.

    Each set is centred (mean), grid-sub-sampled at ``first_subsampling_dl`` and
    pushed through a 5-level neighbour pyramid; scores of the level-0 points are
    copied to every input point (nearest level-0 point of the same set).

    Args:
        features: ``occupancy`` (constant 1), ``intensity`` or ``occupancy+intensity``.
        checkpoint: None, a path, or a shipped name (``labelprop_kpconv/checkpoints/<name>.pt``).
        device: ``cpu``, ``cuda[:i]`` or ``auto``.
        first_subsampling_dl: level-0 grid size in metres (0.06).
        conv_radius: neighbour radius in grid units (2.5).
        kp_extent: kernel-point influence extent in grid units (1.2).
        num_kernel_points: kernel points incl. the fixed centre (15; the shipped disposition).
        kp_influence: ``linear`` (default), ``constant`` or ``gaussian``.
        aggregation: ``sum`` (default) or ``closest``.
        first_features_dim: level-0 width (128; doubles per level).
        use_batch_norm: BatchNorm after each conv/unary (else a bias).
        batch_norm_momentum: PyTorch convention, weight of the *new* batch (0.02). The
            0.99 found in some KPConv/3DLabelProp configs is the TF convention and, read
            by PyTorch, makes running stats follow the last batch.
        neighbor_limits: neighbour cap per level (5 values).
        kernel_seed: seed of the per-layer kernel rotations/jitter.
        neighbor_workers: threads per KD-tree query in :meth:`prepare` (-1: all cores;
            use 1 inside DataLoader workers).
        temperature: inference softmax temperature (1: off; see :class:`NetworkSegmenter`).
    """

    checkpoint_package = "labelprop_kpconv"
    checkpoint_label = "KPConv"
    geometry_keys = ("first_subsampling_dl", "conv_radius", "kp_extent")

    def __init__(
        self,
        features: str = "occupancy",
        checkpoint: Optional[str] = None,
        device: str = "auto",
        first_subsampling_dl: float = 0.06,
        conv_radius: float = 2.5,
        kp_extent: float = 1.2,
        num_kernel_points: int = 15,
        kp_influence: str = "linear",
        aggregation: str = "sum",
        first_features_dim: int = 128,
        use_batch_norm: bool = True,
        batch_norm_momentum: float = 0.02,
        neighbor_limits: Tuple[int, ...] = DEFAULT_LIMITS,
        kernel_seed: int = 0,
        neighbor_workers: int = -1,
        temperature: float = 1.0,
    ) -> None:
        super().__init__(features=features, checkpoint=checkpoint, device=device, temperature=temperature)
        levels = num_levels(ARCHITECTURE)
        limits = tuple(int(v) for v in neighbor_limits)
        checks = [
            (first_subsampling_dl > 0, f"first_subsampling_dl={first_subsampling_dl} must be > 0"),
            (conv_radius > 0, f"conv_radius={conv_radius} must be > 0"),
            (kp_extent > 0, f"kp_extent={kp_extent} must be > 0"),
            (num_kernel_points >= 2, f"num_kernel_points={num_kernel_points} must be >= 2"),
            (kp_influence in INFLUENCES, f"kp_influence={kp_influence!r}: choose one of {', '.join(INFLUENCES)}"),
            (aggregation in AGGREGATIONS, f"aggregation={aggregation!r}: choose one of {', '.join(AGGREGATIONS)}"),
            (first_features_dim >= 4 and first_features_dim % 4 == 0,
             f"first_features_dim={first_features_dim} must be a positive multiple of 4"),
            (0.0 < batch_norm_momentum <= 1.0, f"batch_norm_momentum={batch_norm_momentum} must be in (0, 1] "
             "(PyTorch convention: 0.02 means running = 0.98*running + 0.02*batch)"),
            (len(limits) == levels and min(limits, default=0) >= 1,
             f"neighbor_limits={list(limits)}: give {levels} positive caps, one per level"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ConfigError(f"segmenter.{msg}")
        if batch_norm_momentum > 0.5:
            log.warning("segmenter.batch_norm_momentum=%s is a TF-convention value read in the PyTorch "
                        "convention: running statistics will follow the last batch", batch_norm_momentum)
        self.first_subsampling_dl = float(first_subsampling_dl)
        self.conv_radius = float(conv_radius)
        self.kp_extent = float(kp_extent)
        self.num_kernel_points = int(num_kernel_points)
        self.kp_influence = kp_influence
        self.aggregation = aggregation
        self.first_features_dim = int(first_features_dim)
        self.use_batch_norm = bool(use_batch_norm)
        self.batch_norm_momentum = float(batch_norm_momentum)
        self.neighbor_limits = limits
        self.kernel_seed = int(kernel_seed)
        self.neighbor_workers = int(neighbor_workers)

    def bind(self, context: RunContext) -> None:
        """Build the network; a checkpoint whose tensor shapes do not fit is a :class:`ConfigError`."""
        try:
            super().bind(context)
        except RuntimeError as err:
            self.network = None
            if "size mismatch" not in str(err):
                raise
            first = next((line.strip() for line in str(err).splitlines() if "size mismatch" in line), "")
            raise ConfigError(
                f"checkpoint {self.checkpoint} does not fit this network ({first}); check first_features_dim, "
                "num_kernel_points, features and the class count against the checkpoint's training config"
            ) from None

    def build_network(self, num_classes: int, in_channels: int) -> torch.nn.Module:
        """A fresh :class:`KPFCNN`; weights drawn from a generator seeded with the run seed."""
        seed = self.context.seed if self.context is not None else 0
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            return KPFCNN(
                num_classes, in_channels, self.first_features_dim, self.first_subsampling_dl, self.conv_radius,
                self.kp_extent, self.num_kernel_points, self.kp_influence, self.aggregation, self.use_batch_norm,
                self.batch_norm_momentum, self.kernel_seed,
            )

    def prepare(self, batch: PointSetBatch) -> Pyramid:
        """CPU: centre, sub-sample and build the neighbour pyramid of ``batch`` (picklable)."""
        return self._pyramid(batch, labels=batch.labels)

    def prepare_scored(self, batch: PointSetBatch, rows: Optional[np.ndarray]) -> Pyramid:
        """:meth:`prepare` whose ``projection`` covers the input rows ``rows`` only (None: all)."""
        return self._pyramid(batch, project=rows)

    def _pyramid(self, batch: PointSetBatch, labels: Optional[np.ndarray] = None,
                 project: Optional[np.ndarray] = None) -> Pyramid:
        return build_pyramid(
            batch.points, batch.lengths, input_features(batch, self.features), self.first_subsampling_dl,
            self.conv_radius, self.neighbor_limits, labels=labels, workers=self.neighbor_workers, project=project,
        )

    def forward_scored(self, prepared: Pyramid, rows: Optional[np.ndarray]) -> torch.Tensor:
        """``(R, C)`` logits of the rows the pyramid projects (see :meth:`prepare_scored`): the last
        decoder level runs on their level-0 points only."""
        if self.network is None:
            raise ConfigError("segmenter used before bind(): build it through the pipeline")
        if rows is None:
            return self.forward(prepared)
        if prepared.num_input_points == 0 or prepared.points[0].shape[0] == 0:
            return prepared.features.new_zeros((prepared.num_input_points, self.network.num_classes))
        needed, inverse = torch.unique(prepared.projection, sorted=True, return_inverse=True)
        return self.network(prepared, rows0=needed).index_select(0, inverse)

    def forward(self, prepared: Pyramid) -> torch.Tensor:
        """``(P, C)`` logits for every input point of the prepared batch."""
        if self.network is None:
            raise ConfigError("segmenter used before bind(): build it through the pipeline")
        if prepared.num_input_points == 0 or prepared.points[0].shape[0] == 0:
            return prepared.features.new_zeros((prepared.num_input_points, self.network.num_classes))
        return self.network(prepared).index_select(0, prepared.projection)


KPConvSmallSegmenter = preset(
    KPConvSegmenter, "segmenter", "kpconv_small", "KPConvSmallSegmenter",
    doc="``kpconv`` with a narrow width (``first_features_dim=32``) and tighter caps: CPU and demo preset. "
        "Same layout, kernel and radii as ``kpconv``; only the defaults differ.",
    first_features_dim=32, neighbor_limits=(30, 30, 30, 30, 30),
)
