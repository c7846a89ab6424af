"""Correctness tests of the KPConv plugin (pyramid, operator, model, errors). ~30 s on 2 cores."""

from __future__ import annotations

import logging
import pickle

import numpy as np
import pytest
import torch

from labelprop.bench.geometric import synthetic_street
from labelprop.builtin import (
    DatasetPoses, KMeansClusterer, NetworkOverrideFuser, RadiusVotePropagator, SubvoxelDensifier,
    VoxelWindowAccumulator,
)
from labelprop.errors import ConfigError, DataError
from labelprop.labelsets import load_label_set
from labelprop.pipeline import Pipeline
from labelprop.registry import Registry, build, config_node
from labelprop.stages import RunContext
from labelprop.types import PointSetBatch

from labelprop_kpconv import KPConvSegmenter, KPConvSmallSegmenter
from labelprop_kpconv.bench import run as bench_run
from labelprop_kpconv.bench import synthetic_clusters, toy_label_set
from labelprop_kpconv.layers import KPConv, base_kernel, count_parameters, layer_kernel
from labelprop_kpconv.make_kernel import MEAN_RADIUS
from labelprop_kpconv.network import ARCHITECTURE, KPFCNN
from labelprop_kpconv.pyramid import build_pyramid, grid_subsample


@pytest.fixture(autouse=True)
def _one_thread():
    """One intra-op thread: stable timings on a shared 2-core machine."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def _bound(seg: KPConvSegmenter, num_classes: int = 3, seed: int = 0) -> KPConvSegmenter:
    seg.bind(RunContext(label_set=toy_label_set(num_classes), seed=seed, device="cpu"))
    return seg


def _random_sets(rng: np.random.Generator, sizes, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    pts = [rng.uniform(0, scale, (n, 3)) + rng.uniform(-20, 20, 3) for n in sizes]
    return np.concatenate(pts).astype(np.float32), np.asarray(sizes, np.int64)


# ----------------------------------------------------------------------------- registry / config
def test_registered_through_entry_point():
    reg = Registry.discover()
    for name, cls in (("kpconv", KPConvSegmenter), ("kpconv_small", KPConvSmallSegmenter)):
        entry = reg.get("segmenter", name)
        assert entry.cls is cls and entry.distribution == "labelprop-kpconv"
    full, small = config_node(KPConvSegmenter)(), config_node(KPConvSmallSegmenter)()
    assert (full.first_features_dim, small.first_features_dim) == (128, 32)
    assert full.first_subsampling_dl == 0.06 and full.conv_radius == 2.5 and full.kp_extent == 1.2
    assert full.num_kernel_points == 15 and full.batch_norm_momentum == 0.02 and full.features == "occupancy"
    assert list(full.neighbor_limits) == [40] * 5


def test_hydra_override_builds():
    from omegaconf import OmegaConf

    cfg = OmegaConf.structured(config_node(KPConvSmallSegmenter))
    cfg.first_features_dim = 16
    cfg.neighbor_limits = [10, 11, 12, 13, 14]
    seg = build(cfg)
    assert isinstance(seg, KPConvSmallSegmenter) and seg.first_features_dim == 16
    assert seg.neighbor_limits == (10, 11, 12, 13, 14)


@pytest.mark.parametrize("kwargs", [dict(neighbor_limits=(10, 10)), dict(first_features_dim=30),
                                    dict(kp_influence="cubic"), dict(batch_norm_momentum=0.0),
                                    dict(features="rgb"), dict(first_subsampling_dl=-1.0)])
def test_bad_config_is_config_error(kwargs):
    with pytest.raises(ConfigError):
        KPConvSegmenter(**kwargs)


def test_tf_momentum_warns(caplog):
    with caplog.at_level(logging.WARNING):
        KPConvSegmenter(batch_norm_momentum=0.99)
    assert "TF-convention" in caplog.text


def test_parameter_counts():
    full = KPFCNN(19, 1, first_features_dim=128)
    small = KPFCNN(19, 1, first_features_dim=32)
    assert 18.0e6 < count_parameters(full) < 18.6e6  # the KPFCNN SemanticKITTI count (~18.3 M)
    assert count_parameters(small) < 1.3e6
    assert len(full.encoder) + len(full.decoder) == len(ARCHITECTURE)


# ----------------------------------------------------------------------------- kernel
def _at_rest(kernel: np.ndarray, pull: float = 10.0) -> tuple[float, float]:
    """Energy and largest gradient component of ``kernel`` at the scale the optimisation left it.

    make_kernel rescales its minimum to a mean radius of 0.66. Along the ray ``s * kernel`` the
    documented energy is ``A / s + B s^2`` (``A``: the pairwise ``1/d`` sum, ``B = pull/2 * sum |x|^2``),
    and a stationary point of the energy is stationary along that ray too, so the optimiser's scale
    is ``s^3 = A / (2 B)``."""
    from labelprop_kpconv.make_kernel import _energy_and_grad

    pairs = np.linalg.norm(kernel[:, None] - kernel[None], axis=-1)[np.triu_indices(len(kernel), 1)]
    scale = (np.sum(1.0 / pairs) / (pull * np.sum(kernel**2))) ** (1.0 / 3.0)
    energy, grad = _energy_and_grad(scale * kernel[None], pull)
    return float(energy[0]), float(np.abs(grad[0, 1:]).max())  # point 0 is held at the origin


def test_shipped_kernel_is_the_documented_minimum():
    """The shipped disposition is a minimum of make_kernel's energy, and the lowest one a fresh run finds.

    Not compared bit for bit with a regeneration: 3000 steps of a descent from 64 random starts land on
    the same minimum up to a rotation and a permutation of the points, and which rotation depends on the
    machine's and numpy's rounding. Tolerances: the forces at the minimum are ~8 (pull x radius); the
    shipped kernel's largest gradient component is ~5e-9 and fresh runs reach 3e-9..3e-8, so 1e-6 holds
    two orders of margin. The energy: 40 single starts here ended at 148.56512604 (to 7e-12 relative) or
    1.3e-9 relative above it, so the shipped kernel must be no higher than a fresh 16-start run's result
    plus 1e-9 relative (float64 rounding of the same minimum is ~1e-15)."""
    from labelprop_kpconv.make_kernel import optimise_kernel

    shipped_energy, shipped_grad = _at_rest(base_kernel(15))
    assert shipped_grad < 1e-6
    fresh_energy, fresh_grad = _at_rest(optimise_kernel(15, seed=1, candidates=16))
    assert fresh_grad < 1e-6
    assert shipped_energy <= fresh_energy * (1.0 + 1e-9)


def test_kernel_disposition():
    k = base_kernel(15)
    assert k.shape == (15, 3) and np.all(k[0] == 0.0)
    assert np.isclose(np.linalg.norm(k[1:], axis=1).mean(), MEAN_RADIUS)
    pair = np.linalg.norm(k[:, None] - k[None], axis=-1)[np.triu_indices(15, 1)]
    assert pair.min() > 0.4  # well spread
    a, b = layer_kernel(k, 0.15, seed=3, layer=2), layer_kernel(k, 0.15, seed=3, layer=2)
    assert np.array_equal(a, b) and np.all(a[0] == 0.0)
    assert not np.array_equal(a, layer_kernel(k, 0.15, seed=3, layer=4))


# ----------------------------------------------------------------------------- pyramid vs brute force
def _brute_subsample(pts: np.ndarray, sets: np.ndarray, dl: float):
    cells = {}
    for i, (p, s) in enumerate(zip(pts, sets)):
        key = (int(s),) + tuple(np.floor(p / dl).astype(int))
        cells.setdefault(key, []).append(i)
    return sorted(tuple(np.round(pts[v].mean(0), 9)) + (k[0],) for k, v in cells.items())


def test_grid_subsample_matches_brute_force():
    rng = np.random.default_rng(1)
    pts, lengths = _random_sets(rng, [200, 0, 1, 300])
    sets = np.repeat(np.arange(4), lengths)
    sub, sub_len, inv, feats, labels = grid_subsample(
        pts.astype(np.float64), lengths, 0.2, features=pts[:, :1], labels=rng.integers(-1, 3, len(pts)), num_classes=3)
    got = sorted(tuple(np.round(p, 9)) + (s,) for p, s in zip(sub, np.repeat(np.arange(4), sub_len)))
    assert got == _brute_subsample(pts.astype(np.float64), sets, 0.2)
    assert np.array_equal(np.repeat(np.arange(4), sub_len)[inv], sets)
    assert np.allclose(feats[:, 0], sub[:, 0], atol=1e-5)
    assert labels.shape == (len(sub),) and labels.min() >= -1


def _brute_neighbors(q, qs, s, ss, r, cap):
    d = np.linalg.norm(q[:, None] - s[None], axis=-1)
    d[qs[:, None] != ss[None]] = np.inf
    order = np.argsort(d, axis=1, kind="stable")
    ds = np.take_along_axis(d, order, 1)
    idx = np.where(ds < r, order, len(s))[:, :cap]
    width = max(1, int((idx < len(s)).sum(1).max()))
    return idx[:, :width]


def _assert_same_neighbors(got, ref, q, qs, s, ss):
    """Equal up to the order of exactly tied distances: same shape, same distance per slot,
    same set, no duplicates (a barycentre of two points is equidistant to both)."""
    assert got.shape == ref.shape
    s_pad = np.concatenate([s, np.full((1, 3), np.inf)])
    dist = lambda idx: np.linalg.norm(s_pad[idx] - q[:, None], axis=-1)  # noqa: E731
    assert np.allclose(dist(got), dist(ref), atol=1e-9, equal_nan=True)
    valid = got < len(s)
    assert np.all(np.append(ss, -1)[got][valid] == np.broadcast_to(qs[:, None], got.shape)[valid])
    srt = np.sort(got, axis=1)
    assert not np.any((srt[:, 1:] == srt[:, :-1]) & (srt[:, 1:] < len(s)))


def test_pyramid_matches_brute_force():
    rng = np.random.default_rng(2)
    pts, lengths = _random_sets(rng, [400, 1, 0, 250], scale=1.5)
    limits = (4, 6, 90, 120, 150)
    pyr = build_pyramid(pts, lengths, np.ones((len(pts), 1), np.float32), first_subsampling_dl=0.05,
                        conv_radius=2.5, neighbor_limits=limits)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    # level 0 = subsample of the centred sets
    centred = pts.astype(np.float64).copy()
    for b in range(len(lengths)):
        seg = slice(offsets[b], offsets[b + 1])
        if lengths[b]:
            centred[seg] -= centred[seg].mean(0)
    sets_in = np.repeat(np.arange(len(lengths)), lengths)
    ref0 = np.array(_brute_subsample(centred, sets_in, 0.05))
    got0 = np.concatenate([pyr.points[0].numpy(), np.repeat(np.arange(4), pyr.lengths[0].numpy())[:, None]], 1)
    got0 = got0[np.lexsort((got0[:, 2], got0[:, 1], got0[:, 0], got0[:, 3]))]
    ref0 = ref0[np.lexsort((ref0[:, 2], ref0[:, 1], ref0[:, 0], ref0[:, 3]))]
    assert got0.shape == ref0.shape and np.allclose(got0, ref0, atol=1e-5)
    for lvl in range(5):
        p = pyr.points[lvl].numpy().astype(np.float64)
        s = np.repeat(np.arange(len(lengths)), pyr.lengths[lvl].numpy())
        r = 2.5 * 0.05 * 2**lvl
        ref = _brute_neighbors(p, s, p, s, r, limits[lvl])
        _assert_same_neighbors(pyr.neighbors[lvl].numpy(), ref, p, s, p, s)
        if lvl < 4:
            q = pyr.points[lvl + 1].numpy().astype(np.float64)
            qs = np.repeat(np.arange(len(lengths)), pyr.lengths[lvl + 1].numpy())
            _assert_same_neighbors(pyr.pools[lvl].numpy(), _brute_neighbors(q, qs, p, s, r, limits[lvl]), q, qs, p, s)
            up = pyr.upsamples[lvl].numpy()
            _assert_same_neighbors(up[:, None], _brute_neighbors(p, s, q, qs, np.inf, 1), p, s, q, qs)
    p0 = pyr.points[0].numpy().astype(np.float64)
    s0 = np.repeat(np.arange(len(lengths)), pyr.lengths[0].numpy())
    proj = _brute_neighbors(centred, sets_in, p0, s0, np.inf, 1)
    _assert_same_neighbors(pyr.projection.numpy()[:, None], proj, centred, sets_in, p0, s0)
    widths = [n.shape[1] for n in pyr.neighbors]
    assert widths[0] == 4 and widths[1] == 6 and widths[2] < 90  # caps bind at levels 0-1, not at 2
    pickle.loads(pickle.dumps(pyr))  # DataLoader workers


# ----------------------------------------------------------------------------- operator
def _direct_kpconv(q, s, nb, x, kp, w, extent, influence="linear", aggregation="sum"):
    """The kernel-point formula, one neighbour and one kernel point at a time (float64)."""
    out = np.zeros((len(q), w.shape[2]))
    for i in range(len(q)):
        for j in nb[i]:
            if j >= len(s):
                continue
            d = [np.linalg.norm(s[j] - q[i] - kp[k]) for k in range(len(kp))]
            for k in range(len(kp)):
                if aggregation == "closest" and k != int(np.argmin(d)):
                    continue
                if influence == "linear":
                    h = max(0.0, 1.0 - d[k] / extent)
                elif influence == "constant":
                    h = float(d[k] < extent)
                else:
                    h = np.exp(-d[k] ** 2 / (2 * (0.3 * extent) ** 2))
                out[i] += h * x[j] @ w[k]
    return out


def _random_layer(rng, n_s=60, n_q=25, h=9, cin=4, cout=5, influence="linear", aggregation="sum"):
    s = rng.uniform(-0.3, 0.3, (n_s, 3))
    q = s[:n_q] + rng.normal(scale=0.02, size=(n_q, 3))
    nb = rng.integers(0, n_s + 1, (n_q, h))  # includes shadow slots (== n_s)
    x = rng.normal(size=(n_s, cin))
    kp = layer_kernel(base_kernel(15), 0.25, seed=0, layer=0)
    conv = KPConv(kp, cin, cout, extent=0.12, influence=influence, aggregation=aggregation)
    return conv, q, s, nb, x


@pytest.mark.parametrize("influence,aggregation", [("linear", "sum"), ("constant", "sum"), ("gaussian", "sum"),
                                                   ("linear", "closest")])
def test_kpconv_matches_direct_formula(influence, aggregation):
    rng = np.random.default_rng(3)
    conv, q, s, nb, x = _random_layer(rng, influence=influence, aggregation=aggregation)
    t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    got = conv(t(q), t(s), torch.as_tensor(nb), t(x)).detach().numpy()
    ref = _direct_kpconv(q, s, nb, x, conv.kernel_points.numpy().astype(np.float64),
                         conv.weights.detach().numpy().astype(np.float64), 0.12, influence, aggregation)
    assert np.abs(ref).max() > 0.1
    assert np.allclose(got, ref, atol=1e-4, rtol=1e-4)
    # a query with only shadow neighbours gets exactly zero
    nb_shadow = np.full_like(nb, len(s))
    assert torch.all(conv(t(q), t(s), torch.as_tensor(nb_shadow), t(x)) == 0)


def test_kpconv_permutation_equivariant():
    rng = np.random.default_rng(4)
    conv, q, s, nb, x = _random_layer(rng)
    t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    base = conv(t(q), t(s), torch.as_tensor(nb), t(x))
    perm_s = rng.permutation(len(s))            # new position of support j: inv[j]
    inv = np.empty_like(perm_s)
    inv[perm_s] = np.arange(len(s))
    remap = np.append(inv, len(s))              # shadow stays shadow
    nb2 = remap[nb][:, rng.permutation(nb.shape[1])]
    perm_q = rng.permutation(len(q))
    out = conv(t(q[perm_q]), t(s[perm_s]), torch.as_tensor(nb2[perm_q]), t(x[perm_s]))
    assert torch.allclose(out, base[perm_q], atol=1e-5)


def test_model_invariant_to_input_order():
    seg = _bound(KPConvSmallSegmenter(device="cpu", first_features_dim=16))
    batch = synthetic_clusters(2, 800, seed=5)
    perm = np.concatenate([np.random.default_rng(0).permutation(800), 800 + np.random.default_rng(1).permutation(800)])
    shuffled = PointSetBatch(points=batch.points[perm], lengths=batch.lengths)
    a, b = seg.segment(batch).scores, seg.segment(shuffled).scores
    assert np.allclose(a[perm], b, atol=1e-4)


def test_sets_do_not_interact():
    seg = _bound(KPConvSmallSegmenter(device="cpu", first_features_dim=16))
    batch = synthetic_clusters(2, 600, seed=6)
    alone = PointSetBatch(points=batch.points[:600], lengths=[600])
    assert np.allclose(seg.segment(batch).scores[:600], seg.segment(alone).scores, atol=1e-5)


# ----------------------------------------------------------------------------- training
def test_overfits_small_cluster():
    torch.manual_seed(0)
    seg = _bound(KPConvSmallSegmenter(device="cpu", first_features_dim=16))
    batch = synthetic_clusters(1, 1200, seed=7)
    prepared = seg.prepare(batch)
    labels = prepared.labels
    opt = torch.optim.Adam(seg.network.parameters(), lr=1e-2)
    seg.network.train()
    for _ in range(120):
        logits = seg.forward(prepared)
        loss = torch.nn.functional.cross_entropy(logits, labels)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if loss.item() < 0.02:
            break
    acc = (logits.argmax(1) == labels).float().mean().item()
    assert loss.item() < 0.05 and acc > 0.99, (loss.item(), acc)


# ----------------------------------------------------------------------------- inference + devices
def _check_scores(scores: np.ndarray, n: int, c: int) -> None:
    assert scores.shape == (n, c) and scores.dtype == np.float32
    assert np.allclose(scores.sum(1), 1.0, atol=1e-5)


def test_segment_cpu_with_intensity():
    seg = _bound(KPConvSmallSegmenter(device="cpu", features="occupancy+intensity", first_features_dim=16), 5)
    batch = synthetic_clusters(3, 500, seed=8)
    _check_scores(seg.segment(batch).scores, len(batch), 5)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_cuda_matches_cpu():
    batch = synthetic_clusters(3, 1000, seed=9)
    cpu = _bound(KPConvSmallSegmenter(device="cpu"))
    gpu = _bound(KPConvSmallSegmenter(device="cuda"))
    gpu.network.load_state_dict(cpu.network.state_dict())
    assert next(gpu.network.parameters()).is_cuda
    assert np.allclose(cpu.segment(batch).scores, gpu.segment(batch).scores, atol=1e-3)


def test_bench_runs():
    res = bench_run(num_clusters=2, points_per_cluster=300, variants=("kpconv_small",), repeats=1, backward=False)
    assert res["kpconv_small"]["forward_ms"] > 0 and res["kpconv_small"]["pyramid_ms"] > 0


# ----------------------------------------------------------------------------- bad input
def test_empty_batch_and_empty_set():
    seg = _bound(KPConvSmallSegmenter(device="cpu", first_features_dim=16))
    empty = PointSetBatch(points=np.zeros((0, 3), np.float32), lengths=[0, 0])
    assert seg.segment(empty).scores.shape == (0, 3)
    assert seg.forward(seg.prepare(empty)).shape == (0, 3)
    pts, _ = _random_sets(np.random.default_rng(0), [300])
    mixed = PointSetBatch(points=pts, lengths=[0, 300, 0])
    _check_scores(seg.segment(mixed).scores, 300, 3)


def test_single_point():
    seg = _bound(KPConvSmallSegmenter(device="cpu", first_features_dim=16))
    one = PointSetBatch(points=np.array([[1.0, 2.0, 3.0]], np.float32), lengths=[1])
    _check_scores(seg.segment(one).scores, 1, 3)


def test_non_finite_input_is_data_error():
    seg = _bound(KPConvSmallSegmenter(device="cpu", features="intensity", first_features_dim=16))
    pts, _ = _random_sets(np.random.default_rng(0), [50, 50])
    bad = pts.copy()
    bad[70, 1] = np.nan
    with pytest.raises(DataError, match="non-finite coordinates.*set 1"):
        seg.segment(PointSetBatch(points=bad, lengths=[50, 50], intensity=np.ones(100, np.float32)))
    inten = np.ones(100, np.float32)
    inten[3] = np.inf
    with pytest.raises(DataError, match="non-finite features"):
        seg.segment(PointSetBatch(points=pts, lengths=[50, 50], intensity=inten))
    with pytest.raises(ConfigError, match="needs intensity"):
        seg.segment(PointSetBatch(points=pts, lengths=[50, 50]))


def test_checkpoint_class_mismatch_and_names(tmp_path):
    from labelprop.checkpoints import save_segmenter_weights

    seg = _bound(KPConvSmallSegmenter(device="cpu", first_features_dim=16), 4)
    path = tmp_path / "k.pt"
    save_segmenter_weights(seg, path)
    ok = _bound(KPConvSmallSegmenter(device="cpu", first_features_dim=16, checkpoint=str(path)), 4)
    for a, b in zip(ok.network.state_dict().values(), seg.network.state_dict().values()):
        assert torch.equal(a, b)
    with pytest.raises(ConfigError, match="num_classes=4"):
        _bound(KPConvSmallSegmenter(device="cpu", first_features_dim=16, checkpoint=str(path)), 7)
    with pytest.raises(ConfigError, match="does not fit"):
        _bound(KPConvSmallSegmenter(device="cpu", first_features_dim=32, checkpoint=str(path)), 4)
    with pytest.raises(ConfigError, match="not a shipped KPConv checkpoint; shipped:"):
        KPConvSegmenter().resolve_checkpoint("no_such_name")
    assert KPConvSegmenter().resolve_checkpoint("runs/x.ckpt").name == "x.ckpt"
    assert KPConvSegmenter().resolve_checkpoint("model.pt").suffix == ".pt"


def test_calibrate_neighbor_limits():
    from labelprop_kpconv.pyramid import calibrate_neighbor_limits

    batch = synthetic_clusters(2, 1500, seed=10)
    limits = calibrate_neighbor_limits(batch.points, batch.lengths, ratio=0.9)
    assert len(limits) == 5 and all(1 <= v <= 200 for v in limits)
    KPConvSegmenter(neighbor_limits=tuple(limits))  # usable as config


def test_the_fusers_preparation_runs_beside_kpconv_and_changes_no_result():
    """A network segmenter is thread_safe, so the pipeline computes the fuser's score-free part in a
    thread while KPConv runs (pipeline.overlap); every frame's fused labels, confidences and sources
    are those of the plain order (same process, same seeded weights: exact)."""
    ls = load_label_set("semantickitti")
    assert KPConvSmallSegmenter.thread_safe

    def pipe(overlap: bool) -> Pipeline:
        stages = dict(odometry=DatasetPoses(), accumulator=VoxelWindowAccumulator(num_scans=2),
                      propagator=RadiusVotePropagator(), clusterer=KMeansClusterer(num_clusters=4),
                      densifier=SubvoxelDensifier(), segmenter=KPConvSmallSegmenter(device="cpu"),
                      fuser=NetworkOverrideFuser())
        return Pipeline("labelprop", stages, RunContext(label_set=ls, seed=0), overlap=overlap)

    together, alone = pipe(True), pipe(False)
    for scan in synthetic_street(3, seed=0, beams=16, azimuths=250):
        a, b = together.process(scan), alone.process(scan)
        assert len(a.batch)  # the network labelled something
        for name in ("labels", "confidences", "source"):
            np.testing.assert_array_equal(getattr(a.fused, name), getattr(b.fused, name))
