"""MinkUNet (SRU-Net, "sparse residual U-Net") on the torch-only sparse convolution.

Layout of MinkowskiEngine's ``MinkUNetBase`` (examples/minkunet.py), re-implemented:
stem conv (kernel 5) at tensor stride 1; 4 encoder stages (kernel-2 stride-2 conv,
BN, ReLU, residual blocks) to stride 16; 4 decoder stages (kernel-2 stride-2
transposed conv, BN, ReLU, concatenation with the encoder skip of the same stride
(the stem output at the last stage), residual blocks); a final 1x1 conv with bias.

``MinkUNet.forward(x, rows)`` computes the scores of some stride-1 voxels only: the encoder runs
on every voxel (they all feed the coarser levels), the decoder only where those voxels' receptive
field needs it (:meth:`MinkUNet.decoder_plan`).
"""

from __future__ import annotations

from typing import List, Optional, Sequence, Tuple

from torch import Tensor, nn

from labelprop.errors import ConfigError
from labelprop_srunet.sparse import (
    SparseBatchNorm,
    SparseConv3d,
    SparseConvTranspose3d,
    SparseReLU,
    SparseTensor,
    CoordKey,
    sparse_cat,
)

DEPTHS = {
    14: (1, 1, 1, 1, 1, 1, 1, 1),
    18: (2, 2, 2, 2, 2, 2, 2, 2),
    34: (2, 3, 4, 6, 2, 2, 2, 2),
}
"""Residual blocks per stage of MinkUNet14/18/34."""

DEFAULT_PLANES = (32, 64, 128, 256, 256, 128, 96, 96)
"""MinkUNet "C" planes: encoder stages 1-4 then decoder stages 1-4."""


class BasicBlock(nn.Module):
    """Residual block: 3x3x3 conv-BN-ReLU-conv-BN + identity (1x1 conv-BN when channels change), ReLU."""

    def __init__(self, in_channels: int, out_channels: int, bn_momentum: float = 0.1) -> None:
        super().__init__()
        self.conv1 = SparseConv3d(in_channels, out_channels, 3)
        self.bn1 = SparseBatchNorm(out_channels, momentum=bn_momentum)
        self.conv2 = SparseConv3d(out_channels, out_channels, 3)
        self.bn2 = SparseBatchNorm(out_channels, momentum=bn_momentum)
        self.relu = SparseReLU()
        self.downsample = (
            nn.Sequential(SparseConv3d(in_channels, out_channels, 1), SparseBatchNorm(out_channels, momentum=bn_momentum))
            if in_channels != out_channels else None
        )

    def forward(self, x: SparseTensor, mid: Optional[CoordKey] = None, out: Optional[CoordKey] = None) -> SparseTensor:
        """``mid``, ``out``: the voxels to compute after the first conv and at the end (subsets of
        ``x``'s coordinates, ``mid`` the neighbourhood of ``out``; None: all of ``x``'s)."""
        y = self.relu(self.bn1(self.conv1(x, mid)))
        y = self.bn2(self.conv2(y, out))
        x = x if out is None else x.restrict(out)
        skip = x if self.downsample is None else self.downsample(x)
        return self.relu(y.replace(y.feats + skip.feats))


def _stage(in_channels: int, planes: int, blocks: int, bn_momentum: float) -> nn.Sequential:
    layers = [BasicBlock(in_channels if i == 0 else planes, planes, bn_momentum) for i in range(blocks)]
    return nn.Sequential(*layers)


class _ConvBNReLU(nn.Module):
    def __init__(self, conv: nn.Module, channels: int, bn_momentum: float) -> None:
        super().__init__()
        self.conv, self.bn, self.relu = conv, SparseBatchNorm(channels, momentum=bn_momentum), SparseReLU()

    def forward(self, x: SparseTensor, target: SparseTensor | None = None) -> SparseTensor:
        y = self.conv(x) if target is None else self.conv(x, target)
        return self.relu(self.bn(y))


