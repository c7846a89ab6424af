"""Propagator ``radius_vote`` against ``radius_vote_reference``, and the exact radius search it relies on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labelprop.builtin.accumulator import VoxelWindowAccumulator
from labelprop.builtin.propagator import RadiusVotePropagator, RadiusVoteReference
from labelprop.builtin.propagator.cells import block_sq_dists, radius_blocks
from labelprop.errors import ConfigError
from labelprop.frame_cache import FrameCache
from labelprop.geometry import CellLayout, KeyTable, voxel_coords
from labelprop.labelsets import load_label_set
from labelprop.stages import RunContext
from labelprop.types import ReferenceCloud

LS = load_label_set("semantickitti")
ROAD, BUILDING, CAR = LS.classes.index("road"), LS.classes.index("building"), LS.classes.index("car")


def make(**kw) -> RadiusVotePropagator:
    p = RadiusVotePropagator(**kw)
    p.bind(RunContext(label_set=LS, seed=0))
    return p


IMPLS = ("radius_vote", "radius_vote_reference")


def make_impl(impl: str, **kw):
    """The fast (``radius_vote``) or the plain (``radius_vote_reference``) propagator."""
    if impl == "radius_vote":
        return make(**kw)
    p = RadiusVoteReference(**kw)
    p.bind(RunContext(label_set=LS, seed=0))
    return p


def reference_of(p: RadiusVotePropagator) -> RadiusVoteReference:
    """The plain propagator with ``p``'s vote rule."""
    r = RadiusVoteReference(d_p=p.d_p, min_weight=p.min_weight, kernel=p.kernel, confidence=p.confidence, chunk=700)
    r.bind(RunContext(label_set=LS, seed=0))
    return r


def radius_pairs(table: KeyTable, grid: float, ref_points: np.ndarray, queries: np.ndarray, radius: float,
                 max_pairs: int):
    """The pairs ``|q - r| <= radius`` of the cell search (:func:`radius_blocks`), chunk by chunk:
    ``(rows, pair_row, ref_slot, d2)`` (the chunk's queries; per pair its position in ``rows``, the
    reference slot and the squared distance)."""
    r2 = np.float32(radius * radius)
    qT = np.asarray(queries, np.float32).T.copy()
    for block in radius_blocks(table, grid, queries, radius, max_pairs):
        cslot = table.slots[block.cand]
        d2 = block_sq_dists(block, qT, ref_points[cslot].T.copy())
        flat = np.flatnonzero(d2 <= r2)
        jj, cc = np.divmod(flat, d2.shape[1])
        yield block.rows.ravel(), jj * len(block.counts) + block.owner()[cc], cslot[cc], d2.ravel()[flat]


def brute_force_pairs(ref_points: np.ndarray, queries: np.ndarray, radius: float) -> set:
    """The ``(query, ref)`` pairs within ``radius``, from all float64 distances."""
    d2 = ((queries[:, None, :].astype(np.float64) - ref_points[None, :, :].astype(np.float64)) ** 2).sum(-1)
    qi, ri = np.nonzero(d2 <= radius * radius)
    return set(zip(qi.tolist(), ri.tolist()))


def one_point_per_voxel(rng, n: int, grid: float):
    """A random cloud in [-1.5, 1.5]^3 with one point per grid voxel, as the accumulator keeps: (points, coords)."""
    pts = rng.uniform(-1.5, 1.5, (n, 3)).astype(np.float32)
    coords = voxel_coords(pts, grid)
    _, first = np.unique(coords, axis=0, return_index=True)
    return pts[first], coords[first]


def indexed_cloud(rng, n: int, grid: float = 0.05):
    """:func:`one_point_per_voxel` and a table of 0.25 m cells over it (rows are its slots): (points, table)."""
    pts, coords = one_point_per_voxel(rng, n, grid)
    table = KeyTable(CellLayout((5, 5, 5)))
    table.build(coords, np.arange(len(pts)))
    return pts, table


