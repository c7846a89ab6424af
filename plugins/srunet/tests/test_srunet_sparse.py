"""The torch-only sparse convolution against dense ``conv3d`` on the same voxels (float64)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from labelprop.errors import ConfigError
from labelprop_srunet import sparse as sp
from labelprop_srunet.sparse import SparseConv3d, SparseConvTranspose3d, SparseTensor

MARGIN = 12  # divisible by every tested stride
GRID = 10


def random_tensor(seed: int, channels: int, num_sets: int = 2, grid: int = GRID, count: int = 260) -> SparseTensor:
    """Random unique voxels in ``num_sets`` sets, float64 features that require grad."""
    g = torch.Generator().manual_seed(seed)
    c = torch.randint(0, grid, (count, 3), generator=g)
    b = torch.randint(0, num_sets, (count, 1), generator=g)
    coords = torch.unique(torch.cat([b, c], 1), dim=0)
    feats = torch.randn(len(coords), channels, generator=g, dtype=torch.float64)
    st = SparseTensor.from_coords(coords, feats, num_sets=num_sets, margin=MARGIN)
    return st.replace(st.feats.detach().requires_grad_(True))


def to_dense(st: SparseTensor, feats: torch.Tensor, size: int, shift: int, num_sets: int = 2) -> torch.Tensor:
    """``(B, C, size, size, size)`` grid holding ``feats`` at ``st``'s voxels (coordinates minus ``shift``)."""
    return _scatter_dense(feats.new_zeros((num_sets, feats.shape[1], size, size, size)), _shifted(st, shift), feats)