class MinkUNet(nn.Module):
    """Sparse residual U-Net with 5 tensor strides (1, 2, 4, 8, 16).

    Args:
        in_channels: input feature channels ``F``.
        num_classes: output channels ``C``.
        planes: 8 channel counts (encoder 1-4, decoder 1-4).
        layers: 8 residual block counts; see :data:`DEPTHS`.
        init_dim: stem channels.
        stem_kernel: odd kernel size of the stem conv (5 in MinkUNet).
        bn_momentum: BatchNorm momentum.

    ``forward``: :class:`SparseTensor` with ``(N, F)`` features at stride 1 ->
    ``(N, C)`` logits on the same voxels, same row order.
    """

    NUM_LEVELS = 4

    def __init__(self, in_channels: int, num_classes: int, planes: Sequence[int] = DEFAULT_PLANES,
                 layers: Sequence[int] = DEPTHS[18], init_dim: int = 32, stem_kernel: int = 5,
                 bn_momentum: float = 0.1) -> None:
        super().__init__()
        planes, layers = tuple(int(p) for p in planes), tuple(int(n) for n in layers)
        if len(planes) != 8 or len(layers) != 8:
            raise ConfigError(f"planes and layers need 8 entries (4 down, 4 up stages); got {planes} and {layers}")
        if min(planes) < 1 or min(layers) < 0 or init_dim < 1 or in_channels < 1 or num_classes < 1:
            raise ConfigError(f"channel and block counts must be positive: planes={planes}, layers={layers}")
        if stem_kernel < 1 or stem_kernel % 2 == 0:
            raise ConfigError(f"stem_kernel must be odd, got {stem_kernel}")
        self.stem_kernel = stem_kernel
        m = bn_momentum
        self.stem = _ConvBNReLU(SparseConv3d(in_channels, init_dim, stem_kernel), init_dim, m)
        self.down = nn.ModuleList()
        self.enc = nn.ModuleList()
        ch = init_dim
        for i in range(4):
            self.down.append(_ConvBNReLU(SparseConv3d(ch, ch, 2, 2), ch, m))
            self.enc.append(_stage(ch, planes[i], layers[i], m))
            ch = planes[i]
        skips = [planes[2], planes[1], planes[0], init_dim]
        self.up = nn.ModuleList()
        self.dec = nn.ModuleList()
        for i in range(4):
            self.up.append(_ConvBNReLU(SparseConvTranspose3d(ch, planes[4 + i], 2, 2), planes[4 + i], m))
            self.dec.append(_stage(planes[4 + i] + skips[i], planes[4 + i], layers[4 + i], m))
            ch = planes[4 + i]
        self.final = SparseConv3d(ch, num_classes, 1, bias=True)

    @property
    def margin(self) -> int:
        """Voxel margin the input coordinates need so that every query stays in range."""
        return (max(self.stem_kernel // 2, 1) + 1) << self.NUM_LEVELS

    def forward(self, x: SparseTensor, rows: Optional[Tensor] = None) -> Tensor:
        """``(N, C)`` logits of every voxel of ``x``, or with ``rows`` (sorted unique ``(R,)`` int64
        voxel rows) ``(R, C)`` logits of those voxels only: the same values (up to float32
        summation order), with the decoder computed only where they need it."""
        out = self.stem(x)
        skips = [out]
        for down, enc in zip(self.down, self.enc):
            out = enc(down(out))
            skips.append(out)
        skips.pop()  # the stride-16 output is the bottleneck, not a skip
        plan = [None] * len(self.dec) if rows is None else self.decoder_plan(x, rows)
        for up, dec, stage in zip(self.up, self.dec, plan):
            skip = skips.pop()
            if stage is None:
                out = dec(sparse_cat(up(out, skip), skip))
                continue
            first, sets = stage
            out = sparse_cat(up(out, first), skip.restrict(first))
            for block, (mid, end) in zip(dec, sets):
                out = block(out, mid, end)
        out = self.final(out).feats
        if rows is not None and plan[-1] is None:  # nothing restricted: select the rows
            out = out.index_select(0, rows)
        return out

    max_restricted_share = 0.75
    """A decoder stage is restricted only when it then computes at most this share of its voxels
    (the coarser stages, whose voxels the restriction would barely thin, run on all of theirs)."""

    def decoder_plan(self, x: SparseTensor, rows: Tensor) -> List[Optional[Tuple[CoordKey, List[Tuple[CoordKey, CoordKey]]]]]:
        """Per decoder stage (coarsest first), None (all its voxels) or ``(input, [(mid, out)] per
        block)``: the coordinate keys (:meth:`SparseContext.restrict`) the stage computes so that the
        final stride-1 voxels ``rows`` get their exact scores. Worked out from the finest stage up:
        a block's output voxels need its second conv's inputs (their neighbourhood), which need the
        first conv's (the neighbourhood of that); the stage's input voxels need their parents at the
        next coarser stride."""
        ctx = x.context
        plan: List[Optional[Tuple[CoordKey, List[Tuple[CoordKey, CoordKey]]]]] = [None] * len(self.dec)
        need = rows
        stride = 1
        for i in reversed(range(len(self.dec))):
            key = (stride, "")
            total = ctx.keys[key].numel()
            if need.numel() > self.max_restricted_share * total:
                break  # the neighbourhoods below only grow the set
            sets = []
            for j in reversed(range(len(self.dec[i]))):
                block = self.dec[i][j]
                mid = ctx.neighbourhood(key, need, block.conv2.kernel_size)
                sets.append((need, mid))
                need = ctx.neighbourhood(key, mid, block.conv1.kernel_size)
            if need.numel() > self.max_restricted_share * total:
                break
            tag = f"scored{i}"
            blocks = [(ctx.restrict(key, mid, f"{tag}.{j}m"), ctx.restrict(key, end, f"{tag}.{j}o"))
                      for j, (end, mid) in enumerate(reversed(sets))]
            plan[i] = (ctx.restrict(key, need, f"{tag}.in"), blocks)
            if i == 0:
                break
            need = ctx.parents(key, need)
            stride *= 2
        return plan


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def layers_for(depth: int, layers: Sequence[int] | None) -> Tuple[int, ...]:
    """Block counts from an explicit ``layers`` or a named ``depth`` (14, 18, 34)."""
    if layers is not None and len(layers):
        return tuple(int(n) for n in layers)
    if depth not in DEPTHS:
        raise ConfigError(f"depth={depth}: choose one of {sorted(DEPTHS)} or give layers explicitly")
    return DEPTHS[depth]