def ref_cloud(points, labels, conf) -> ReferenceCloud:
    n = len(points)
    return ReferenceCloud(
        points=np.asarray(points, np.float32), labels=np.asarray(labels, np.int64),
        confidences=np.asarray(conf, np.float32), frames=np.zeros(n, np.int64), intensity=np.zeros(n, np.float32),
    )


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("use_index", [False, True])
def test_two_neighbours_exact_weights_and_label(use_index, impl):
    # query at the origin; road point at 0.10 m (c=1), building point at 0.05 m (c=0.6)
    # exp kernel: w_road = exp(-0.01/0.09) = 0.8948, w_bld = 0.6*exp(-0.0025/0.09) = 0.5836 -> road wins
    pts = [[0.10, 0, 0], [0, 0.05, 0]]
    ref = ref_cloud(pts, [ROAD, BUILDING], [1.0, 0.6])
    if use_index:
        acc = VoxelWindowAccumulator(num_scans=5)
        acc.insert(ref.points, ref.labels, ref.confidences, 0, np.eye(4))
        ref = acc.reference()
    p = make_impl(impl)
    assert p.radius == pytest.approx(0.3 * math.sqrt(math.log(2)))
    out = p.propagate(ref, np.zeros((1, 3), np.float32))
    assert out.labels[0] == ROAD
    # paper confidence: the winner's summed weight (one voter), clipped to 1
    assert out.confidences[0] == pytest.approx(math.exp(-0.01 / 0.09), rel=1e-5)
    np.testing.assert_allclose(p.weights(np.float32([1.0, 0.6]), np.float32([0.01, 0.0025])),
                               [math.exp(-0.01 / 0.09), 0.6 * math.exp(-0.0025 / 0.09)], rtol=1e-6)


@pytest.mark.parametrize("impl", IMPLS)
def test_weights_below_threshold_are_discarded_and_sum(impl):
    # two building points at 0.2 m with c=1: w = exp(-0.04/0.09) = 0.641 each -> sum 1.28, clipped to 1
    # one road point at 0.26 m: w = exp(-0.0676/0.09) = 0.472 <= 0.5 -> discarded although closer than 0.3 m
    ref = ref_cloud([[0.2, 0, 0], [-0.2, 0, 0], [0, 0.26, 0]], [BUILDING, BUILDING, ROAD], [1, 1, 1])
    out = make_impl(impl).propagate(ref, np.zeros((1, 3), np.float32))
    assert out.labels[0] == BUILDING and out.confidences[0] == pytest.approx(1.0)
    ref = ref_cloud([[0, 0.26, 0]], [ROAD], [1])
    out = make_impl(impl).propagate(ref, np.zeros((1, 3), np.float32))
    assert out.labels[0] == -1 and out.confidences[0] == 0  # no vote above 0.5


@pytest.mark.parametrize("impl", IMPLS)
def test_pow2_kernel_and_mean_confidence(impl):
    # 2023 kernel: 2^(-d^2/d_p^2): at d = 0.25, w = 2^(-0.694) = 0.618 > 0.5 (exp kernel: 0.499, discarded)
    ref = ref_cloud([[0.25, 0, 0]], [ROAD], [1.0])
    assert make_impl(impl).propagate(ref, np.zeros((1, 3), np.float32)).labels[0] == -1
    p = make_impl(impl, kernel="pow2", confidence="mean")
    out = p.propagate(ref, np.zeros((1, 3), np.float32))
    assert out.labels[0] == ROAD and out.confidences[0] == pytest.approx(1.0)
    assert p.radius == pytest.approx(0.3)


@pytest.mark.parametrize("impl", IMPLS)
def test_dynamic_majority_yields_minus_one(impl):
    # two car points outweigh one road point: the winner is dynamic -> not propagated
    ref = ref_cloud([[0.05, 0, 0], [-0.05, 0, 0], [0, 0.05, 0]], [CAR, CAR, ROAD], [1, 1, 1])
    out = make_impl(impl).propagate(ref, np.zeros((1, 3), np.float32))
    assert out.labels[0] == -1 and out.confidences[0] == 0
    # a static majority still propagates despite a dynamic voter
    ref = ref_cloud([[0.05, 0, 0], [-0.05, 0, 0], [0, 0.05, 0]], [ROAD, ROAD, CAR], [1, 1, 1])
    assert make_impl(impl).propagate(ref, np.zeros((1, 3), np.float32)).labels[0] == ROAD


@pytest.mark.parametrize("impl", IMPLS)
def test_unknown_reference_labels_do_not_vote_and_bad_inputs(impl):
    ref = ref_cloud([[0.01, 0, 0], [0.1, 0, 0]], [-1, ROAD], [1.0, 1.0])
    q = np.array([[0, 0, 0], [np.nan, 0, 0], [50, 50, 50]], np.float32)
    out = make_impl(impl).propagate(ref, q)
    assert out.labels.tolist() == [ROAD, -1, -1]
    assert len(make_impl(impl).propagate(ref, np.zeros((0, 3), np.float32)).labels) == 0
    assert (make_impl(impl).propagate(ReferenceCloud.empty(), q).labels == -1).all()


