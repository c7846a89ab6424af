"""Restricted outputs: convolutions and the MinkUNet decoder computed only where some voxels'
scores need them, against the full computation (float64: only summation order may differ)."""

from __future__ import annotations

import pytest
import torch

from labelprop.errors import ConfigError
from labelprop_srunet.network import MinkUNet
from labelprop_srunet.sparse import SparseConv3d, SparseConvTranspose3d, SparseTensor

TOL = dict(rtol=1e-10, atol=1e-10)  # float64: the same terms, at most reassociated


def voxels(seed: int, channels: int, count: int = 400, grid: int = 12, margin: int = 32) -> SparseTensor:
    g = torch.Generator().manual_seed(seed)
    c = torch.randint(0, grid, (count, 3), generator=g)
    coords = torch.unique(torch.cat([torch.zeros(count, 1, dtype=torch.int64), c], 1), dim=0)
    feats = torch.randn(len(coords), channels, generator=g, dtype=torch.float64)
    return SparseTensor.from_coords(coords, feats, num_sets=1, margin=margin)


def some_rows(n: int, share: float, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.sort(torch.randperm(n, generator=g)[: max(1, int(share * n))]).values


@pytest.mark.parametrize("cin,cout", [(2, 3), (7, 5)])  # the dense-table and the per-offset paths
def test_restricted_submanifold_conv_equals_the_full_one_and_its_gradients(cin, cout):
    torch.manual_seed(cin)
    x = voxels(cin, cin)
    x = x.replace(x.feats.detach().requires_grad_(True))
    conv = SparseConv3d(cin, cout, 3).double()
    ctx = x.context
    out_rows = some_rows(len(x), 0.3, seed=1)
    mid_rows = ctx.neighbourhood((1, ""), out_rows)
    assert len(out_rows) < len(mid_rows) < len(x)
    out_key = ctx.restrict((1, ""), out_rows, "out")
    mid_key = ctx.restrict((1, ""), mid_rows, "mid")
    full = conv(x).feats
    # from all voxels onto a subset, and from a subset (the neighbourhood) onto a subset of it
    direct = conv(x, out_key).feats
    via_mid = conv(x.restrict(mid_key), out_key).feats
    torch.testing.assert_close(direct, full[out_rows], **TOL)
    torch.testing.assert_close(via_mid, full[out_rows], **TOL)
    g = torch.randn_like(direct)
    gx, gw = torch.autograd.grad(via_mid, (x.feats, conv.weight), g)
    up = torch.zeros_like(full)
    up[out_rows] = g
    rx, rw = torch.autograd.grad(full, (x.feats, conv.weight), up)
    torch.testing.assert_close(gx, rx, **TOL)
    torch.testing.assert_close(gw, rw, **TOL)


def test_restricted_transposed_conv_lands_on_the_subset_only():
    x = voxels(3, 4)
    down = SparseConv3d(4, 6, 2, 2).double()
    up = SparseConvTranspose3d(6, 5, 2, 2).double()
    coarse = down(x)
    full = up(coarse).feats
    ctx = x.context
    rows = some_rows(len(x), 0.4, seed=2)
    fine_key = ctx.restrict((1, ""), rows, "fine")
    torch.testing.assert_close(up(coarse, fine_key).feats, full[rows], **TOL)
    parents = ctx.parents((1, ""), rows)
    assert len(parents) < len(coarse)
    coarse_key = ctx.restrict((2, ""), parents, "coarse")
    torch.testing.assert_close(up(coarse.restrict(coarse_key), fine_key).feats, full[rows], **TOL)


def test_a_restricted_input_must_hold_the_outputs_neighbourhood():
    x = voxels(4, 3)
    conv = SparseConv3d(3, 3, 3).double()
    ctx = x.context
    rows = some_rows(len(x), 0.3, seed=3)
    out_key = ctx.restrict((1, ""), rows, "out")
    with pytest.raises(ConfigError, match="neighbourhood"):
        conv(x.restrict(out_key), ctx.restrict((1, ""), rows[: len(rows) // 2], "half"))
    with pytest.raises(ConfigError, match="is itself a subset"):
        ctx.restrict(out_key, torch.arange(2), "nested")


@pytest.mark.parametrize("depth_layers", [(1,) * 8, (2,) * 8, (2, 1, 1, 1, 1, 2, 1, 2)])
def test_minkunet_scores_of_some_voxels_equal_the_full_forward(depth_layers):
    torch.manual_seed(0)
    net = MinkUNet(1, 7, planes=(8, 8, 12, 12, 12, 12, 8, 8), layers=depth_layers, init_dim=8, stem_kernel=3).double().eval()
    # a sparse street-like scene: a ground plane and a few posts, so neighbourhoods stay small
    g = torch.Generator().manual_seed(5)
    ground = torch.stack(torch.meshgrid(torch.arange(60), torch.arange(60), indexing="ij"), -1).reshape(-1, 2)
    ground = torch.cat([ground, torch.zeros(len(ground), 1, dtype=torch.int64)], 1)
    posts = torch.randint(0, 60, (12, 1, 3), generator=g).repeat(1, 8, 1)
    posts[..., 2] = torch.arange(1, 9)
    c = torch.unique(torch.cat([ground, posts.reshape(-1, 3)]), dim=0)
    coords = torch.cat([torch.zeros(len(c), 1, dtype=torch.int64), c], 1)
    x = SparseTensor.from_coords(coords, torch.ones(len(c), 1, dtype=torch.float64), num_sets=1, margin=net.margin)
    full = net(x)
    # the scored voxels of a cluster: one corner of the scene, every other voxel there
    picked = (x.coords()[:, 1] < net.margin + 12) & (x.coords()[:, 2] < net.margin + 20)
    rows = picked.nonzero().squeeze(1)[::2]
    x2 = SparseTensor.from_coords(coords, torch.ones(len(c), 1, dtype=torch.float64), num_sets=1, margin=net.margin)
    part = net(x2, rows)
    torch.testing.assert_close(part, full[rows], **TOL)
    restricted = [k for k in x2.context.keys if k[1].startswith("scored")]
    assert any(k[0] == 1 for k in restricted), "the finest decoder stage should have been restricted"


def test_minkunet_rows_covering_every_voxel_run_the_plain_decoder():
    torch.manual_seed(1)
    net = MinkUNet(1, 4, planes=(8,) * 8, layers=(1,) * 8, init_dim=8, stem_kernel=3).double().eval()
    x = voxels(6, 1, count=300, grid=8, margin=net.margin)
    rows = torch.arange(len(x))
    full = net(x).detach()
    x2 = SparseTensor(x.feats, (1, ""), type(x.context)(x.context.layout, {(1, ""): x.keys}))
    torch.testing.assert_close(net(x2, rows), full, **TOL)
    assert not any(k[1].startswith("scored") for k in x2.context.keys)
