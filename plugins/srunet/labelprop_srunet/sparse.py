"""Torch-only sparse voxel convolution (no compiled extension).

Algorithm (sorting based, cf. Minuet; kernel-map caching as in MinkowskiEngine's
coordinate manager / spconv's ``indice_key``):

* Voxel coordinates ``(b, x, y, z)`` (non-negative int64, a margin away from 0)
  are packed into one int64 key ``b << 3S | x << 2S | y << S | z``
  (:class:`KeyLayout`). Keys of a sparse tensor are sorted and unique.
* Submanifold kernel map: packing is linear, so the neighbour at offset
  ``(dx, dy, dz)`` has key ``key + (dx << 2S | dy << S | dz)``; it is found by
  ``torch.searchsorted`` in the sorted keys (the margin keeps every query inside
  its own fields). The centre offset is the identity and is never searched.
* Kernel 2 / stride 2 down-sampling: output keys are ``unique(pack(b, c >> 1))``;
  every input maps to exactly one output with kernel index
  ``(x & 1) << 2 | (y & 1) << 1 | (z & 1)``: no search.
* Transposed convolutions reuse the forward map reversed, so they land exactly on
  the stored fine coordinates.
* Maps are cached per (coordinate key, kernel, stride, dilation) on the
  :class:`SparseContext` shared by all tensors derived from one input.
* Restricted outputs (inference of a few voxels' scores): a *subset* coordinate set
  (:meth:`SparseContext.restrict`) holds some rows of a full one; a convolution onto it
  keeps the full map's pairs whose output is in the subset, in the same order, so each
  output sums the same terms in the same order as the full convolution.
* Compute is gather - GEMM - scatter over pairs stored CSR by kernel offset:
  per offset (and chunk) one ``index_select``, one ``mm``, one ``index_add_``,
  with a hand-written backward (the same dataflow on the transposed map).

Conventions: ``N`` active voxels, ``K`` kernel volume, ``M`` (in, out) pairs.
Weights are ``(K, C_in, C_out)``; offset ``k`` enumerates ``(dx, dy, dz)`` in
C order (``dz`` fastest), i.e. the layout of ``conv3d`` weights
``(C_out, C_in, kx, ky, kz)`` after ``permute(2, 3, 4, 1, 0)``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from labelprop.errors import ConfigError

CoordKey = Tuple[int, str]
"""Identifies a coordinate set: (tensor stride, tag). Tag ``""`` is the MinkUNet pyramid."""


# ---------------------------------------------------------------------------------------
# Key packing
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class KeyLayout:
    """Bit layout of a packed voxel key: ``batch_bits`` + 3 x ``axis_bits`` <= 63."""

    axis_bits: int
    batch_bits: int

    def __post_init__(self) -> None:
        if self.axis_bits < 1 or self.batch_bits < 0 or 3 * self.axis_bits + self.batch_bits > 63:
            raise ConfigError(
                f"voxel keys need 3 x {self.axis_bits} axis bits + {self.batch_bits} batch bits > 63: "
                "the scene is too large for the voxel size (increase voxel_size) or the batch holds too many sets"
            )

    @staticmethod
    def fit(max_coord: int, num_sets: int) -> "KeyLayout":
        """Smallest layout holding coordinates ``0..max_coord`` and ``num_sets`` batch indices."""
        return KeyLayout(axis_bits=max(int(max_coord).bit_length(), 1), batch_bits=max(int(num_sets - 1).bit_length(), 0))

    @property
    def axis_mask(self) -> int:
        return (1 << self.axis_bits) - 1

    def pack(self, coords: Tensor) -> Tensor:
        """``(N, 4)`` int64 ``(b, x, y, z)`` -> ``(N,)`` int64 keys."""
        s = self.axis_bits
        return (coords[:, 0] << (3 * s)) | (coords[:, 1] << (2 * s)) | (coords[:, 2] << s) | coords[:, 3]

    def unpack(self, keys: Tensor) -> Tensor:
        """``(N,)`` int64 keys -> ``(N, 4)`` int64 ``(b, x, y, z)``."""
        s, m = self.axis_bits, self.axis_mask
        return torch.stack([keys >> (3 * s), (keys >> (2 * s)) & m, (keys >> s) & m, keys & m], dim=1)

    def delta(self, dx: int, dy: int, dz: int) -> int:
        """Key difference of the spatial offset ``(dx, dy, dz)`` (valid inside the margin)."""
        s = self.axis_bits
        return (dx << (2 * s)) + (dy << s) + dz


def kernel_offsets(kernel_size: int, dilation: int = 1) -> List[Tuple[int, int, int]]:
    """The ``K = kernel_size**3`` offsets in weight order (``dz`` fastest).

    Odd kernels are centred (``-r..r``); even kernels start at 0 (the strided case).
    """
    if kernel_size % 2:
        r = kernel_size // 2
        rng = [d * dilation for d in range(-r, r + 1)]
    else:
        rng = [d * dilation for d in range(kernel_size)]
    return list(itertools.product(rng, rng, rng))


# ---------------------------------------------------------------------------------------
# Kernel maps and the shared context
# ---------------------------------------------------------------------------------------
@dataclass
class KernelMap:
    """(input, output) voxel pairs of a convolution, CSR by kernel offset.

    Attributes:
        in_idx: ``(M,)`` int64 input rows, pairs of offset ``k`` at ``ptr[k]:ptr[k+1]``.
        out_idx: ``(M,)`` int64 output rows of the same pairs.
        ptr: ``K + 1`` python ints, segment starts (host side: no device sync in compute).
        num_in: input voxel count; num_out: output voxel count.
        identity: offset index whose pairs are ``i -> i`` for every voxel (the
            submanifold centre; not stored in the arrays), or -1.
        identity_rows: with ``identity >= 0``, ``(num_out,)`` int64 the input row of each output
            at the centre offset (a map onto a subset of its input's voxels); None: ``i -> i``.
    """

    in_idx: Tensor
    out_idx: Tensor
    ptr: Tuple[int, ...]
    num_in: int
    num_out: int
    identity: int = -1
    identity_rows: Optional[Tensor] = None

    @property
    def kernel_volume(self) -> int:
        return len(self.ptr) - 1

    @property
    def num_pairs(self) -> int:
        return int(self.ptr[-1]) + (self.num_out if self.identity >= 0 else 0)

    def transposed(self) -> "KernelMap":
        """The map of the transposed convolution (inputs and outputs swapped)."""
        if self.identity_rows is not None:
            raise ConfigError("a map onto a subset of voxels has no transposed map")
        return KernelMap(self.out_idx, self.in_idx, self.ptr, self.num_out, self.num_in, self.identity)

    def onto(self, out_rows: Tensor, out_rank: Tensor, in_rank: Optional[Tensor]) -> "KernelMap":
        """This map restricted to the outputs ``out_rows`` (sorted unique ``(n,)`` int64), in the
        order of its pairs.

        ``out_rank``: ``(num_out,)`` int64 the row of each output in ``out_rows`` (-1 outside);
        ``in_rank``: ``(num_in,)`` int64 the row of each input in the restricted input (-1 outside;
        None: the whole input). The restricted input must hold every input the kept pairs read.
        """
        rank = out_rank.index_select(0, self.out_idx)
        kept = (rank >= 0).nonzero().squeeze(1)  # ascending: the kept pairs in their order
        in_idx = self.in_idx.index_select(0, kept)
        out_idx = rank.index_select(0, kept)
        # the offsets' segments end where their last pair would be among the kept positions
        bounds = torch.tensor(self.ptr[1:], dtype=torch.int64, device=kept.device)
        ptr = (0, *torch.searchsorted(kept, bounds).tolist())
        ident = None
        num_in = self.num_in
        if in_rank is not None:
            in_idx = in_rank.index_select(0, in_idx)
            num_in = int((in_rank >= 0).sum())
            if in_idx.numel() and int(in_idx.min()) < 0:
                raise ConfigError("the restricted input lacks voxels its outputs read: restrict it to their neighbourhood")
        if self.identity >= 0:
            ident = out_rows if in_rank is None else in_rank.index_select(0, out_rows)
            if ident.numel() and int(ident.min()) < 0:
                raise ConfigError("the restricted input lacks the output voxels themselves")
        return KernelMap(in_idx, out_idx, ptr, num_in, out_rows.numel(), self.identity, ident)


@dataclass
class SparseContext:
    """Coordinates and kernel maps shared by every tensor derived from one input.

    Attributes:
        layout: key packing.
        keys: sorted unique ``(N_s,)`` int64 keys per coordinate key.
        maps: cached kernel maps, keyed by ``(kind, in_key, out_key, kernel, stride, dilation)``.
        down: for each coarse coordinate key made by a strided conv, the fine key it came from.
    """

    layout: KeyLayout
    keys: Dict[CoordKey, Tensor] = field(default_factory=dict)
    maps: Dict[tuple, KernelMap] = field(default_factory=dict)
    down: Dict[CoordKey, Tuple[CoordKey, int, int, int]] = field(default_factory=dict)
    subsets: Dict[CoordKey, Tuple[CoordKey, Tensor, Tensor]] = field(default_factory=dict)
    """For each subset coordinate key (:meth:`restrict`): its full key, its rows there (sorted
    unique ``(n,)`` int64) and the rank of every full row in it (``(N,)`` int64, -1 outside)."""

    # ----- subsets (restricted outputs) -----------------------------------------------
    def restrict(self, key: CoordKey, rows: Tensor, tag: str) -> CoordKey:
        """Register the voxels ``rows`` (sorted unique ``(n,)`` int64) of the full coordinate set
        ``key`` as the coordinates ``(stride, tag)``; returns that key."""
        if key in self.subsets:
            raise ConfigError(f"restrict: {key} is itself a subset; restrict its full coordinates {self.subsets[key][0]}")
        out_key = (key[0], tag)
        if out_key in self.keys:
            raise ConfigError(f"coordinate key {out_key} already exists")
        full = self.keys[key]
        rank = torch.full((full.numel(),), -1, dtype=torch.int64, device=full.device)
        rank[rows] = torch.arange(rows.numel(), device=full.device)
        self.keys[out_key] = full.index_select(0, rows)
        self.subsets[out_key] = (key, rows, rank)
        return out_key

    def full_of(self, key: CoordKey) -> Tuple[CoordKey, Optional[Tensor], Optional[Tensor]]:
        """``(full key, rows, rank)`` of a coordinate key (rows and rank None for a full one)."""
        if key in self.subsets:
            return self.subsets[key]
        return key, None, None

    def neighbourhood(self, key: CoordKey, rows: Tensor, kernel_size: int = 3) -> Tensor:
        """Sorted rows ``(m,)`` int64 of the full coordinates ``key`` that a submanifold conv of
        ``kernel_size`` reads to compute the outputs ``rows`` (the rows themselves included)."""
        kmap = self.submanifold_map(key, kernel_size)
        mask = torch.zeros(kmap.num_out, dtype=torch.bool, device=rows.device)
        mask[rows] = True
        mask[kmap.in_idx[mask.index_select(0, kmap.out_idx)]] = True
        return mask.nonzero().squeeze(1)

    def parents(self, fine: CoordKey, rows: Tensor) -> Tensor:
        """Sorted rows ``(m,)`` int64 of the kernel-2 stride-2 coordinates made from the full
        coordinates ``fine`` that hold the voxels ``rows`` of ``fine``."""
        kmap, _ = self.downsample_map(fine, 2, 2, 0)
        parent = torch.empty(kmap.num_in, dtype=torch.int64, device=rows.device)
        parent[kmap.in_idx] = kmap.out_idx  # each fine voxel feeds exactly one coarse voxel
        return torch.unique(parent.index_select(0, rows))

    # ----- maps -----------------------------------------------------------------------
    def submanifold_map(self, key: CoordKey, kernel_size: int, dilation: int = 1,
                        out_key: Optional[CoordKey] = None) -> KernelMap:
        """Map of a submanifold conv (outputs = inputs) with an odd ``kernel_size``; with ``out_key``
        (a subset of the same full coordinates, :meth:`restrict`), the outputs are only those voxels
        (``key`` must then hold their neighbourhood)."""
        if kernel_size % 2 != 1:
            raise ConfigError(f"submanifold convolutions need an odd kernel size, got {kernel_size}")
        out_key = key if out_key is None else out_key
        cache_key = ("subm", key, out_key, kernel_size, 1, dilation)
        kmap = self.maps.get(cache_key)
        if kmap is None:
            full_in, _, in_rank = self.full_of(key)
            full_out, out_rows, out_rank = self.full_of(out_key)
            if full_in != full_out:
                raise ConfigError(f"a submanifold conv stays on its coordinates: {key} and {out_key} differ")
            if key == out_key:  # a submanifold conv on these coordinates (a subset's own neighbours only)
                kmap = _build_submanifold(self.keys[key], self.layout, kernel_size, dilation)
            else:
                if out_rows is None:
                    raise ConfigError(f"a conv from the subset {key} back onto all of {out_key} is not supported")
                kmap = self.submanifold_map(full_in, kernel_size, dilation).onto(out_rows, out_rank, in_rank)
            self.maps[cache_key] = kmap
        return kmap

    def downsample_map(self, key: CoordKey, kernel_size: int, stride: int, padding: int) -> Tuple[KernelMap, CoordKey]:
        """Map of a strided conv from ``key``; builds and stores the output coordinates."""
        tag = key[1] if (kernel_size, stride, padding) == (2, 2, 0) else f"{key[1]}k{kernel_size}s{stride}p{padding}"
        out_key = (key[0] * stride, tag)
        cache_key = ("down", key, out_key, kernel_size, stride, padding)
        kmap = self.maps.get(cache_key)
        if kmap is None:
            if (kernel_size, stride, padding) == (2, 2, 0):
                out_keys, kmap = _build_stride2(self.keys[key], self.layout)
            else:
                out_keys, kmap = _build_strided(self.keys[key], self.layout, kernel_size, stride, padding)
            prev = self.keys.get(out_key)
            if prev is not None and not torch.equal(prev, out_keys):
                raise ConfigError(f"coordinate key {out_key} already holds different coordinates")
            self.keys[out_key] = out_keys
            self.maps[cache_key] = kmap
            self.down[out_key] = (key, kernel_size, stride, padding)
        return kmap, out_key

    def upsample_map(self, key: CoordKey, target: Optional[CoordKey], kernel_size: int, stride: int) -> Tuple[KernelMap, CoordKey]:
        """Map of a transposed conv from coarse ``key`` back onto fine ``target`` coordinates."""
        coarse_full, _, coarse_rank = self.full_of(key)
        origin = self.down.get(coarse_full)
        if target is None:
            if origin is None:
                raise ConfigError(f"no strided convolution produced coordinates {key}: nothing to transpose back to")
            target = origin[0]
        fine_full, fine_rows, fine_rank = self.full_of(target)
        for (kind, fine, coarse, k, s, p), kmap in self.maps.items():
            if kind == "down" and fine == fine_full and coarse == coarse_full and k == kernel_size and s == stride:
                if fine_rows is None and coarse_rank is None:
                    return kmap.transposed(), target
                if fine_rows is None:
                    raise ConfigError(f"a transposed conv from the subset {key} back onto all of {target} is not supported")
                cache_key = ("up", key, target, kernel_size, stride, 0)
                restricted = self.maps.get(cache_key)
                if restricted is None:
                    restricted = kmap.transposed().onto(fine_rows, fine_rank, coarse_rank)
                    self.maps[cache_key] = restricted
                return restricted, target
        raise ConfigError(
            f"no cached kernel-{kernel_size} stride-{stride} map from {target} to {key}; "
            "a transposed convolution must follow the matching strided one"
        )


def _check_margin(keys: Tensor, layout: KeyLayout, reach: int) -> None:
    if keys.numel() == 0:
        return
    c = layout.unpack(keys)[:, 1:]
    lo, hi = int(c.min()), int(c.max())
    if lo - reach < 0 or hi + reach > layout.axis_mask:
        raise ConfigError(
            f"voxel coordinates {lo}..{hi} leave no margin of {reach} inside {layout.axis_bits}-bit axes; "
            "build the sparse tensor with a larger margin"
        )


def submanifold_map_reference(keys: Tensor, layout: KeyLayout, kernel_size: int, dilation: int) -> KernelMap:
    """The plain submanifold map: one search per offset (the tests hold :func:`_build_submanifold` to it)."""
    n = keys.numel()
    offsets = kernel_offsets(kernel_size, dilation)
    centre = len(offsets) // 2
    _check_margin(keys, layout, (kernel_size // 2) * dilation)
    found: Dict[int, Tuple[Tensor, Tensor]] = {}
    for k, (dx, dy, dz) in enumerate(offsets[:centre]):
        if n == 0:
            break
        q = keys + layout.delta(dx, dy, dz)
        pos = torch.searchsorted(keys, q).clamp_(max=n - 1)
        out = (keys[pos] == q).nonzero().squeeze(1)
        found[k] = (pos[out], out)
        found[len(offsets) - 1 - k] = (out, pos[out])  # i sees j at d  <=>  j sees i at -d
    return _pairs_to_map(found, len(offsets), n, centre, keys.device)


def _build_submanifold(keys: Tensor, layout: KeyLayout, kernel_size: int, dilation: int) -> KernelMap:
    """Pairs ``(j, i)`` with ``keys[j] == keys[i] + delta_k`` for every non-centre offset ``k``: the map
    of :func:`submanifold_map_reference`, with one search per ``(dx, dy)`` column instead of one per
    offset. Keys are sorted and ``dz`` is their lowest field, so the keys ``base + dz`` of one column
    (``dz = -r .. r`` in steps of ``dilation``) lie at or after the position of the lowest one:
    each is found by testing the position after the previous hit (with ``dilation`` 1; larger steps
    search each offset)."""
    n = keys.numel()
    offsets = kernel_offsets(kernel_size, dilation)
    centre = len(offsets) // 2
    if dilation != 1:
        return submanifold_map_reference(keys, layout, kernel_size, dilation)
    _check_margin(keys, layout, kernel_size // 2)
    found: Dict[int, Tuple[Tensor, Tensor]] = {}
    side = kernel_size  # offsets per (dx, dy) column, dz fastest
    padded = torch.cat([keys, keys.new_full((side,), -1)])  # reads past the end find no key
    for first in range(0, centre, side):
        if n == 0:
            break
        dx, dy, dz0 = offsets[first]
        base = keys + layout.delta(dx, dy, dz0)
        pos = torch.searchsorted(keys, base)
        for j in range(side):  # the centre column (0, 0) stops at the centre: its dz > 0 are the mirror
            k = first + j
            if k >= centre:
                break
            hit = padded.index_select(0, pos) == base + j
            out = hit.nonzero().squeeze(1)
            src = pos[out]
            found[k] = (src, out)
            found[len(offsets) - 1 - k] = (out, src)
            pos = pos + hit  # the next key of the column is at or after the position after a hit
    return _pairs_to_map(found, len(offsets), n, centre, keys.device)


def _pairs_to_map(found: Dict[int, Tuple[Tensor, Tensor]], volume: int, n: int, centre: int, device) -> KernelMap:
    """A submanifold :class:`KernelMap` from ``(in, out)`` pairs per offset (missing offsets: none)."""
    ins: List[Tensor] = []
    outs: List[Tensor] = []
    ptr = [0]
    for k in range(volume):
        if k in found:
            ins.append(found[k][0])
            outs.append(found[k][1])
            ptr.append(ptr[-1] + found[k][0].numel())
        else:
            ptr.append(ptr[-1])
    empty = torch.zeros(0, dtype=torch.int64, device=device)
    return KernelMap(
        in_idx=torch.cat(ins) if ins else empty, out_idx=torch.cat(outs) if outs else empty,
        ptr=tuple(ptr), num_in=n, num_out=n, identity=centre,
    )


def _csr(in_idx: Tensor, out_idx: Tensor, k_idx: Tensor, volume: int, num_in: int, num_out: int) -> KernelMap:
    order = torch.argsort(k_idx, stable=True)
    counts = torch.bincount(k_idx, minlength=volume).tolist()
    ptr = [0]
    for c in counts:
        ptr.append(ptr[-1] + int(c))
    return KernelMap(in_idx[order].contiguous(), out_idx[order].contiguous(), tuple(ptr), num_in, num_out)


def _build_stride2(keys: Tensor, layout: KeyLayout) -> Tuple[Tensor, KernelMap]:
    """Kernel 2 / stride 2: each input feeds exactly the output ``c >> 1`` at offset ``c & 1``."""
    c = layout.unpack(keys)
    parent = torch.cat([c[:, :1], c[:, 1:] >> 1], dim=1)
    out_keys, parent_idx = torch.unique(layout.pack(parent), sorted=True, return_inverse=True)
    bits = c[:, 1:] & 1
    k_idx = (bits[:, 0] << 2) | (bits[:, 1] << 1) | bits[:, 2]
    rows = torch.arange(keys.numel(), device=keys.device)
    return out_keys, _csr(rows, parent_idx, k_idx, 8, keys.numel(), out_keys.numel())


def _build_strided(keys: Tensor, layout: KeyLayout, kernel_size: int, stride: int, padding: int) -> Tuple[Tensor, KernelMap]:
    """General strided conv (spconv ``SparseConv3d`` semantics).

    Output ``X`` is active when its window ``stride * X - padding + [0, kernel)`` holds an
    input; ``out[X] = sum_k W[k] in[stride * X - padding + k]``.
    """
    c = layout.unpack(keys)
    offsets = torch.tensor(list(itertools.product(range(kernel_size), repeat=3)), dtype=torch.int64, device=keys.device)
    num = keys.numel()
    rel = c[:, None, 1:] + padding - offsets[None]  # (N, K, 3) = stride * X
    ok = (rel % stride == 0).all(dim=2) & (rel >= 0).all(dim=2)
    rows, k_idx = ok.nonzero(as_tuple=True)
    out_c = torch.cat([c[rows, :1], torch.div(rel[rows, k_idx], stride, rounding_mode="floor")], dim=1)
    if out_c.numel() and int(out_c[:, 1:].max()) > layout.axis_mask:
        raise ConfigError("strided convolution output leaves the key range")
    out_keys, out_idx = torch.unique(layout.pack(out_c), sorted=True, return_inverse=True)
    return out_keys, _csr(rows, out_idx, k_idx, kernel_size ** 3, num, out_keys.numel())


# ---------------------------------------------------------------------------------------
# Compute: gather - GEMM - scatter with a hand-written backward
# ---------------------------------------------------------------------------------------
CHUNK_ROWS = 16384
"""Pairs per gather/GEMM/scatter step: keeps temporaries cache- and allocator-friendly (one step
over all the pairs of a layer faults in temporaries of tens of MB and misses the caches; the
figures are in docs/performance.md, "Backbones")."""


DENSE_MAX_WIDTH = 160
"""Use the dense neighbour table when ``K * C_in`` is at most this (e.g. the 5x5x5 stem on
1-2 input channels): one gather of ``(N, K * C_in)`` and one GEMM beat 124 tiny per-offset steps."""


def _neighbour_table(in_idx: Tensor, out_idx: Tensor, ptr: Sequence[int], num_in: int, num_out: int,
                     identity: int, identity_rows: Optional[Tensor] = None) -> Tensor:
    """``(N_out, K)`` int64 input row per (output, offset); ``num_in`` (a zero pad row) where missing."""
    volume = len(ptr) - 1
    table = torch.full((num_out, volume), num_in, dtype=torch.int64, device=in_idx.device)
    if ptr[-1]:
        k_idx = torch.repeat_interleave(torch.arange(volume, device=in_idx.device),
                                        torch.tensor([ptr[k + 1] - ptr[k] for k in range(volume)], device=in_idx.device))
        # one flat copy (each (output, offset) cell is written once): ~2x the 2-D indexed assignment
        table.view(-1).index_copy_(0, out_idx * volume + k_idx, in_idx)
    if identity >= 0:
        table[:, identity] = torch.arange(num_out, device=in_idx.device) if identity_rows is None else identity_rows
    return table


def _dense_forward(feats: Tensor, weight: Tensor, table: Tensor) -> Tensor:
    padded = torch.cat([feats, feats.new_zeros((1, feats.shape[1]))])
    k, c_in, c_out = weight.shape
    return padded[table].reshape(table.shape[0], k * c_in).mm(weight.reshape(k * c_in, c_out))


def _dense_backward(feats: Tensor, weight: Tensor, table: Tensor, grad_out: Tensor, need_x: bool,
                    need_w: bool) -> Tuple[Optional[Tensor], Optional[Tensor]]:
    k, c_in, c_out = weight.shape
    grad_feats = grad_weight = None
    if need_x:
        rows = grad_out.mm(weight.reshape(k * c_in, c_out).t()).reshape(-1, c_in)
        grad_pad = feats.new_zeros((feats.shape[0] + 1, c_in)).index_add_(0, table.reshape(-1), rows)
        grad_feats = grad_pad[:-1]
    if need_w:
        padded = torch.cat([feats, feats.new_zeros((1, c_in))])
        grad_weight = padded[table].reshape(table.shape[0], k * c_in).t().mm(grad_out).reshape(k, c_in, c_out)
    return grad_feats, grad_weight


class _SparseConvFn(torch.autograd.Function):
    """``out[o] = sum_{(i, o, k)} feats[i] @ weight[k]`` over the pairs of a :class:`KernelMap`."""

    @staticmethod
    def forward(ctx, feats: Tensor, weight: Tensor, in_idx: Tensor, out_idx: Tensor, ptr: Tuple[int, ...],
                num_out: int, identity: int, identity_rows: Optional[Tensor]) -> Tensor:  # type: ignore[override]
        ctx.ptr, ctx.identity = ptr, identity
        ctx.dense = weight.shape[0] * weight.shape[1] <= DENSE_MAX_WIDTH and weight.shape[0] > 1
        if ctx.dense:
            table = _neighbour_table(in_idx, out_idx, ptr, feats.shape[0], num_out, identity, identity_rows)
            ctx.save_for_backward(feats, weight, table)
            return _dense_forward(feats, weight, table)
        ctx.save_for_backward(feats, weight, in_idx, out_idx, identity_rows)
        return _conv_forward(feats, weight, in_idx, out_idx, ptr, num_out, identity, identity_rows)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_out: Tensor):  # type: ignore[override]
        ptr, identity = ctx.ptr, ctx.identity
        grad_out = grad_out.contiguous()
        if ctx.dense:
            feats, weight, table = ctx.saved_tensors
            return _dense_backward(feats, weight, table, grad_out, ctx.needs_input_grad[0], ctx.needs_input_grad[1]) + (
                None, None, None, None, None, None)
        feats, weight, in_idx, out_idx, identity_rows = ctx.saved_tensors
        grad_feats = grad_weight = None
        if ctx.needs_input_grad[0]:
            # the transposed map with transposed weights: the same dataflow, in/out swapped
            if identity_rows is None:
                grad_feats = _conv_forward(grad_out, weight.transpose(1, 2), out_idx, in_idx, ptr, feats.shape[0], identity)
            else:  # a restricted map: its centre is a gather, so its transpose is a scatter
                grad_feats = _conv_forward(grad_out, weight.transpose(1, 2), out_idx, in_idx, ptr, feats.shape[0], -1)
                grad_feats.index_add_(0, identity_rows, grad_out.mm(weight[identity].t()))
        if ctx.needs_input_grad[1]:
            grad_weight = torch.zeros_like(weight)
            if identity >= 0:
                centre = feats if identity_rows is None else feats.index_select(0, identity_rows)
                torch.mm(centre.t(), grad_out, out=grad_weight[identity])
            for k in range(len(ptr) - 1):
                for s in range(ptr[k], ptr[k + 1], CHUNK_ROWS):
                    e = min(s + CHUNK_ROWS, ptr[k + 1])
                    g_in = feats.index_select(0, in_idx[s:e])
                    g_out = grad_out.index_select(0, out_idx[s:e])
                    grad_weight[k].addmm_(g_in.t(), g_out)
        return grad_feats, grad_weight, None, None, None, None, None, None


def _conv_forward(feats: Tensor, weight: Tensor, in_idx: Tensor, out_idx: Tensor, ptr: Sequence[int],
                  num_out: int, identity: int, identity_rows: Optional[Tensor] = None) -> Tensor:
    """``(num_out, C_out)`` result of the pairs ``ptr``-segmented by offset; see :class:`_SparseConvFn`.

    Per offset and per chunk of at most :data:`CHUNK_ROWS` pairs: gather the input
    rows, one GEMM with ``weight[k]`` ``(C_in, C_out)``, ``index_add_`` into the output.
    """
    c_out = weight.shape[2]
    if identity >= 0:  # the centre offset: no scatter (no gather either on the full coordinates)
        out = (feats if identity_rows is None else feats.index_select(0, identity_rows)).mm(weight[identity])
    else:
        out = feats.new_zeros((num_out, c_out))
    for k in range(len(ptr) - 1):
        for s in range(ptr[k], ptr[k + 1], CHUNK_ROWS):
            e = min(s + CHUNK_ROWS, ptr[k + 1])
            out.index_add_(0, out_idx[s:e], feats.index_select(0, in_idx[s:e]).mm(weight[k]))
    return out


def sparse_conv(feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
    """Apply ``weight`` ``(K, C_in, C_out)`` to ``feats`` ``(N_in, C_in)`` along ``kmap``.

    Returns ``(N_out, C_out)`` with the dtype of ``feats``; differentiable in both.
    """
    if weight.shape[0] != kmap.kernel_volume:
        raise ConfigError(f"weight has {weight.shape[0]} kernel offsets but the map has {kmap.kernel_volume}")
    if feats.shape[0] != kmap.num_in:
        raise ConfigError(f"features have {feats.shape[0]} rows but the map expects {kmap.num_in}")
    return _SparseConvFn.apply(feats.contiguous(), weight, kmap.in_idx, kmap.out_idx, kmap.ptr, kmap.num_out, kmap.identity,
                               kmap.identity_rows)


# ---------------------------------------------------------------------------------------
# Sparse tensor and layers
# ---------------------------------------------------------------------------------------
@dataclass
class SparseTensor:
    """Features on active voxels.

    Attributes:
        feats: ``(N, C)`` float features, row ``i`` at voxel ``context.keys[coord_key][i]``.
        coord_key: ``(tensor stride, tag)`` naming the coordinate set in ``context``.
        context: coordinates and cached kernel maps shared across scales.
    """

    feats: Tensor
    coord_key: CoordKey
    context: SparseContext

    @staticmethod
    def from_coords(coords: Tensor, feats: Tensor, num_sets: Optional[int] = None, margin: int = 0) -> "SparseTensor":
        """Sparse tensor from unique ``(N, 4)`` int64 ``(b, x, y, z)`` voxel coordinates.

        ``margin`` is added to ``x, y, z`` (which must be >= 0) so that kernel queries
        of every layer stay inside the key fields; use at least
        ``kernel_radius * 2**levels``. Rows are reordered to sorted key order: use
        :attr:`keys` / :meth:`coords` for the order of the result.
        """
        if coords.ndim != 2 or coords.shape[1] != 4:
            raise ConfigError(f"coords must be (N, 4) (b, x, y, z); got {tuple(coords.shape)}")
        coords = coords.to(torch.int64)
        if coords.numel() and int(coords.min()) < 0:
            raise ConfigError("voxel coordinates must be non-negative (shift them before building the tensor)")
        shifted = coords.clone()
        shifted[:, 1:] += margin
        max_c = int(shifted[:, 1:].max()) + margin if coords.numel() else 1
        b = int(num_sets if num_sets is not None else (int(coords[:, 0].max()) + 1 if coords.numel() else 1))
        layout = KeyLayout.fit(max_c, b)
        keys = layout.pack(shifted)
        sorted_keys, order = torch.sort(keys)
        if sorted_keys.numel() > 1 and bool((sorted_keys[1:] == sorted_keys[:-1]).any()):
            raise ConfigError("voxel coordinates must be unique")
        ctx = SparseContext(layout)
        ctx.keys[(1, "")] = sorted_keys
        return SparseTensor(feats[order], (1, ""), ctx)

    @property
    def keys(self) -> Tensor:
        return self.context.keys[self.coord_key]

    def coords(self) -> Tensor:
        """``(N, 4)`` int64 ``(b, x, y, z)`` at this tensor's stride (margin included)."""
        return self.context.layout.unpack(self.keys)

    def replace(self, feats: Tensor) -> "SparseTensor":
        return SparseTensor(feats, self.coord_key, self.context)

    def restrict(self, key: CoordKey) -> "SparseTensor":
        """The rows of this tensor at the coordinates ``key``, a subset of this tensor's coordinates
        (or of the full coordinates this tensor is a subset of, when it holds all of ``key``)."""
        if key == self.coord_key:
            return self
        full, rows, _ = self.context.full_of(key)
        mine, _, rank = self.context.full_of(self.coord_key)
        if full != mine or rows is None:
            raise ConfigError(f"cannot restrict a tensor on {self.coord_key} to {key}")
        at = rows if rank is None else rank.index_select(0, rows)
        if at.numel() and int(at.min()) < 0:
            raise ConfigError(f"the tensor on {self.coord_key} lacks some voxels of {key}")
        return SparseTensor(self.feats.index_select(0, at), key, self.context)

    def __len__(self) -> int:
        return self.feats.shape[0]


def _init_weight(weight: Tensor, fan_in: int) -> None:
    """Kaiming-uniform for ReLU networks: ``U(-b, b)`` with ``b = sqrt(6 / fan_in)``."""
    bound = math.sqrt(6.0 / max(fan_in, 1))
    nn.init.uniform_(weight, -bound, bound)


class _SparseConvBase(nn.Module):
    """Weight ``(K, C_in, C_out)``, optional bias, and the gather-GEMM-scatter with a kernel map."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int, bias: bool,
                 fan_in: int) -> None:
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        self.kernel_size, self.stride = kernel_size, stride
        self.weight = nn.Parameter(torch.empty(kernel_size ** 3, in_channels, out_channels))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        _init_weight(self.weight, fan_in)

    def _convolve(self, x: SparseTensor, kmap, key: Tensor) -> SparseTensor:
        out = sparse_conv(x.feats, self.weight, kmap)
        if self.bias is not None:
            out = out + self.bias
        return SparseTensor(out, key, x.context)

    def extra_repr(self) -> str:
        return f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, stride={self.stride}"


class SparseConv3d(_SparseConvBase):
    """Sparse 3D convolution.

    ``stride == 1`` with an odd kernel is submanifold (outputs on the input voxels);
    ``stride > 1`` makes coarser coordinates (kernel 2 / stride 2 is the fast path
    used by MinkUNet; other sizes follow spconv's ``SparseConv3d`` semantics with
    ``padding``, default ``(kernel_size - 1) // 2``).

    Weight: ``(K, C_in, C_out)``; bias ``(C_out,)`` or None.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1,
                 dilation: int = 1, padding: Optional[int] = None, bias: bool = False) -> None:
        if stride == 1 and kernel_size % 2 == 0:
            raise ConfigError(f"a stride-1 sparse conv needs an odd kernel size, got {kernel_size}")
        if stride > 1 and dilation != 1:
            raise ConfigError("dilation is only supported for submanifold (stride 1) convolutions")
        super().__init__(in_channels, out_channels, kernel_size, stride, bias, in_channels * kernel_size ** 3)
        self.dilation = dilation
        self.padding = (0 if kernel_size == stride else (kernel_size - 1) // 2) if padding is None else padding

    def forward(self, x: SparseTensor, out_key: Optional[CoordKey] = None) -> SparseTensor:
        """``out_key``: for a submanifold conv, a subset of ``x``'s coordinates to compute only
        (:meth:`SparseContext.restrict`; ``x`` must hold their neighbourhood)."""
        if self.stride == 1:
            key = x.coord_key if out_key is None else out_key
            kmap = x.context.submanifold_map(x.coord_key, self.kernel_size, self.dilation, out_key=key)
        elif out_key is not None:
            raise ConfigError("restricted outputs are for submanifold convolutions only")
        else:
            kmap, key = x.context.downsample_map(x.coord_key, self.kernel_size, self.stride, self.padding)
        return self._convolve(x, kmap, key)


class SparseConvTranspose3d(_SparseConvBase):
    """Transposed strided conv: back onto the fine coordinates the strided conv came from.

    Weight ``(K, C_in, C_out)``: ``out[i] = sum over pairs (i -> o, k) of the strided map of in[o] @ W[k]``
    (what ``conv_transpose3d`` computes on a dense grid). ``target``: the fine tensor to land on
    (default: the coordinates the strided conv was applied to).
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 2, stride: int = 2, bias: bool = False) -> None:
        super().__init__(in_channels, out_channels, kernel_size, stride, bias,
                         in_channels * max(kernel_size // stride, 1) ** 3)

    def forward(self, x: SparseTensor, target: Optional[SparseTensor | CoordKey] = None) -> SparseTensor:
        """``target``: the fine tensor or coordinate key to land on (a subset of the fine coordinates:
        only those voxels are computed)."""
        target_key = target.coord_key if isinstance(target, SparseTensor) else target
        kmap, key = x.context.upsample_map(x.coord_key, target_key, self.kernel_size, self.stride)
        return self._convolve(x, kmap, key)


class SparseBatchNorm(nn.BatchNorm1d):
    """BatchNorm1d over the voxel rows ``(N, C)``.

    In training mode a tensor with a single voxel cannot give batch statistics;
    it is normalised with the running statistics instead (defined output).
    """

    def forward(self, x: SparseTensor) -> SparseTensor:  # type: ignore[override]
        f = x.feats
        if self.training and f.shape[0] <= 1:
            out = F.batch_norm(f, self.running_mean, self.running_var, self.weight, self.bias, False, 0.0, self.eps)
        else:
            out = super().forward(f)
        return x.replace(out)


class SparseReLU(nn.Module):
    """ReLU on the features."""

    def forward(self, x: SparseTensor) -> SparseTensor:
        return x.replace(F.relu(x.feats))


def sparse_cat(a: SparseTensor, b: SparseTensor) -> SparseTensor:
    """Channel concatenation of two tensors on the same coordinates."""
    if a.coord_key != b.coord_key or a.context is not b.context:
        raise ConfigError(f"cannot concatenate sparse tensors on coordinates {a.coord_key} and {b.coord_key}")
    return a.replace(torch.cat([a.feats, b.feats], dim=1))