@pytest.mark.parametrize("k", [(5, 5, 5), (16, 16, 16), (5, 7, 11)])
def test_radius_search_equals_brute_force(k):
    rng = np.random.default_rng(3)
    grid = 0.05
    ref, coords = one_point_per_voxel(rng, 4000, grid)
    queries = rng.uniform(-1.7, 1.7, (600, 3)).astype(np.float32)
    table = KeyTable(CellLayout(k))
    table.build(coords, np.arange(len(ref)))
    got = []
    for rows, pq, slot, d2 in radius_pairs(table, grid, ref, queries, 0.25, max_pairs=5000):  # many chunks
        got += list(zip(rows[pq].tolist(), slot.tolist()))
    assert len(got) == len(set(got))  # no duplicates
    expected = brute_force_pairs(ref, queries, 0.25)
    # float32 vs float64 distances may disagree only for pairs within 1e-6 m of the radius
    d = np.linalg.norm(queries[:, None].astype(np.float64) - ref[None].astype(np.float64), axis=-1)
    ambiguous = {(i, j) for i, j in zip(*np.nonzero(np.abs(d - 0.25) < 1e-6))}
    assert set(got) - ambiguous == expected - ambiguous
    assert len(expected) > 1000


def test_index_and_fallback_agree_on_random_cloud():
    rng = np.random.default_rng(5)
    pts = rng.uniform(-3, 3, (5000, 3)).astype(np.float32)
    labels = rng.integers(8, 19, len(pts))
    conf = rng.uniform(0.4, 1.0, len(pts)).astype(np.float32)
    acc = VoxelWindowAccumulator()
    acc.insert(pts, labels, conf, 0, np.eye(4))
    ref = acc.reference()
    q = rng.uniform(-3, 3, (2000, 3)).astype(np.float32)
    a = make().propagate(ref, q)
    plain = ref_cloud(ref.points.copy(), ref.labels.copy(), ref.confidences.copy())
    b = make().propagate(plain, q)
    c = make(hash_cell="search_voxel").propagate(ref, q)
    for other in (b, c):
        np.testing.assert_array_equal(a.labels, other.labels)
        np.testing.assert_allclose(a.confidences, other.confidences, rtol=1e-5)
    assert (a.labels >= 0).mean() > 0.2
    # small blocks (many chunks, pass 1 and pass 2 split differently): the same bits
    small = make(max_pairs=5000).propagate(ref, q)
    np.testing.assert_array_equal(small.labels, a.labels)
    np.testing.assert_array_equal(small.confidences, a.confidences)


def test_config_errors():
    with pytest.raises(ConfigError):
        RadiusVotePropagator(kernel="gauss")
    with pytest.raises(ConfigError):
        RadiusVotePropagator(min_weight=0)
    with pytest.raises(ConfigError):
        RadiusVotePropagator(d_p=2.0, search_voxel=0.8)


@pytest.mark.parametrize("kernel,confidence,min_weight", [("exp", "sum", 0.5), ("pow2", "mean", 0.5), ("exp", "mean", 0.5),
                                                       ("exp", "sum", 0.3), ("pow2", "sum", 0.5)])
@pytest.mark.parametrize("use_index", [False, True])
@pytest.mark.parametrize("layout", ["mixed", "regions", "sure_regions"])
def test_propagation_equals_the_reference_vote(kernel, confidence, min_weight, use_index, layout):
    # mixed confidences (some at or below min_weight: they can never vote), unknown labels, dynamic labels,
    # a 5 cm grid like the accumulator's and queries in dense and empty regions; max_pairs small -> many blocks.
    # "sure_regions": most confidences are 1, as in the oracle and after sure votes (the voters' radii then
    # come from two constants, the other confidences from the per-voter formula)
    rng = np.random.default_rng(11)
    pts = rng.uniform(-1.2, 1.2, (6000, 3)).astype(np.float32)
    labels = rng.choice([ROAD, BUILDING, CAR, -1, LS.classes.index("vegetation")], len(pts), p=[.3, .3, .15, .05, .2])
    conf = rng.choice([1.0, 0.9, 0.6, 0.5, 0.3], len(pts),
                      p=[.7, .1, .1, .05, .05] if layout == "sure_regions" else None).astype(np.float32)
    if layout != "mixed":  # one label per 1.2 m slab: most cells see a single label (the propagator's shortcut)
        slab = np.floor(pts[:, 0] / 1.2).astype(np.int64) % 3
        labels = np.array([ROAD, BUILDING, CAR])[slab]
        labels[rng.uniform(size=len(pts)) < 0.02] = -1
    if use_index:
        acc = VoxelWindowAccumulator(num_scans=3)
        acc.insert(pts, labels, conf, 0, np.eye(4))
        ref = acc.reference()
    else:
        ref = ref_cloud(pts, labels, conf)
    ref = ReferenceCloud(points=ref.points, labels=ref.labels, confidences=ref.confidences, frames=ref.frames,
                         intensity=ref.intensity, index=ref.index)
    q = rng.uniform(-1.6, 1.6, (1500, 3)).astype(np.float32)
    p = make(kernel=kernel, confidence=confidence, min_weight=min_weight, max_pairs=20_000)
    out = p.propagate(ref, q)
    want = reference_of(p).propagate(ref, q)
    # the same float32 weights and threshold test; the float64 sums only differ in their order
    np.testing.assert_array_equal(out.labels, want.labels)
    np.testing.assert_allclose(out.confidences, want.confidences, rtol=1e-6, atol=1e-7)
    assert (out.labels >= 0).mean() > 0.3 and (out.labels == -1).any()


