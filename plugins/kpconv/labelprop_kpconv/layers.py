"""KPConv operator and the KPFCNN blocks (rigid kernels, pure PyTorch).

Shapes: ``N`` query points, ``M`` support points, ``H`` neighbour slots,
``K`` kernel points, ``C`` channels. Neighbour tables use the shadow index
``M`` for empty slots; the shadow contributes nothing (zero feature, zero
influence).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from labelprop.errors import ConfigError

from labelprop_kpconv.make_kernel import kernel_path, optimise_kernel

INFLUENCES = ("linear", "constant", "gaussian")
AGGREGATIONS = ("sum", "closest")


def base_kernel(num_points: int = 15) -> np.ndarray:
    """``(K, 3)`` float64 unit disposition (centre first): the shipped one for K=15, else optimised (seed 0)."""
    path = kernel_path(num_points)
    if path.is_file():
        return np.load(path)
    return optimise_kernel(num_points, seed=0)


def layer_kernel(base: np.ndarray, radius: float, seed: int, layer: int, noise: float = 0.01) -> np.ndarray:
    """``(K, 3)`` float32 kernel for one layer: random z-rotation + N(0, noise) jitter, scaled by ``radius``.

    The generator is seeded with ``(seed, layer)``; the centre point stays at the origin.
    """
    rng = np.random.default_rng([int(seed), int(layer)])
    theta = rng.uniform(0.0, 2.0 * math.pi)
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    k = base @ rot.T
    jitter = rng.normal(scale=noise, size=k.shape)
    jitter[0] = 0.0
    return ((k + jitter) * radius).astype(np.float32)


def gather(x: torch.Tensor, inds: torch.Tensor) -> torch.Tensor:
    """``(N, H, C)`` rows ``x[inds]`` of ``x`` ``(M, C)`` for ``inds`` ``(N, H)`` int64 (``index_select``: faster on CPU)."""
    n, h = inds.shape
    return x.index_select(0, inds.reshape(-1)).view(n, h, x.shape[1])


class KPConv(nn.Module):
    """Rigid kernel-point convolution.

    ``out_i = sum_{j in N(i)} sum_k h(|p_j - q_i - x_k|) · x_j W_k`` with
    ``h(d) = max(0, 1 - d / extent)`` (linear influence), ``W`` a ``(K, Cin, Cout)``
    parameter (kaiming-uniform) and ``x_k`` the fixed kernel points (a buffer).

    Args:
        kernel_points: ``(K, 3)`` float32 kernel points in metres.
        in_channels, out_channels: ``Cin``, ``Cout``.
        extent: influence distance in metres.
        influence: ``linear`` | ``constant`` | ``gaussian`` (sigma = 0.3·extent).
        aggregation: ``sum`` over kernel points, or ``closest`` kernel point only.
    """

    def __init__(self, kernel_points: np.ndarray, in_channels: int, out_channels: int, extent: float,
                 influence: str = "linear", aggregation: str = "sum") -> None:
        super().__init__()
        if influence not in INFLUENCES:
            raise ConfigError(f"kp_influence={influence!r}: choose one of {', '.join(INFLUENCES)}")
        if aggregation not in AGGREGATIONS:
            raise ConfigError(f"aggregation={aggregation!r}: choose one of {', '.join(AGGREGATIONS)}")
        kp = torch.as_tensor(np.asarray(kernel_points, np.float32))
        self.register_buffer("kernel_points", kp)
        self.in_channels, self.out_channels = int(in_channels), int(out_channels)
        self.extent = float(extent)
        self.influence, self.aggregation = influence, aggregation
        self.weights = nn.Parameter(torch.empty(kp.shape[0], self.in_channels, self.out_channels))
        nn.init.kaiming_uniform_(self.weights, a=math.sqrt(5))

    def influences(self, q_pts: torch.Tensor, s_pts: torch.Tensor, neighbors: torch.Tensor) -> torch.Tensor:
        """``(N, K, H)`` kernel weights ``h(|p_j - q_i - x_k|)``; zero on shadow slots.

        The shadow support sits at 1e6 m, beyond every extent. Point coordinates
        carry no gradient, so the weights are computed in place.
        """
        s_pad = torch.cat([s_pts, s_pts.new_full((1, 3), 1e6)], dim=0)
        rel = gather(s_pad, neighbors) - q_pts[:, None, :]                           # (N, H, 3)
        kp = self.kernel_points
        d2 = torch.matmul(kp, rel.transpose(1, 2))                                   # (N, K, H)
        d2.mul_(-2.0).add_((rel * rel).sum(-1)[:, None, :]).add_((kp * kp).sum(-1)[None, :, None])
        d2.clamp_(min=0.0)
        if self.influence == "linear":
            w = d2.sqrt_().mul_(-1.0 / self.extent).add_(1.0).clamp_(min=0.0)
        elif self.influence == "constant":
            w = (d2 < self.extent**2).to(d2.dtype)
        else:
            sigma = 0.3 * self.extent
            w = d2.mul_(-1.0 / (2.0 * sigma**2)).exp_()
            w.masked_fill_((neighbors >= s_pts.shape[0])[:, None, :], 0.0)
        if self.aggregation == "closest":
            near = torch.matmul(kp, rel.transpose(1, 2)).mul_(-2.0).add_((kp * kp).sum(-1)[None, :, None])
            w = w * nn.functional.one_hot(near.argmin(dim=1), kp.shape[0]).transpose(1, 2).to(w.dtype)
        return w

    def forward(self, q_pts: torch.Tensor, s_pts: torch.Tensor, neighbors: torch.Tensor,
                x: torch.Tensor) -> torch.Tensor:
        """``(N, Cout)`` from queries ``(N, 3)``, supports ``(M, 3)``, neighbours ``(N, H)`` int64, ``x`` ``(M, Cin)``."""
        n = q_pts.shape[0]
        w = self.influences(q_pts.detach(), s_pts.detach(), neighbors)      # (N, K, H)
        x_pad = torch.cat([x, x.new_zeros(1, x.shape[1])], dim=0)
        nx = gather(x_pad, neighbors)                                      # (N, H, Cin)
        wf = torch.matmul(w, nx)                                           # (N, K, Cin)
        k = self.kernel_points.shape[0]
        return wf.reshape(n, k * self.in_channels) @ self.weights.reshape(k * self.in_channels, self.out_channels)

    def extra_repr(self) -> str:
        return (f"K={self.kernel_points.shape[0]}, {self.in_channels}->{self.out_channels}, extent={self.extent:.3f}, "
                f"influence={self.influence}, aggregation={self.aggregation}")


class BatchNorm(nn.Module):
    """BatchNorm1d over ``(N, C)`` (PyTorch momentum convention), or a bias when disabled."""

    def __init__(self, channels: int, use_bn: bool, momentum: float) -> None:
        super().__init__()
        self.norm = nn.BatchNorm1d(channels, momentum=momentum) if use_bn else None
        self.bias = None if use_bn else nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x) if self.norm is not None else x + self.bias


class Unary(nn.Module):
    """Linear (no bias) + BatchNorm (or bias) + LeakyReLU(0.1) unless ``relu=False``: ``(N, Cin) -> (N, Cout)``."""

    def __init__(self, cin: int, cout: int, use_bn: bool, momentum: float, relu: bool = True) -> None:
        super().__init__()
        self.linear = nn.Linear(cin, cout, bias=False)
        self.norm = BatchNorm(cout, use_bn, momentum)
        self.act = nn.LeakyReLU(0.1) if relu else nn.Identity()

    def forward(self, x: torch.Tensor, pyr: "object" = None) -> torch.Tensor:
        """``pyr`` is ignored (decoder blocks all take ``(x, pyramid)``)."""
        return self.act(self.norm(self.linear(x)))


def max_pool(x: torch.Tensor, inds: torch.Tensor) -> torch.Tensor:
    """``(N, C)``: max over the neighbour rows ``inds`` ``(N, H)`` of ``x`` ``(M, C)``; shadow rows are 0."""
    x_pad = torch.cat([x, x.new_zeros(1, x.shape[1])], dim=0)
    return gather(x_pad, inds).max(dim=1).values


class SimpleBlock(nn.Module):
    """KPConv(in -> out/2) + BN + LeakyReLU at one level."""

    def __init__(self, kernel: np.ndarray, extent: float, cin: int, cout: int, level: int, use_bn: bool,
                 momentum: float, influence: str, aggregation: str) -> None:
        super().__init__()
        self.level = level
        self.conv = KPConv(kernel, cin, cout // 2, extent, influence, aggregation)
        self.norm = BatchNorm(cout // 2, use_bn, momentum)
        self.act = nn.LeakyReLU(0.1)

    def forward(self, x: torch.Tensor, pyr: "object") -> torch.Tensor:
        p = pyr.points[self.level]
        return self.act(self.norm(self.conv(p, p, pyr.neighbors[self.level], x)))


class ResnetBottleneckBlock(nn.Module):
    """Unary in->out/4, KPConv out/4->out/4 + BN + LReLU, unary out/4->out; residual shortcut.

    When ``strided`` the conv queries level ``level+1`` through ``pools[level]`` and the
    shortcut is a max-pool over the same neighbours.
    """

    def __init__(self, kernel: np.ndarray, extent: float, cin: int, cout: int, level: int, strided: bool,
                 use_bn: bool, momentum: float, influence: str, aggregation: str) -> None:
        super().__init__()
        self.level, self.strided = level, strided
        mid = cout // 4
        self.unary1 = Unary(cin, mid, use_bn, momentum) if cin != mid else nn.Identity()
        self.conv = KPConv(kernel, mid, mid, extent, influence, aggregation)
        self.norm = BatchNorm(mid, use_bn, momentum)
        self.unary2 = Unary(mid, cout, use_bn, momentum, relu=False)
        self.shortcut = Unary(cin, cout, use_bn, momentum, relu=False) if cin != cout else nn.Identity()
        self.act = nn.LeakyReLU(0.1)

    def forward(self, x: torch.Tensor, pyr: "object") -> torch.Tensor:
        if self.strided:
            q, s, inds = pyr.points[self.level + 1], pyr.points[self.level], pyr.pools[self.level]
        else:
            q = s = pyr.points[self.level]
            inds = pyr.neighbors[self.level]
        y = self.act(self.norm(self.conv(q, s, inds, self.unary1(x))))
        y = self.unary2(y)
        short = max_pool(x, inds) if self.strided else x
        return self.act(y + self.shortcut(short))


class NearestUpsampleBlock(nn.Module):
    """Level ``level`` -> ``level-1``: each finer point copies its nearest coarse point."""

    def __init__(self, level: int) -> None:
        super().__init__()
        self.level = level

    def forward(self, x: torch.Tensor, pyr: "object") -> torch.Tensor:
        return x.index_select(0, pyr.upsamples[self.level - 1])


def count_parameters(module: nn.Module, trainable_only: bool = True) -> int:
    """Number of (trainable) parameters of ``module``."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


