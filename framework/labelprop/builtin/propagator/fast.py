"""Propagator ``radius_vote``: the paper's vote (:mod:`.vote`), fast and exact.

It gives the labels of :class:`~labelprop.builtin.propagator.reference.RadiusVoteReference`
(the plain version the tests compare it against), and equal confidences up to float64 summation order.

How: the reference is read in the order of a key table of cells at least the vote radius wide
(the accumulator's, :class:`~labelprop.types.SpatialIndex`, or a one-off one); each voter gets a prefilter
radius ``d^2 < d_p^2 ln(c_i / min_weight)`` (widened by a rounding margin; the exact float32 test
``w > min_weight`` decides). With ``confidence="sum"`` each query first gets the range of voter labels
that may reach it: its group's 27-cell label range, or, where that holds several labels, the per-cell,
per-label boxes within their own voters' reach (:class:`~.cells.LabelBoxes`). A first pass then resolves the
queries with a single label ``L`` in reach and ``ceil(1 / min_weight)`` votes that pass for sure among
the 4 table entries next to their voxel key: their result is ``L`` with confidence ``min(sum, 1) = 1``,
exactly what the full vote gives (no voter in reach: unlabelled, as the vote leaves it). The other
queries go through the full 27-cell blocks (:func:`~.cells.radius_blocks`), whose candidates out of reach
of their sub-group's bounding box are dropped first (:func:`~.cells.prune_block`), and a per-row
``bincount`` vote. With ``workers > 1`` a frame is split over processes (:mod:`.parts`).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Dict, Optional

import numpy as np

from labelprop.builtin.propagator.cells import (
    CellBlock, CellDirectory, CellLabelRanges, CellPlan, LabelBoxes, block_sq_dists, cell_plan, prune_block,
    radius_blocks,
)
from labelprop.builtin.propagator.vote import RadiusVote
from labelprop.errors import ConfigError
from labelprop.geometry import CellLayout, KeyTable, offsets_of, take_rows, voxel_coords
from labelprop.registry import register
from labelprop.types import Propagation, ReferenceCloud
from labelprop.builtin.propagator.parts import propagate_parts, usable_cpus
from labelprop.workers import SharedArrays, WorkerError, WorkerPool

log = logging.getLogger(__name__)

ADJACENT = ((-1, 0), (-2, 1))
"""Table positions, relative to a query's voxel key, that the first pass reads, in two stages (see
``_Job.sure_pass``): the nearest first, the next ones only for the queries still open."""


PRUNE_MIN_ROWS = 3
"""Blocks of at least this many query rows drop their unreachable candidates first (:func:`prune_block`)."""


@register("propagator", "radius_vote")
class RadiusVotePropagator(RadiusVote):
    """Args:
    d_p, min_weight, kernel, confidence: the vote rule (:class:`~.vote.RadiusVote`).
    search_voxel: the paper's hash voxel (0.8 m). The search is exact for any
        value; it is the *largest* cell the index uses: cells are the vote radius
        rounded up to the reference grid, capped at ``search_voxel``,
        unless ``hash_cell="search_voxel"``.
    hash_cell: ``radius`` (cells of the radius) or ``search_voxel`` (cells of
        exactly ``search_voxel``, all 27 neighbours visited; slower, same result).
    max_pairs: candidate pairs per processing chunk (bounds memory).
    workers: processes sharing each frame (:mod:`.parts`), the reference and the scan in shared
        memory: 1 (default) runs everything in this process, ``n > 1`` adds ``n - 1`` worker
        processes, 0 one process per CPU. Results are identical. Frames of fewer than
        ``parallel_min_queries`` queries stay in this process. Workers are spawned, so a script
        that uses them needs the usual ``if __name__ == "__main__":`` guard.

    After each call, ``step_seconds`` holds the wall time of its steps (``lookup``: the scan's
    voxel keys and table positions; ``reference``, ``plan``, ``label_ranges``, ``label_reach``,
    ``pass1``, ``pass2``; with workers also ``share``, ``wait`` and ``collect``, see :mod:`.parts`);
    ``labelprop-bench`` reports their medians.
    """

    parallel_min_queries = 20_000
    """Frames with fewer finite queries are not split over the workers (the hand-over would dominate)."""

    def __init__(
        self,
        d_p: float = 0.3,
        search_voxel: float = 0.8,
        min_weight: float = 0.5,
        kernel: str = "exp",
        confidence: str = "sum",
        hash_cell: str = "radius",
        max_pairs: int = 2_000_000,
        workers: int = 1,
    ) -> None:
        super().__init__(d_p=d_p, min_weight=min_weight, kernel=kernel, confidence=confidence)
        if not search_voxel > 0:
            raise ConfigError(f"propagator.search_voxel={search_voxel}: must be > 0 (metres)")
        if hash_cell not in ("radius", "search_voxel"):
            raise ConfigError(f"propagator.hash_cell={hash_cell!r}: choose 'radius' or 'search_voxel'")
        if int(workers) < 0:
            raise ConfigError(f"propagator.workers={workers}: use 1 (this process), n > 1 processes, or 0 (one per CPU)")
        self.search_voxel = float(search_voxel)
        self.hash_cell = hash_cell
        self.max_pairs = int(max_pairs)
        self.workers = int(workers) if int(workers) > 0 else usable_cpus()
        self._pool: Optional[WorkerPool] = None
        self._shared: Optional[SharedArrays] = None
        self._parallel_failed = False
        self.sure_votes = max(1, math.ceil(1.0 / self.min_weight - 1e-9))  # this many sure votes: sum > 1
        self.step_seconds: dict = {}
        if self.radius > self.search_voxel:
            raise ConfigError(
                f"propagator: vote radius {self.radius:.3f} m (from d_p={d_p}, min_weight={min_weight}) exceeds "
                f"search_voxel={search_voxel}; raise search_voxel"
            )

    def index_cell(self) -> float:
        """The cell (m) of the table :meth:`propagate` reads: the vote radius (capped at
        ``search_voxel``), or ``search_voxel`` with ``hash_cell="search_voxel"``."""
        return self.search_voxel if self.hash_cell == "search_voxel" else min(self.search_voxel, self.radius)

    def _table(self, reference: ReferenceCloud):
        """(KeyTable, grid) over the reference rows: from the reference's spatial index, or a one-off
        one (a sort of the whole reference)."""
        index = reference.index
        if index is not None:
            cell = self.search_voxel if self.hash_cell == "search_voxel" else min(
                self.search_voxel, max(self.radius, index.grid)
            )
            k = index.cells_for([cell] * 3)
            table = index.table(k)
            if len(table) == len(reference):
                return table, index.grid
            self.warn_once(log, "index", "propagator: the reference's index has %d entries for %d points; "
                           "sorting the whole reference instead", len(table), len(reference))
        else:
            self.warn_once(log, "index", "propagator: the reference carries no spatial index "
                           "(ReferenceCloud.index); every frame sorts the whole reference (slower, same labels)")
        # no incremental index: one table for this frame (a sort of the whole reference)
        cell = self.search_voxel if self.hash_cell == "search_voxel" else max(self.radius, 1e-3)
        cell = min(cell, self.search_voxel)
        table = KeyTable(CellLayout((1, 1, 1)))
        table.build(voxel_coords(reference.points, cell), np.arange(len(reference), dtype=np.int64))
        return table, cell

    def _radii(self, conf: np.ndarray) -> tuple:
        """Per-voter prefilter radii ``(r2, r2_in)`` ``(p,)`` float32 from confidences ``(p,)`` float32
        (see :class:`_Voters`), in place, one pass per operation."""
        mw = np.float32(self.min_weight)
        # the same float32 operations as ratio = max(c, mw) / mw; base = log(ratio) d_p^2; ...
        base = np.maximum(conf, mw)
        base /= mw  # float32: its rounding (~1e-7) is far inside the margins below
        (np.log if self.kernel == "exp" else np.log2)(base, out=base)
        base *= np.float32(self.d_p * self.d_p)
        r2_full = np.float32(self.radius * self.radius)
        # w = c K(d) > min_weight  <=>  d^2 < d_p^2 log(c / min_weight); the margin (relative 1e-4,
        # absolute 1e-6 m^2) covers float32 rounding of w, the exact test w > min_weight follows
        r2 = base * np.float32(1 + 1e-4)
        r2 += np.float32(1e-6)
        np.minimum(r2, r2_full, out=r2)
        # inside r2_in a vote passes for sure: w >= min_weight * (1 + 1e-5) before float32 rounding (~3e-7)
        r2_in = base
        r2_in *= np.float32(1 - 1e-4)
        r2_in -= np.float32(1e-6)
        np.minimum(r2_in, r2_full * np.float32(1 - 1e-6), out=r2_in)
        return r2, r2_in

    def _sorted_reference(self, table: KeyTable, reference: ReferenceCloud, num_classes: int,
                          shared: Optional[SharedArrays] = None) -> "_Voters":
        """Reference attributes in table order (so that a block's candidates, runs of consecutive
        table positions, are read sequentially): the reference's own arrays when its rows follow the
        table (:attr:`KeyTable.ordered`, the accumulator's), else one gather per frame; into
        ``shared`` arrays when workers read them too."""
        m = len(table)

        def alloc(name, shape, dtype):
            return np.empty(shape, dtype) if shared is None else shared.array(name, shape, dtype)

        pts = np.asarray(reference.points, np.float32)
        labels = np.asarray(reference.labels, np.int64)
        confidences = np.asarray(reference.confidences, np.float32)
        xyz = alloc("xyz_t", (3, m), np.float32)
        if table.ordered:
            xyz[:] = pts.T  # the (3, M) rows the query side reads per axis: one transposed copy
            lab, conf = labels, confidences  # read only (a copy below if some cannot vote)
            if shared is not None:
                lab, conf = shared.put("voter_labels", labels), shared.put("conf", confidences)
        else:
            slots = table.slots
            for ax in range(3):  # straight into (3, M) rows: no (M, 3) gather and transposed copy
                np.take(pts[:, ax], slots, out=xyz[ax], mode="clip")
            lab = alloc("voter_labels", (m,), np.int64)
            np.take(labels, slots, out=lab, mode="clip")
            conf = alloc("conf", (m,), np.float32)
            np.take(confidences, slots, out=conf, mode="clip")
        # most voters have confidence 1 (ground truth; labels settled by a sure vote): their radii are two
        # constants, and only the others go through the per-voter formula (same operations, same values)
        sure_conf = conf == np.float32(1.0)
        other = np.flatnonzero(~sure_conf) if np.count_nonzero(sure_conf) * 2 > len(conf) else None
        r2, r2_in = alloc("r2", (m,), np.float32), alloc("r2_in", (m,), np.float32)
        if other is None:
            r2[:], r2_in[:] = self._radii(conf)
        else:
            r2_one, r2_in_one = self._radii(np.ones(64, np.float32))
            r2.fill(r2_one[0])
            r2_in.fill(r2_in_one[0])
            if len(other):
                r2[other], r2_in[other] = self._radii(conf[other])
        # unknown or out-of-set labels (negative ones wrap to huge unsigned values: one test), and
        # confidences that cannot pass min_weight, cannot vote
        invalid = lab.view(np.uint64) >= np.uint64(num_classes)
        mw = np.float32(self.min_weight)
        if other is None:
            invalid |= conf <= mw
        elif len(other):
            invalid[other[conf[other] <= mw]] = True  # confidence-1 voters pass min_weight < 1
        bad = np.flatnonzero(invalid)  # usually few (none in the oracle); half the points of sparse real scans
        r2[bad] = -1.0
        r2_in[bad] = -1.0
        if len(bad) and lab is labels:
            lab = labels.copy()  # never the reference's own labels
        lab[bad] = -1
        return _Voters(xyz, r2, r2_in, lab, conf, full_reach=other is not None)

    def propagate(self, reference: ReferenceCloud, points: np.ndarray) -> Propagation:
        """``points`` ``(N, 3)`` float32 world frame -> labels ``(N,)`` int64, confidences ``(N,)`` float32.

        Exact: the voters of a point are exactly the reference points with
        ``|p_i - p_j| <= radius`` and ``w = c_i K(d) > min_weight`` (float32 ``w``
        as :meth:`weights` computes it); per-class sums accumulate in float64.
        """
        points = np.asarray(points, np.float32).reshape(-1, 3)
        n = len(points)
        out = Propagation.unlabelled(n)
        self.step_seconds = {}
        if n == 0 or len(reference) == 0 or self.radius <= 0:
            return out
        lap = _Laps(self.step_seconds)
        C = self.context.label_set.num_classes
        table, grid = self._table(reference)
        parts = self.workers if (self.workers > 1 and n >= self.parallel_min_queries
                                 and not self._parallel_failed) else 1
        if parts > 1:
            try:
                return propagate_parts(self, table, grid, reference, points, out, parts, lap)
            except (OSError, RuntimeError) as err:  # no shared memory; a worker that cannot start, died or raised
                lines = [line.strip() for line in str(err).splitlines() if line.strip()] or [type(err).__name__]
                # a worker's traceback ends with its exception; other errors say it first
                log.warning("propagator: %d workers failed (%s); running in this process from now on",
                            parts, lines[-1] if isinstance(err, WorkerError) else lines[0])
                self._parallel_failed = True
                self.close()
                out = Propagation.unlabelled(n)
                self.step_seconds = {}
                lap = _Laps(self.step_seconds)
        lookup = table.lookup(points, grid, cache=self.frame_cache)  # the finite points in voxel-key order, with table positions
        rows_f = lookup.rows
        lap("lookup")
        if not len(rows_f):
            return out
        voters = self._sorted_reference(table, reference, C)
        lap("reference")
        queries = take_rows(points, rows_f)
        solve_queries(self, _TableView.of(table), grid, queries, lookup.keys, lookup.pos, rows_f, voters, out, lap)
        return out

    def worker_cpu_seconds(self) -> float:
        """CPU seconds the worker processes have used so far (0 without workers; see
        :meth:`labelprop.workers.WorkerPool.cpu_seconds`)."""
        return self._pool.cpu_seconds() if self._pool is not None else 0.0

    def close(self) -> None:
        """Stop the worker processes and free the shared memory (also done when the stage is collected)."""
        if self._pool is not None:
            self._pool.close()
        if self._shared is not None:
            self._shared.close()
        self._pool = self._shared = None

    def __getstate__(self) -> Dict:
        state = dict(self.__dict__)
        state.update(_pool=None, _shared=None)  # processes and segments stay with their owner
        return state

    def _reachable_labels(self, table: KeyTable, plan: CellPlan, voters: "_Voters", q_t: np.ndarray,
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
            reach = self.radius * self.radius * (1 + 1e-4) + 1e-6
            rows, lmin, lmax = boxes.reachable_range(plan, mixed, q_t, reach)
            q_min[rows], q_max[rows] = lmin, lmax
        return q_min, q_max


def solve_queries(prop: RadiusVotePropagator, table: "_TableView", grid: float, queries: np.ndarray,
                  keys: np.ndarray, pos: np.ndarray, rows: np.ndarray, voters: "_Voters", out: Propagation,
                  lap: "_Laps", ranges: Optional[CellLabelRanges] = None) -> None:
    """The query side of a frame for ``queries`` ``(n, 3)`` float32 in voxel-key order (whole groups:
    all the queries of a cell or none): the cell plan, the label ranges and reach, then both passes.
    ``keys``, ``pos`` ``(n,)`` int64: their voxel keys and table positions; ``rows`` ``(n,)`` int64
    their rows in the scan, where ``out`` receives their labels and confidences. ``ranges``: the
    voters' per-cell label ranges when already computed (a split frame computes them once)."""
    q_t = queries.T.copy()
    plan = cell_plan(table, grid, queries, prop.radius, sorted_keys=keys)
    lap("plan")
    q_min = q_max = None
    if prop.confidence == "sum":
        if ranges is None:
            ranges = CellLabelRanges.of(table.directory(), voters.voter_labels)
        plan = plan.with_labels(table, voters.voter_labels, ranges)
        lap("label_ranges")
        q_min, q_max = prop._reachable_labels(table, plan, voters, q_t, ranges.cell_range)
        lap("label_reach")
    _Job(prop, table, grid, queries, q_t, rows, voters, out, np.zeros(len(rows), bool), pos, q_min, q_max).run(plan, lap)


@dataclass
class _TableView:
    """What the query side reads of a :class:`KeyTable`: its layout, cell directory and size (so that
    workers need only the directory, not the table's keys and slots)."""

    layout: "CellLayout"
    _directory: "CellDirectory"
    size: int

    @staticmethod
    def of(table: KeyTable) -> "_TableView":
        return _TableView(table.layout, table.directory(), len(table))

    def directory(self) -> "CellDirectory":
        return self._directory

    def __len__(self) -> int:
        return self.size


class _Laps:
    """Wall time of consecutive steps: ``lap(name)`` adds the seconds since the previous lap to
    ``seconds[name]`` (the propagator's :attr:`RadiusVotePropagator.step_seconds`)."""

    def __init__(self, seconds: dict) -> None:
        self.seconds = seconds
        self.last = time.perf_counter()

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        self.seconds[name] = self.seconds.get(name, 0.0) + now - self.last
        self.last = now


@dataclass
class _Voters:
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
class _Job:
    """One frame's vote: pass 1 (:meth:`sure_pass`) then pass 2 (:meth:`vote`) over a :class:`CellPlan`."""

    prop: RadiusVotePropagator
    table: KeyTable
    grid: float
    queries: np.ndarray  # (n, 3) float32 finite query points
    q_t: np.ndarray  # (3, n) float32
    rows_f: np.ndarray  # (n,) int64 their rows in the scan
    voters: _Voters
    out: Propagation
    done: np.ndarray  # (n,) bool, resolved by a shortcut
    q_pos: np.ndarray  # (n,) int64 searchsorted position of each query's voxel key in the table
    q_min: Optional[np.ndarray] = None  # (n,) int64 label range of the voters in reach (confidence="sum")
    q_max: Optional[np.ndarray] = None

    def run(self, plan: CellPlan, lap: "_Laps") -> None:
        p = self.prop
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
            decided = sure >= self.prop.sure_votes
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
        p = self.prop
        for block in radius_blocks(self.table, self.grid, self.queries, p.radius, p.max_pairs,
                                   plan=plan.subset(active).own_cells(self.table)):
            d2 = block_sq_dists(block, self.q_t, np.take(xyz_t, block.cand, axis=1, mode="clip"))
            resolved = self.resolve_uniform(block, d2, np.ones(block.rows.shape, bool))
            self.done[block.rows[resolved]] = True

    def settle_uniform(self, rows: np.ndarray) -> None:
        """Label uniform queries ``rows`` ``(r,)`` int64 with their single label in reach (-1 when dynamic),
        confidence 1."""
        lab = np.take(self.q_max, rows)
        ok = np.flatnonzero(~np.take(self.prop.context.label_set.is_dynamic, lab))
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
        resolved = uniform & (sure >= self.prop.sure_votes)
        self.settle_uniform(block.rows[resolved])
        return resolved

    def vote(self, block: CellBlock) -> None:
        """The full vote over a block's 27-cell candidates."""
        p, v, out = self.prop, self.voters, self.out
        C = p.context.label_set.num_classes
        dynamic = p.context.label_set.is_dynamic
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