def test_plan_label_range_and_block_candidates():
    # each sub-group's candidates are its group's 27 cells, and the plan's label range covers them all
    from labelprop.builtin.propagator.cells import cell_plan
    from labelprop.geometry import expand_ranges

    rng = np.random.default_rng(7)
    grid = 0.05
    ref, table = indexed_cloud(rng, 5000, grid)
    labels = rng.integers(-1, 3, len(table))  # in table order, -1 ignored
    queries = rng.uniform(-1.7, 1.7, (800, 3)).astype(np.float32)
    plan = cell_plan(table, grid, queries, 0.25).with_labels(table, labels)
    seen = 0
    for block in radius_blocks(table, grid, queries, 0.25, 3000, plan=plan):
        for s in range(len(block.counts)):
            g = int(np.searchsorted(plan.starts, np.flatnonzero(plan.order == block.rows[0, s])[0], side="right") - 1)
            allc = expand_ranges(plan.col_lo[g], plan.col_cnt[g])
            assert block.cand[block.owner() == s].tolist() == allc.tolist()
            lab = labels[allc]
            lab = lab[lab >= 0]
            assert plan.label_max[g] == (lab.max() if len(lab) else -1)
            assert plan.label_min[g] == (lab.min() if len(lab) else np.iinfo(np.int64).max)
            seen += 1
    assert seen > 100

def half_space_labels(rng, n: int, grid: float = 0.05):
    """An indexed cloud labelled by half-space (so many cells hold one label), with a mixed band and
    unlabelled points: (table-ordered xyz (3, M), labels (M,), table)."""
    ref, table = indexed_cloud(rng, n, grid)
    xyz_t = ref[table.slots].T.copy()
    labels = np.where(xyz_t[0] < 0, 0, 2) + (np.abs(xyz_t[0]) < 0.3) * rng.integers(0, 2, len(table))
    labels[rng.random(len(table)) < 0.1] = -1
    return xyz_t, labels, table


def test_label_boxes_bound_every_labelled_point_and_reach_proves_single_labels():
    # boxes: one per (cell, label) with exactly that label's points' extent; reach: every label with a
    # point within the radius is in [min, max], so min == max proves a single label (the propagator's
    # shortcut relies on it)
    from labelprop.builtin.propagator.cells import LabelBoxes, cell_plan

    rng = np.random.default_rng(11)
    grid, radius = 0.05, 0.25
    xyz_t, labels, table = half_space_labels(rng, 6000, grid)
    directory = table.directory()
    boxes = LabelBoxes.of(directory, xyz_t, labels)
    cell_of = np.repeat(np.arange(len(directory.cell_keys)), np.diff(directory.starts))
    kinds = set()
    for u in rng.choice(len(directory.cell_keys), 400, replace=False):
        rows = np.flatnonzero((cell_of == u) & (labels >= 0))
        e = slice(boxes.entry_start[u], boxes.entry_start[u + 1])
        present = sorted(set(labels[rows].tolist()))
        assert boxes.label[e].tolist() == present
        for lab, lo, hi in zip(boxes.label[e], boxes.lo[:, e].T, boxes.hi[:, e].T):
            # a mixed cell: exactly the label's extent; a single-label cell: the extent of all its points
            pts = xyz_t[:, rows[labels[rows] == lab]] if len(present) > 1 else xyz_t[:, cell_of == u]
            np.testing.assert_array_equal(lo, pts.min(axis=1))
            np.testing.assert_array_equal(hi, pts.max(axis=1))
        kinds.add((len(present), bool((labels[cell_of == u] < 0).any())))
    assert {(1, True), (1, False), (2, False)} <= kinds  # every case was checked
    # a subset of cells: the others get no entries
    some = np.arange(0, len(directory.cell_keys), 3)
    part = LabelBoxes.of(directory, xyz_t, labels, cells=some)
    n_ent = np.diff(part.entry_start)
    assert (n_ent[np.setdiff1d(np.arange(len(n_ent)), some)] == 0).all()
    np.testing.assert_array_equal(n_ent[some], np.diff(boxes.entry_start)[some])
    # ... and the same boxes as the whole table's (a sparse subset is gathered before its reduction)
    from labelprop.geometry import expand_ranges

    e_part = expand_ranges(part.entry_start[some], n_ent[some])
    e_full = expand_ranges(boxes.entry_start[some], n_ent[some])
    np.testing.assert_array_equal(part.label[e_part], boxes.label[e_full])
    np.testing.assert_array_equal(part.lo[:, e_part], boxes.lo[:, e_full])
    np.testing.assert_array_equal(part.hi[:, e_part], boxes.hi[:, e_full])

    queries = rng.uniform(-1.6, 1.6, (1500, 3)).astype(np.float32)
    plan = cell_plan(table, grid, queries, radius)
    rows, lmin, lmax = boxes.reachable_range(plan, np.arange(len(plan.starts)), queries.T.copy(), radius ** 2)
    assert sorted(rows.tolist()) == list(range(len(queries)))
    d2 = ((queries[rows, None, :].astype(np.float64) - xyz_t.T[None].astype(np.float64)) ** 2).sum(-1)
    near = (d2 <= radius ** 2 - 1e-6) & (labels[None, :] >= 0)
    single = 0
    for j in range(len(rows)):
        present = set(labels[near[j]].tolist())
        if present:
            assert lmin[j] <= min(present) and max(present) <= lmax[j]
        single += lmin[j] == lmax[j]
        if lmin[j] == lmax[j]:
            assert present <= {int(lmax[j])}
        if lmax[j] < 0:
            assert not present
    assert 0.2 < single / len(rows) < 1  # the test proves one label for many queries, not for all


