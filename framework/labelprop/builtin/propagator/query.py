"""The query side of the fast propagator: a frame's (or a part's) queries against the reference in
table order, given the vote's numbers (:class:`QueryRule`), with no stage object, so that the owner
and the worker processes (:mod:`.parts`) run the same code on the same arrays.

Steps, timed by :class:`Laps` (``plan``, ``label_ranges``, ``label_reach``, ``pass1``, ``pass2``): the
queries' cell plan (:func:`~.cells.cell_plan`); with ``confidence="sum"`` the range of voter labels
that may reach each query (:func:`reachable_labels`); pass 1, the queries with a single label in reach
and enough sure votes nearby (:meth:`QueryJob.sure_pass`); pass 2, the full vote of the others over
their 27-cell blocks (:meth:`QueryJob.vote`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from labelprop.builtin.propagator.cells import (
    CellBlock, CellDirectory, CellLabelRanges, CellPlan, LabelBoxes, block_sq_dists, cell_plan, prune_block,
    radius_blocks,
)
from labelprop.geometry import CellLayout, KeyTable, offsets_of
from labelprop.types import Propagation

ADJACENT = ((-1, 0), (-2, 1))
"""Table positions, relative to a query's voxel key, that the first pass reads, in two stages (see
``QueryJob.sure_pass``): the nearest first, the next ones only for the queries still open."""


PRUNE_MIN_ROWS = 3
"""Blocks of at least this many query rows drop their unreachable candidates first (:func:`prune_block`)."""


@dataclass(frozen=True)
class QueryRule:
    """What the query side needs of the vote (:class:`~.vote.RadiusVote`) and the stage's settings:
    ``radius`` (m), ``d_p``, ``min_weight``, ``kernel``, ``confidence``, ``sure_votes`` (votes that
    pass for sure that settle a single-label query), ``max_pairs`` (candidate pairs per block),
    ``num_classes`` and ``is_dynamic`` ``(C + 1,)`` bool (the label set's, ``[-1]`` False). Built by
    :meth:`~.fast.RadiusVotePropagator.query_rule`; small, and sent to the workers with each part."""

    radius: float
    d_p: float
    min_weight: float
    kernel: str
    confidence: str
    sure_votes: int
    max_pairs: int
    num_classes: int
    is_dynamic: np.ndarray


def reachable_labels(rule: QueryRule, table: "TableView", plan: CellPlan, voters: "Voters", q_t: np.ndarray,
                     cell_range) -> tuple:
    """Per query ``(n,)`` int64 the smallest and largest label of the voters that may reach it.

    A group whose 27 cells hold one voter label gives it to all its queries; in the other groups
    each query tests the per-cell, per-label boxes of its 27 cells (:class:`LabelBoxes`) against
    the search radius, a few dozen boxes instead of hundreds of candidates, which proves a
    single label for more queries than the 27-cell test alone. No voter in reach: ``max < 0``."""
    gcount = plan.gcount
    q_min = np.empty(len(plan.order), np.int64)
    q_max = np.empty(len(plan.order), np.int64)
    q_min[plan.order] = np.repeat(plan.label_min, gcount)
    q_max[plan.order] = np.repeat(plan.label_max, gcount)
    mixed = np.flatnonzero((plan.label_max >= 0) & (plan.label_min != plan.label_max))
    if len(mixed):
        directory = table.directory()
        # each box reaches as far as its farthest-reaching voter (the prefilter radii r2, which hold
        # their float32 margin): low-confidence voters reach less than the radius
        boxes = LabelBoxes.of(directory, voters.xyz_t, voters.voter_labels, cell_range,
                              cells=plan.cells_of(mixed, len(directory.cell_keys)),
                              reach2=None if voters.full_reach else voters.r2)
        # the reach of any vote (the prefilter radii are capped at radius^2), with a float32 margin
        reach = rule.radius * rule.radius * (1 + 1e-4) + 1e-6
        rows, lmin, lmax = boxes.reachable_range(plan, mixed, q_t, reach)
        q_min[rows], q_max[rows] = lmin, lmax
    return q_min, q_max


def solve_queries(rule: QueryRule, table: "TableView", grid: float, queries: np.ndarray,
                  keys: np.ndarray, pos: np.ndarray, rows: np.ndarray, voters: "Voters", out: Propagation,
                  lap: "Laps", ranges: Optional[CellLabelRanges] = None) -> None:
    """The query side of a frame for ``queries`` ``(n, 3)`` float32 in voxel-key order (whole groups:
    all the queries of a cell or none): the cell plan, the label ranges and reach, then both passes.
    ``keys``, ``pos`` ``(n,)`` int64: their voxel keys and table positions; ``rows`` ``(n,)`` int64
    their rows in the scan, where ``out`` receives their labels and confidences. ``ranges``: the
    voters' per-cell label ranges when already computed (a split frame computes them once)."""
    q_t = queries.T.copy()
    plan = cell_plan(table, grid, queries, rule.radius, sorted_keys=keys)
    lap("plan")
    q_min = q_max = None
    if rule.confidence == "sum":
        if ranges is None:
            ranges = CellLabelRanges.of(table.directory(), voters.voter_labels)
        plan = plan.with_labels(table, voters.voter_labels, ranges)
        lap("label_ranges")
        q_min, q_max = reachable_labels(rule, table, plan, voters, q_t, ranges.cell_range)
        lap("label_reach")
    QueryJob(rule, table, grid, queries, q_t, rows, voters, out, np.zeros(len(rows), bool), pos, q_min, q_max).run(plan, lap)


@dataclass
class TableView:
    """What the query side reads of a :class:`KeyTable`: its layout, cell directory and size (so that
    workers need only the directory, not the table's keys and slots)."""

    layout: "CellLayout"
    _directory: "CellDirectory"
    size: int

    @staticmethod
    def of(table: KeyTable) -> "TableView":
        return TableView(table.layout, table.directory(), len(table))

    def directory(self) -> "CellDirectory":
        return self._directory

    def __len__(self) -> int:
        return self.size


class Laps:
    """Wall time of consecutive steps: ``lap(name)`` adds the seconds since the previous lap to
    ``seconds[name]`` (the propagator's :attr:`~.fast.RadiusVotePropagator.step_seconds`)."""

    def __init__(self, seconds: dict) -> None:
        self.seconds = seconds
        self.last = time.perf_counter()

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        self.seconds[name] = self.seconds.get(name, 0.0) + now - self.last
        self.last = now


@dataclass
class Voters:
    """The reference in table order (see ``_sorted_reference``).

    ``xyz_t (3, M) float32``; ``r2 (M,) float32``: per-point prefilter radius, the
    squared distance beyond which its vote cannot pass ``min_weight``, padded by a
    rounding margin and capped at the search radius (-1 for points that cannot
    vote: unknown label, ``c <= min_weight``); ``r2_in (M,) float32``: the squared
    distance within which its vote passes for sure (-1 likewise); ``voter_labels (M,)
    int64`` (-1 where invalid); ``conf (M,) float32``. ``full_reach``: most voters have confidence 1
    and reach the whole radius (the oracle's labels, sure votes): then the label boxes' own reach
    (``reach2``) proves nothing the radius does not, and is left out.
    """

    xyz_t: np.ndarray
    r2: np.ndarray
    r2_in: np.ndarray
    voter_labels: np.ndarray
    conf: np.ndarray
    full_reach: bool = False


@dataclass
class QueryJob:
    """One frame's vote: pass 1 (:meth:`sure_pass`) then pass 2 (:meth:`vote`) over a :class:`CellPlan`."""

    rule: QueryRule
    table: TableView
    grid: float
    queries: np.ndarray  # (n, 3) float32 finite query points
    q_t: np.ndarray  # (3, n) float32
    rows_f: np.ndarray  # (n,) int64 their rows in the scan
    voters: Voters
    out: Propagation
    done: np.ndarray  # (n,) bool, resolved by a shortcut
    q_pos: np.ndarray  # (n,) int64 searchsorted position of each query's voxel key in the table
    q_min: Optional[np.ndarray] = None  # (n,) int64 label range of the voters in reach (confidence="sum")
    q_max: Optional[np.ndarray] = None

    def run(self, plan: CellPlan, lap: "Laps") -> None:
        p = self.rule
        if self.q_max is not None:
            self.done |= self.q_max < 0  # no voter in reach: stays unlabelled, as the full vote leaves it
            self.sure_pass(plan)
            # the same queries' indices (rows stay valid for rows_f and q_t); the vote reads the queries'
            # label ranges, not the blocks': only the candidate columns are kept
            plan = plan.subset(~self.done, only=("col_lo", "col_cnt"))
            lap("pass1")
        for block in radius_blocks(self.table, self.grid, self.queries, p.radius, p.max_pairs, plan=plan):
            self.vote(block)
        lap("pass2")

    def sure_pass(self, plan: CellPlan) -> None:
        """Pass 1, for the queries whose voters in reach all carry one label L ("uniform"): one with
        ``sure_votes`` sure votes (d^2 <= r2_in) is labelled L with confidence min(sum, 1) = 1, whatever
        the other voters add. The candidates are the table entries next to the query's voxel key
        (``ADJACENT``): in key order these are its own voxel and the voxels above, below or beside it
        in its cell, a few cm away: on a dense reference these decide most uniform queries. On a
        sparse one (a few scans, far from the sensor) many stay open, so the rest then read their
        whole own cell, and only those still open go to :meth:`vote`."""
        m = len(self.table)
        rows = np.flatnonzero((self.q_min == self.q_max) & ~self.done)
        if not len(rows) or not m:
            return
        xyz_t, r2_in = self.voters.xyz_t, self.voters.r2_in
        sure = np.zeros(len(rows), np.int32)
        for stage in ADJACENT:  # the nearest entries first; later ones only for the queries still open
            pos = self.q_pos[rows]
            q = [np.take(self.q_t[ax], rows, mode="clip") for ax in range(3)]
            for off in stage:
                at = pos + off
                inside = (at >= 0) & (at < m)
                np.clip(at, 0, m - 1, out=at)
                d2 = None
                for ax in range(3):  # the same float32 operations as block_sq_dists
                    diff = np.take(xyz_t[ax], at, mode="clip") - q[ax]
                    diff *= diff
                    d2 = diff if d2 is None else d2 + diff
                sure += inside & (d2 <= np.take(r2_in, at, mode="clip"))
            decided = sure >= self.rule.sure_votes
            # positions, not boolean masks: numpy compresses by a scattered mask several times slower
            settled, still = np.take(rows, np.flatnonzero(decided)), np.flatnonzero(~decided)
            self.settle_uniform(settled)
            self.done[settled] = True
            rows, sure = np.take(rows, still), np.take(sure, still)
            if not len(rows):
                return
        # a sparse reference (few scans, far from the sensor) often has no close neighbours in key order:
        # the rest try their whole own cell before the 27-cell blocks of pass 2
        active = np.zeros(len(self.done), bool)
        active[rows] = True
        p = self.rule
        for block in radius_blocks(self.table, self.grid, self.queries, p.radius, p.max_pairs,
                                   plan=plan.subset(active).own_cells(self.table)):
            d2 = block_sq_dists(block, self.q_t, np.take(xyz_t, block.cand, axis=1, mode="clip"))
            resolved = self.resolve_uniform(block, d2, np.ones(block.rows.shape, bool))
            self.done[block.rows[resolved]] = True

    def settle_uniform(self, rows: np.ndarray) -> None:
        """Label uniform queries ``rows`` ``(r,)`` int64 with their single label in reach (-1 when dynamic),
        confidence 1."""
        lab = np.take(self.q_max, rows)
        ok = np.flatnonzero(~np.take(self.rule.is_dynamic, lab))
        sel = np.take(self.rows_f, np.take(rows, ok))
        self.out.labels[sel] = np.take(lab, ok)
        self.out.confidences[sel] = 1.0

    def resolve_uniform(self, block: CellBlock, d2: np.ndarray, uniform: np.ndarray) -> np.ndarray:
        """The uniform-label shortcut on a block: ``(k, s)`` bool, the rows of the block set in
        ``uniform`` ``(k, s)`` with at least ``sure_votes`` sure votes (d^2 <= r2_in) among the block's
        candidates (``d2`` ``(k, Cn)``), settled by :meth:`settle_uniform`. Sub-groups without candidates
        (all pruned) have no sure vote."""
        filled = block.counts > 0
        sure = np.zeros(block.rows.shape, np.int32)
        if filled.any():  # reduceat over the non-empty segments only (an empty one would read its neighbour)
            sure[:, filled] = np.add.reduceat(d2 <= np.take(self.voters.r2_in, block.cand, mode="clip")[None, :],
                                              offsets_of(block.counts)[filled], axis=1, dtype=np.int32)
        resolved = uniform & (sure >= self.rule.sure_votes)
        self.settle_uniform(block.rows[resolved])
        return resolved

    def vote(self, block: CellBlock) -> None:
        """The full vote over a block's 27-cell candidates."""
        p, v, out = self.rule, self.voters, self.out
        C = p.num_classes
        dynamic = p.is_dynamic
        neg_scale = np.float32(-1.0 / (p.d_p * p.d_p))
        kernel = np.exp if p.kernel == "exp" else np.exp2
        mw = np.float32(p.min_weight)
        # most candidates of the 27 cells reach no query of their sub-group (58 % with the oracle's full
        # radii, 80 % with a network's smaller ones): drop them before the (k, Cn) distances, where
        # the k rows cost more than the pruning's ~7 passes per axis
        cand_t = np.take(v.xyz_t, block.cand, axis=1, mode="clip")
        r2_c = np.take(v.r2, block.cand, mode="clip")
        if block.rows.shape[0] >= PRUNE_MIN_ROWS:
            block, cand_t, r2_c = prune_block(block, self.q_t, cand_t, r2_c)
        cand = block.cand
        d2 = block_sq_dists(block, self.q_t, cand_t)  # (k, Cn)
        conf_c = np.take(v.conf, cand, mode="clip")
        # (Cn,) sub-group * C + label; candidates that cannot vote (label -1) have r2 < 0 and are never read
        code_c = block.owner(C)
        code_c += np.take(v.voter_labels, cand, mode="clip")
        k, s = block.rows.shape
        nc = k * s
        resolved = None
        if self.q_max is not None:
            # rows whose voters in reach all carry one label L and that have enough sure votes among all
            # their candidates need no weights: the label is L and the clipped summed weight is 1
            uniform = self.q_min[block.rows] == self.q_max[block.rows]  # (k, s)
            if uniform.any():
                resolved = self.resolve_uniform(block, d2, uniform)
                if not resolved.any():
                    resolved = None
        sums = np.zeros((k, s, C), np.float64)
        csum = np.zeros((k, s, C), np.float64) if p.confidence == "mean" else None
        cnt = np.zeros((k, s, C), np.int64) if p.confidence == "mean" else None
        for j in range(k):  # row j of the block: its bins are sums[j] (sub-group, label)
            if resolved is None:
                cc = np.flatnonzero(d2[j] <= r2_c)
            elif resolved[j].all():
                continue
            else:
                open_c = np.repeat(~resolved[j], block.counts)  # candidates of unresolved sub-groups
                cc = np.flatnonzero((d2[j] <= r2_c) & open_c)
            if not len(cc):
                continue
            # the same float32 operations as weights(): conf * K(-(d2 / d_p^2))
            w = np.take(d2[j], cc, mode="clip")
            np.multiply(w, neg_scale, out=w)
            kernel(w, out=w)
            cj = np.take(conf_c, cc, mode="clip")
            np.multiply(cj, w, out=w)
            idx = np.take(code_c, cc, mode="clip")
            keep = w > mw
            if not keep.all():
                idx, w, cj = idx[keep], w[keep], cj[keep]
            sums[j] = np.bincount(idx, weights=w, minlength=s * C).reshape(s, C)
            if csum is not None:
                csum[j] = np.bincount(idx, weights=cj, minlength=s * C).reshape(s, C)
                cnt[j] = np.bincount(idx, minlength=s * C).reshape(s, C)
        sums = sums.reshape(nc, C)
        best = sums.argmax(axis=1)
        pick = np.arange(nc), best
        best_w = sums[pick]
        good = (best_w > 0) & ~dynamic[best]
        if p.confidence == "sum":
            cval = np.minimum(best_w, 1.0)
        else:
            csum_b = csum.reshape(nc, C)[pick]
            cnt_b = cnt.reshape(nc, C)[pick]
            cval = np.where(cnt_b > 0, csum_b / np.maximum(cnt_b, 1), 0.0)
        sel = self.rows_f[block.rows.ravel()[good]]
        out.labels[sel] = best[good]
        out.confidences[sel] = cval[good].astype(np.float32)
