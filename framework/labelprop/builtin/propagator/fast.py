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
``bincount`` vote. This module prepares the reference (table, voter radii) and hands the queries to
the query side (:mod:`.query`), in this process or, with ``workers > 1``, split over processes
(:mod:`.parts`).
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from typing import Dict, Optional

import numpy as np

from labelprop.builtin.propagator.parts import share_cells, solve_part, sorted_keys_part, usable_cpus
from labelprop.builtin.propagator.query import Laps, QueryRule, TableView, Voters, solve_queries
from labelprop.builtin.propagator.vote import RadiusVote
from labelprop.errors import ConfigError
from labelprop.geometry import CellLayout, KeyTable, take_rows, voxel_coords
from labelprop.registry import register
from labelprop.types import Propagation, ReferenceCloud
from labelprop.workers import SharedArrays, WorkerError, WorkerPool, one_torch_thread

log = logging.getLogger(__name__)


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
    ``pass1``, ``pass2``; with workers also ``share``, ``wait`` and ``collect``, see :meth:`_propagate_parts`);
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
        (see :class:`~.query.Voters`), in place, one pass per operation."""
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
                          shared: Optional[SharedArrays] = None) -> "Voters":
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
        return Voters(xyz, r2, r2_in, lab, conf, full_reach=other is not None)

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
        lap = Laps(self.step_seconds)
        C = self.context.label_set.num_classes
        table, grid = self._table(reference)
        parts = self.workers if (self.workers > 1 and n >= self.parallel_min_queries
                                 and not self._parallel_failed) else 1
        if parts > 1:
            try:
                return self._propagate_parts(table, grid, reference, points, out, parts, lap)
            except (OSError, RuntimeError) as err:  # no shared memory; a worker that cannot start, died or raised
                lines = [line.strip() for line in str(err).splitlines() if line.strip()] or [type(err).__name__]
                # a worker's traceback ends with its exception; other errors say it first
                log.warning("propagator: %d workers failed (%s); running in this process from now on",
                            parts, lines[-1] if isinstance(err, WorkerError) else lines[0])
                self._parallel_failed = True
                self.close()
                out = Propagation.unlabelled(n)
                self.step_seconds = {}
                lap = Laps(self.step_seconds)
        lookup = table.lookup(points, grid, cache=self.frame_cache)  # the finite points in voxel-key order, with table positions
        rows_f = lookup.rows
        lap("lookup")
        if not len(rows_f):
            return out
        voters = self._sorted_reference(table, reference, C)
        lap("reference")
        queries = take_rows(points, rows_f)
        solve_queries(self.query_rule(), TableView.of(table), grid, queries, lookup.keys, lookup.pos, rows_f, voters,
                      out, lap)
        return out

    def query_rule(self) -> QueryRule:
        """The vote's numbers the query side reads (:class:`~.query.QueryRule`), with the bound label set's."""
        ls = self.context.label_set
        return QueryRule(radius=self.radius, d_p=self.d_p, min_weight=self.min_weight, kernel=self.kernel,
                         confidence=self.confidence, sure_votes=self.sure_votes, max_pairs=self.max_pairs,
                         num_classes=ls.num_classes, is_dynamic=np.asarray(ls.is_dynamic, bool))

    def _propagate_parts(self, table: KeyTable, grid: float, reference: ReferenceCloud, points: np.ndarray,
                         out: Propagation, parts: int, lap: Laps) -> Propagation:
        """The frame over ``parts`` processes, all reading its arrays from shared memory (:mod:`.parts`).
        A worker sorts the scan by voxel key (:func:`~.parts.sorted_keys_part`) while this process
        shares the table's keys, the reference, the cell directory and the label ranges; then this one
        does part 0 of the query side, the workers the others (:func:`~.parts.solve_part`), each
        finding its queries' table positions and writing its results into shared memory. The whole
        lookup is then kept for the accumulator's insert. Steps timed besides the query side's:
        ``lookup`` (the hand-over of the scan and what is left to wait of its sort), ``share`` (the
        output arrays), ``wait`` (for the workers after this one's part), ``collect`` (the results back)."""
        if self._shared is None:
            self._shared = SharedArrays()
            self._pool = WorkerPool(self.workers - 1)
        sh = self._shared
        with one_torch_thread():  # one core per process while both run
            m = len(table)
            sh.array("cell_keys", (m,), np.int64)  # sized for the most cells: the used length comes back
            sh.array("starts", (m + 1,), np.int64)
            for name, dtype in (("lk_rows", np.int64), ("lk_keys", np.int64), ("lk_pos", np.int64), ("lk_hit", bool)):
                sh.array(name, (len(points),), dtype)  # the scan's lookup, which every part reads
            lookup = table.remembered_lookup(points, grid, self.frame_cache)
            pending = contextlib.nullcontext()  # looked up before on this table (by this process)
            located = lookup is not None  # else each part finds its own queries' table positions
            if not located:
                sh.put("points", points)  # the worker's keys read them, then every part its queries
                pending = self._pool.run(sorted_keys_part, sh, 2, layout=table.layout.k, grid=grid)
                lap("lookup")  # the lookup's share of the frame: handing the scan over, then waiting
            with pending:
                if not located:
                    sh.put("table_keys", table.keys)
                voters = self._sorted_reference(table, reference, self.context.label_set.num_classes, shared=sh)
                lap("reference")
                cells = share_cells(table, voters.voter_labels, self.confidence, sh)
                lap("label_ranges")
                v = sh.views()
                if not located:
                    (found,) = pending.wait()
                else:
                    found = len(lookup.rows)
                    v["lk_rows"][:found], v["lk_keys"][:found], v["lk_pos"][:found] = lookup.rows, lookup.keys, lookup.pos
            lap("lookup")
            if not found:
                return out
            if located:  # each part gathers its own queries from the scan
                sh.put("points", points)
            sh.array("out_labels", (len(points),), np.int64).fill(-1)
            sh.array("out_conf", (len(points),), np.float32).fill(0.0)
            lap("share")
            task = dict(rule=self.query_rule(), layout=table.layout.k, grid=grid, table_size=len(table), cells=cells,
                        found=found, located=located, full_reach=voters.full_reach)
            with self._pool.run(solve_part, sh, parts, **task) as pending:
                solve_part(sh.views(), {}, 0, parts, lap=lap, **task)
                t0 = time.perf_counter()
                pending.wait()
                self.step_seconds["wait"] = time.perf_counter() - t0
                lap.last = time.perf_counter()
        views = sh.views()
        out.labels[:] = views["out_labels"]
        out.confidences[:] = views["out_conf"]
        if not located:  # the whole lookup, now that every part has placed its queries: the insert reuses it
            table.remember_lookup(points, grid, *(views[k][:found].copy() for k in ("lk_rows", "lk_keys", "lk_pos", "lk_hit")),
                                  cache=self.frame_cache)
        lap("collect")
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