def test_label_boxes_with_own_reach_prove_more_single_labels_and_miss_no_voter():
    # each box reaches as far as its farthest-reaching point (low-confidence voters reach less):
    # every label with a point within that point's own reach stays in range, and more queries
    # get a single label than with one reach for all
    from labelprop.builtin.propagator.cells import LabelBoxes, cell_plan

    rng = np.random.default_rng(12)
    grid, radius = 0.05, 0.25
    xyz_t, labels, table = half_space_labels(rng, 6000, grid)
    reach2 = rng.choice([radius ** 2, 0.1 ** 2, 0.05 ** 2], len(table)).astype(np.float32)
    reach2[labels < 0] = -1.0
    directory = table.directory()
    boxes = LabelBoxes.of(directory, xyz_t, labels, reach2=reach2)
    cell_of = np.repeat(np.arange(len(directory.cell_keys)), np.diff(directory.starts))
    for u in rng.choice(len(directory.cell_keys), 300, replace=False):
        rows = np.flatnonzero((cell_of == u) & (labels >= 0))
        e = slice(boxes.entry_start[u], boxes.entry_start[u + 1])
        for lab, r in zip(boxes.label[e], boxes.reach2[e]):
            own = rows if e.stop - e.start == 1 else rows[labels[rows] == lab]
            assert r == reach2[own].max()
    queries = rng.uniform(-1.6, 1.6, (1500, 3)).astype(np.float32)
    plan = cell_plan(table, grid, queries, radius)
    groups = np.arange(len(plan.starts))
    rows, lmin, lmax = boxes.reachable_range(plan, groups, queries.T.copy(), radius ** 2)
    d2 = ((queries[rows, None, :].astype(np.float64) - xyz_t.T[None].astype(np.float64)) ** 2).sum(-1)
    near = (d2 <= reach2[None, :].astype(np.float64) - 1e-6) & (labels[None, :] >= 0)
    for j in range(len(rows)):
        present = set(labels[near[j]].tolist())
        assert all(lmin[j] <= p <= lmax[j] for p in present)
    plain = LabelBoxes.of(directory, xyz_t, labels).reachable_range(plan, groups, queries.T.copy(), radius ** 2)
    assert (lmin == lmax).sum() > (plain[1] == plain[2]).sum()