def _scatter_dense(dense: torch.Tensor, c: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
    dense = dense.permute(0, 2, 3, 4, 1).clone()
    dense[c[:, 0], c[:, 1], c[:, 2], c[:, 3]] = feats
    return dense.permute(0, 4, 1, 2, 3)


def read_dense(dense: torch.Tensor, st: SparseTensor, shift: int) -> torch.Tensor:
    c = st.coords()
    c[:, 1:] -= shift
    return dense.permute(0, 2, 3, 4, 1)[c[:, 0], c[:, 1], c[:, 2], c[:, 3]]


def dense_weight(w: torch.Tensor, k: int) -> torch.Tensor:
    """``(K, C_in, C_out)`` -> conv3d ``(C_out, C_in, k, k, k)``."""
    return w.reshape(k, k, k, w.shape[1], w.shape[2]).permute(4, 3, 0, 1, 2)


@pytest.mark.parametrize("kernel,stride,cin,cout", [
    (3, 1, 2, 3),    # submanifold, dense-table path (K * C_in <= 160)
    (3, 1, 7, 5),    # submanifold, per-offset CSR path
    (5, 1, 2, 4),    # stem-like 5x5x5, CSR path
    (1, 1, 4, 3),    # 1x1 (identity map only)
    (2, 2, 3, 4),    # the MinkUNet down-sampling (no search), dense path
    (2, 2, 24, 4),   # ... CSR path
    (3, 2, 3, 2),    # general strided conv (spconv SparseConv3d semantics)
    (3, 3, 2, 2),
])
def test_conv_matches_dense_conv3d(kernel: int, stride: int, cin: int, cout: int) -> None:
    torch.manual_seed(kernel * 10 + stride + cin)
    x = random_tensor(seed=kernel + stride, channels=cin)
    conv = SparseConv3d(cin, cout, kernel, stride).double()
    y = conv(x)
    size = GRID + 2 * kernel  # room for every active output of the strided case
    dense_in = to_dense(x, x.feats, size, MARGIN)
    w = conv.weight
    ref = F.conv3d(dense_in, dense_weight(w, kernel), stride=stride, padding=conv.padding)
    ref_rows = read_dense(ref, y, MARGIN // stride)
    torch.testing.assert_close(y.feats, ref_rows, rtol=1e-10, atol=1e-10)
    if stride == 1:  # submanifold: the same voxels in the same order
        assert torch.equal(y.keys, x.keys)
    else:  # no active output is missing: the dense result vanishes elsewhere
        assert torch.isclose(ref.abs().sum(), ref_rows.abs().sum())
    # gradients w.r.t. features and weights, for a random upstream gradient
    g = torch.randn_like(y.feats)
    gx, gw = torch.autograd.grad(y.feats, (x.feats, w), g)
    gd = _scatter_dense(torch.zeros_like(ref), _shifted(y, MARGIN // stride), g)
    rx, rw = _dense_grads(x, w, kernel, stride, conv.padding, size, gd)
    torch.testing.assert_close(gx, rx, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(gw, rw, rtol=1e-10, atol=1e-10)


def _shifted(st: SparseTensor, shift: int) -> torch.Tensor:
    c = st.coords()
    c[:, 1:] -= shift
    return c


def _dense_grads(x: SparseTensor, w: torch.Tensor, kernel: int, stride: int, padding: int, size: int,
                 grad_dense: torch.Tensor):
    feats = x.feats.detach().clone().requires_grad_(True)
    weight = w.detach().clone().requires_grad_(True)
    dense_in = to_dense(x, feats, size, MARGIN)
    ref = F.conv3d(dense_in, dense_weight(weight, kernel), stride=stride, padding=padding)
    return torch.autograd.grad(ref, (feats, weight), grad_dense)


def test_gradcheck_small() -> None:
    x = random_tensor(seed=3, channels=2, grid=5, count=40)
    conv = SparseConv3d(2, 2, 3).double()
    kmap = x.context.submanifold_map(x.coord_key, 3)
    assert torch.autograd.gradcheck(lambda f, w: sp.sparse_conv(f, w, kmap), (x.feats, conv.weight))


def test_dilated_submanifold() -> None:
    x = random_tensor(seed=5, channels=2)
    conv = SparseConv3d(2, 3, 3, dilation=2).double()
    y = conv(x)
    dense = to_dense(x, x.feats, GRID + 4, MARGIN)
    ref = F.conv3d(dense, dense_weight(conv.weight, 3), padding=2, dilation=2)
    torch.testing.assert_close(y.feats, read_dense(ref, y, MARGIN), rtol=1e-10, atol=1e-10)


def test_transposed_inverts_strided_coordinates() -> None:
    x = random_tensor(seed=7, channels=3)
    down = SparseConv3d(3, 4, 2, 2).double()
    up = SparseConvTranspose3d(4, 5, 2, 2).double()
    mid = down(x)
    assert len(mid) < len(x)
    y = up(mid, x)
    assert y.coord_key == x.coord_key and torch.equal(y.keys, x.keys)
    # values: conv_transpose3d of the coarse grid, read at the fine voxels
    size = GRID + 4
    dense_mid = to_dense(mid, mid.feats, size // 2, MARGIN // 2)
    ref = F.conv_transpose3d(dense_mid, dense_weight(up.weight, 2).transpose(0, 1), stride=2)
    torch.testing.assert_close(y.feats, read_dense(ref, y, MARGIN), rtol=1e-10, atol=1e-10)
    # without a target it goes back to the coordinates the strided conv came from
    assert torch.equal(up(mid).keys, x.keys)
    # the stride-4 pyramid goes back level by level
    deeper = SparseConv3d(4, 4, 2, 2).double()(mid)
    back = SparseConvTranspose3d(4, 4, 2, 2).double()(deeper)
    assert torch.equal(back.keys, mid.keys)


def test_key_packing_roundtrip_and_errors() -> None:
    layout = sp.KeyLayout.fit(1000, 5)
    c = torch.tensor([[0, 1, 2, 3], [4, 1000, 0, 999]])
    assert torch.equal(layout.unpack(layout.pack(c)), c)
    with pytest.raises(ConfigError, match="too large"):
        sp.KeyLayout(axis_bits=21, batch_bits=1)
    with pytest.raises(ConfigError, match="margin"):
        st = SparseTensor.from_coords(torch.tensor([[0, 0, 0, 0], [0, 1, 1, 1]]), torch.zeros(2, 1), margin=0)
        SparseConv3d(1, 1, 3)(st)
    with pytest.raises(ConfigError, match="unique"):
        SparseTensor.from_coords(torch.tensor([[0, 1, 1, 1], [0, 1, 1, 1]]), torch.zeros(2, 1), margin=4)
    with pytest.raises(ConfigError, match="transposed"):
        SparseConvTranspose3d(1, 1)(SparseTensor.from_coords(torch.tensor([[0, 1, 1, 1]]), torch.zeros(1, 1), margin=4),
                                    SparseTensor.from_coords(torch.tensor([[0, 1, 1, 1]]), torch.zeros(1, 1), margin=4))


def test_kernel_maps_are_cached_per_scale() -> None:
    x = random_tensor(seed=11, channels=1)
    a = x.context.submanifold_map(x.coord_key, 3)
    assert x.context.submanifold_map(x.coord_key, 3) is a
    assert x.context.submanifold_map(x.coord_key, 5) is not a
    assert a.num_pairs >= len(x)  # at least the centre


@pytest.mark.parametrize("kernel,dilation,seed", [(3, 1, 0), (5, 1, 1), (3, 2, 2), (1, 1, 3), (3, 1, 4)])
def test_submanifold_map_equals_the_per_offset_search(kernel: int, dilation: int, seed: int) -> None:
    """One search per (dx, dy) column gives the plain per-offset map, pair for pair and in order."""
    x = random_tensor(seed=seed, channels=1, count=900 if seed != 4 else 0)
    if seed == 4:  # no voxel at all
        assert len(x) == 0
    fast = sp._build_submanifold(x.keys, x.context.layout, kernel, dilation)
    plain = sp.submanifold_map_reference(x.keys, x.context.layout, kernel, dilation)
    assert fast.ptr == plain.ptr and fast.identity == plain.identity
    assert torch.equal(fast.in_idx, plain.in_idx) and torch.equal(fast.out_idx, plain.out_idx)
    if len(x) and kernel > 1:
        assert fast.ptr[-1] > len(x)  # the clouds are dense enough for many neighbours