def test_pruned_blocks_keep_every_candidate_in_reach_in_order():
    from labelprop.builtin.propagator.cells import block_sq_dists, cell_plan, prune_block, radius_blocks

    rng = np.random.default_rng(13)
    grid, radius = 0.05, 0.25
    ref, table = indexed_cloud(rng, 6000, grid)
    xyz_t = ref[table.slots].T.copy()
    r2 = rng.choice([radius ** 2, 0.1 ** 2, -1.0], len(table)).astype(np.float32)
    queries = rng.uniform(-1.6, 1.6, (1500, 3)).astype(np.float32)
    q_t = queries.T.copy()
    seen = dropped = 0
    for block in radius_blocks(table, grid, queries, radius, 20_000, plan=cell_plan(table, grid, queries, radius)):
        full = block_sq_dists(block, q_t, xyz_t[:, block.cand]) <= r2[block.cand]  # (k, Cn) pairs in reach
        owner = block.owner()
        pruned, cand_t, r2_kept = prune_block(block, q_t, xyz_t[:, block.cand], r2[block.cand])
        np.testing.assert_array_equal(cand_t, xyz_t[:, pruned.cand])
        np.testing.assert_array_equal(r2_kept, r2[pruned.cand])
        assert pruned.counts.sum() == len(pruned.cand)
        # per sub-group, the kept candidates are an ordered subset holding every one in reach of a query
        starts = np.concatenate([[0], np.cumsum(block.counts)])
        kept_starts = np.concatenate([[0], np.cumsum(pruned.counts)])
        for s in range(len(block.counts)):
            mine = block.cand[starts[s]:starts[s + 1]]
            kept = pruned.cand[kept_starts[s]:kept_starts[s + 1]]
            assert np.isin(kept, mine).all() and (np.diff(np.searchsorted(mine, kept)) > 0).all()
            needed = mine[full[:, owner == s].any(axis=0)]
            assert np.isin(needed, kept).all()
            seen += len(needed)
            dropped += len(mine) - len(kept)
    assert seen > 1000 and dropped > 1000  # the test checks many kept and many dropped candidates


@pytest.mark.parametrize("k", [(5, 5, 5), (1, 1, 1), (4, 2, 1), (40, 40, 40), (3, 1, 7)])
def test_cell_layout_keys_pack_cell_and_position(k):
    # keys are unique per voxel, sort by cell first, and lie in their cell's key range (what every
    # table lookup and the propagator's adjacent-key pass assume)
    layout = CellLayout(k)
    rng = np.random.default_rng(3)
    coords = np.unique(rng.integers(-(2 ** 18), 2 ** 18, (4000, 3)), axis=0)
    coords = np.vstack([coords, coords[:50] + 1, -coords[:50]])
    keys = layout.keys(coords)
    cells = layout.cells(coords)
    np.testing.assert_array_equal(keys, layout.pack(cells, coords - cells * np.asarray(k)))
    assert len(np.unique(keys)) == len(np.unique(coords, axis=0))
    lo, hi = layout.cell_range(cells)
    assert ((lo <= keys) & (keys <= hi)).all()
    order = np.argsort(keys)
    cell_keys = layout.pack(cells, np.zeros_like(cells))[order]
    assert (np.diff(cell_keys) >= 0).all()


def test_key_table_lookup_is_exact_and_shared_until_the_table_changes():
    # the propagator and the accumulator of one frame share one lookup of the scan through the pipeline's
    # frame cache; it must equal a direct computation, skip non-finite points, and never be reused once
    # the table's keys changed or for another table
    rng = np.random.default_rng(5)
    grid = 0.05
    ref, table = indexed_cloud(rng, 3000, grid)
    scan = np.vstack([ref[:500] + 0.001, rng.uniform(-1.5, 1.5, (500, 3))]).astype(np.float32)
    scan[7] = np.nan
    scan[8, 2] = np.inf
    cache = FrameCache()
    look = table.lookup(scan, grid, cache)
    finite = np.flatnonzero(np.isfinite(scan).all(axis=1))
    keys = table.layout.keys(voxel_coords(scan[finite], grid))
    order = np.argsort(keys, kind="stable")
    np.testing.assert_array_equal(look.rows, finite[order])
    np.testing.assert_array_equal(look.keys, keys[order])
    pos, hit = table.locate(keys[order])
    np.testing.assert_array_equal(look.pos, pos)
    np.testing.assert_array_equal(look.hit, hit)
    assert 7 not in look.rows and 8 not in look.rows and look.hit.sum() >= 400
    assert table.lookup(scan, grid, cache) is look  # same points, same table: shared
    assert table.lookup(scan.astype(np.float64), grid, cache) is look  # equal points in another array: shared
    reused = scan.copy()
    reused[3] += 1.0  # a buffer refilled with another scan is looked up again
    assert not np.array_equal(table.lookup(reused, grid, cache).keys, look.keys)
    look = table.lookup(scan, grid, cache)
    table.insert_sorted(np.array([table.keys[0] - 1]), np.array([len(ref)]))
    again = table.lookup(scan, grid, cache)
    assert again is not look  # the keys changed: positions are recomputed
    np.testing.assert_array_equal(again.pos, np.searchsorted(table.keys, again.keys))
    assert (again.pos != look.pos).mean() > 0.9
    assert table.lookup(scan, grid) is not again  # no cache: computed again
    other = KeyTable(table.layout)
    other.build(voxel_coords(ref, grid), np.arange(len(ref)))
    assert other.lookup(scan, grid, cache) is not again  # another table: computed again
    moved = scan + np.float32(0.01)
    assert table.lookup(moved, grid, cache) is not again  # other points: computed again


def test_sort_helpers_match_numpy_on_both_paths():
    """sort_stable / unique helpers agree with numpy's stable argsort and np.unique, below and above
    the size where torch sorts, on both sides of the small-range (radix) limit (ties keep their
    order: a voxel's rows stay ascending)."""
    from labelprop.geometry import (
        SMALL_RANGE_MIN, TORCH_SORT_MIN, argsort_stable, search_sorted, sort_stable, unique_first_inverse,
        unique_sorted,
    )

    rng = np.random.default_rng(5)
    for n in (0, 7, SMALL_RANGE_MIN - 1, SMALL_RANGE_MIN + 5, TORCH_SORT_MIN - 1, TORCH_SORT_MIN + 1000):
        edge = rng.integers(-7, (1 << 16) - 7, n)  # spans at most 2^16 - 1: the radix path from SMALL_RANGE_MIN
        if n > 1:
            edge[:2] = -7, (1 << 16) - 8
        for values in (rng.integers(-50, 50, n), rng.integers(0, 1 << 60, n), rng.random(n).astype(np.float32),
                       edge, edge + np.where(np.arange(n) == 1, 1, 0), rng.integers(0, 300, n).astype(np.uint16)):
            ref = np.argsort(values, kind="stable")
            ordered, order = sort_stable(values)
            np.testing.assert_array_equal(order, ref)
            np.testing.assert_array_equal(ordered, values[ref])
            np.testing.assert_array_equal(argsort_stable(values), ref)
            u, first, inv = unique_first_inverse(values)
            ru, rfirst, rinv = np.unique(values, return_index=True, return_inverse=True)
            np.testing.assert_array_equal(u, ru)
            np.testing.assert_array_equal(first, rfirst)
            np.testing.assert_array_equal(inv, rinv.reshape(-1))
            np.testing.assert_array_equal(unique_sorted(values), ru)
            if values.dtype == np.int64:  # search_sorted: numpy's left positions, on both paths
                hay = np.sort(values[: n // 2])
                np.testing.assert_array_equal(search_sorted(hay, values), np.searchsorted(hay, values))


def test_cell_label_range_equals_a_reduction_per_cell():
    """CellDirectory.label_range: per cell the smallest non-negative and the largest label (int64 max
    and -1 for a cell without a label), on uniform, mixed and unlabelled cells."""
    from labelprop.geometry import CellDirectory

    rng = np.random.default_rng(12)
    counts = rng.integers(1, 30, 400)
    starts = np.r_[0, np.cumsum(counts)]
    labels = np.repeat(rng.integers(-1, 6, 400), counts)  # uniform cells (some all -1)
    mixed = rng.random(len(labels)) < 0.05
    labels[mixed] = rng.integers(-1, 6, int(mixed.sum()))  # and changes inside some cells
    directory = CellDirectory(np.arange(400, dtype=np.int64), starts.astype(np.int64))
    lmin, lmax = directory.label_range(labels)
    big = np.iinfo(np.int64).max
    for c in range(400):
        lab = labels[starts[c]:starts[c + 1]]
        valid = lab[lab >= 0]
        assert lmax[c] == lab.max()
        assert lmin[c] == (valid.min() if len(valid) else big)
    assert ((lmin != lmax) & (lmax >= 0)).sum() > 20  # the test sees mixed cells


def _split_case():
    """A region-labelled reference with the accumulator's index and queries over it (a few thousand
    queries, so that tests can split them with a lowered parallel_min_queries)."""
    rng = np.random.default_rng(21)
    pts = rng.uniform(-2.0, 2.0, (40000, 3)).astype(np.float32)
    slabs = np.array([ROAD, BUILDING, LS.classes.index("vegetation"), CAR])  # car: dynamic, never propagated
    labels = slabs[np.floor(pts[:, 0] / 0.7).astype(np.int64) % 4]
    labels[rng.uniform(size=len(pts)) < 0.03] = -1
    conf = rng.choice([1.0, 0.8, 0.4], len(pts), p=[.8, .15, .05]).astype(np.float32)
    acc = VoxelWindowAccumulator(num_scans=2)
    acc.insert(pts, labels, conf, 0, np.eye(4))
    q = rng.uniform(-2.2, 2.2, (6000, 3)).astype(np.float32)
    q[::97] = np.nan  # non-finite queries stay unlabelled on both paths
    return acc.reference(), q


def test_worker_processes_give_identical_results():
    """propagator.workers=2: the query side split over a worker process (shared memory) gives the
    same labels and confidences, bit for bit, as one process; the workers are reused from frame to
    frame and stop on close()."""
    ref, q = _split_case()
    single = make().propagate(ref, q)
    p = make(workers=2)
    p.bind(RunContext(label_set=LS, seed=0, frame_cache=FrameCache()))  # as in a pipeline
    p.parallel_min_queries = 1000
    try:
        from labelprop.geometry import lookup_arrays

        table, grid = p._table(ref)
        for _ in range(2):  # the second frame reuses the worker and its shared segments
            p.frame_cache.clear()  # as on a new frame: the worker looks the scan up
            split = p.propagate(ref, q)
            np.testing.assert_array_equal(split.labels, single.labels)
            np.testing.assert_array_equal(split.confidences, single.confidences)
            assert {"lookup", "reference", "share", "wait", "pass2"} <= set(p.step_seconds)
            # the worker's lookup is kept for the frame's other stages (the accumulator's insert)
            kept = table.remembered_lookup(q, grid, p.frame_cache)
            for got, want in zip((kept.rows, kept.keys, kept.pos, kept.hit), lookup_arrays(table.layout, table.keys, q, grid)):
                np.testing.assert_array_equal(got, want)
        again = p.propagate(ref, q)  # the lookup already kept: no worker lookup, same result
        np.testing.assert_array_equal(again.labels, single.labels)
        assert (single.labels >= 0).mean() > 0.5 and len(np.unique(single.labels)) >= 4
        procs = list(p._pool._procs)
        assert procs and all(pr.is_alive() for pr in procs)
    finally:
        p.close()
    assert all(not pr.is_alive() for pr in procs)
    # below the threshold a frame stays in this process (no worker started)
    small = make(workers=2)
    np.testing.assert_array_equal(small.propagate(ref, q[:500]).labels, make().propagate(ref, q[:500]).labels)
    assert small._pool is None


def test_worker_failure_falls_back_to_this_process(monkeypatch, caplog):
    """No shared memory (or a worker that cannot start): one warning, then the frame and every later
    one run in this process, with the same results."""
    import labelprop.builtin.propagator.fast as propagator_module

    ref, q = _split_case()
    single = make().propagate(ref, q)

    class NoSharedMemory(propagator_module.SharedArrays):
        def array(self, name, shape, dtype):
            raise OSError("no space left on device (test)")

    monkeypatch.setattr(propagator_module, "SharedArrays", NoSharedMemory)
    p = make(workers=2)
    p.parallel_min_queries = 1000
    with caplog.at_level("WARNING", logger="labelprop.builtin.propagator.fast"):
        out = p.propagate(ref, q)
    np.testing.assert_array_equal(out.labels, single.labels)
    assert "workers failed" in caplog.text and "running in this process" in caplog.text
    assert p._parallel_failed and p._pool is None
    np.testing.assert_array_equal(p.propagate(ref, q).confidences, single.confidences)


def test_workers_config_and_pickling():
    import os
    import pickle

    with pytest.raises(ConfigError, match="workers"):
        RadiusVotePropagator(workers=-1)
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert RadiusVotePropagator(workers=0).workers == cpus
    ref, q = _split_case()
    p = make(workers=2)
    p.parallel_min_queries = 1000
    try:
        p.propagate(ref, q)
        clone = pickle.loads(pickle.dumps(p))  # a copy (e.g. for a data-loader worker) starts its own pool
        assert clone._pool is None and clone.workers == 2
        np.testing.assert_array_equal(clone.propagate(ref, q).labels, p.propagate(ref, q).labels)
        clone.close()
    finally:
        p.close()


def test_part_rows_cover_every_query_once_in_whole_cell_groups():
    from labelprop.builtin.propagator.parts import PART_BLOCK, part_rows

    rng = np.random.default_rng(8)
    keys = np.sort(rng.integers(0, 1 << 20, 20000))
    sub_bits = 9  # cells of 512 keys: ~10 queries per cell
    for parts in (1, 2, 3):
        rows = [part_rows(keys, sub_bits, p, parts) for p in range(parts)]
        every = np.concatenate(rows)
        assert len(every) == len(keys) and np.array_equal(np.sort(every), np.arange(len(keys)))
        owner = np.empty(len(keys), np.int64)
        for p, r in enumerate(rows):
            assert np.all(np.diff(r) > 0)  # ascending: the keys of a part stay sorted
            owner[r] = p
        cells = keys >> sub_bits
        for c in np.unique(cells)[:: 7]:
            assert len(np.unique(owner[cells == c])) == 1  # a cell's queries are never split
        if parts > 1:  # alternating blocks: every part gets work from all over the key range
            assert all(len(r) > len(keys) / parts / 2 for r in rows)
            assert all(np.ptp(keys[r]) > 0.8 * np.ptp(keys) for r in rows)
    assert PART_BLOCK >= 1
