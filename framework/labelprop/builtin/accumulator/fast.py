"""Accumulator ``voxel_window``: the reference cloud of the previous ``N_s`` scans, kept incrementally.

The rule (which points enter, which leave) is written plainly in
:mod:`~labelprop.builtin.accumulator.reference` (``voxel_window_reference``, the same reference
cloud up to row order); this one gives it a spatial index and updates its rows in place.
World-frame points on a ``grid_size`` grid, one point per grid voxel (the
newest point wins), each with label, confidence, frame index and intensity.
The rows are kept in the order of the primary key table (cells of the propagator's
radius, :meth:`~VoxelWindowAccumulator.index_hint`; voxel keys ascending), so that the stages that read the reference cell by cell (the propagator,
the densifier) read runs of consecutive rows and need no gather through the table.
Updated incrementally per frame, in one pass per row array:

* insert: the new scan's points (beyond ``max_range`` from the sensor dropped)
  are de-duplicated on the grid; voxels already present take the new values,
  new voxels are merged in at their key's place;
* evict: the voxels still owned by the scan that left the window are dropped in
  the same pass.

Each pass writes a second set of row arrays (the two sets alternate), never the
arrays the reference cloud views, so the reference stays valid until the insert
commits: :meth:`~VoxelWindowAccumulator.prepare_insert` does the label-free part
(which rows go where; keys, points, frames, intensity; the labels and confidences of
the rows that stay) while the frame's other stages still read the reference (the
pipeline runs it beside the clusterer and the densifier), and
``insert(..., prepared=plan)`` then only writes the scan's labels and confidences. No step
re-sorts or re-hashes the whole cloud; memory is bounded by the window.
The :class:`~labelprop.geometry.VoxelIndex` travels as ``ReferenceCloud.index``
(its contract: :class:`~labelprop.types.ReferenceCloud`): the propagator and the densifier read
its primary table (built here); a stage asking for another cell size gets a table maintained
incrementally from then on.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass
from typing import Deque, Optional

import numpy as np

from labelprop.builtin.accumulator.reference import VoxelWindow, check_insert
from labelprop.geometry import (
    CellDirectory, KeyTable, VoxelIndex, row_view, run_lengths, run_starts, same_bits, voxel_coords,
)
from labelprop.registry import register
from labelprop.stages import PreparedInsert
from labelprop.types import ReferenceCloud

log = logging.getLogger(__name__)


@dataclass
class _Entry:
    """One scan of the window: its frame, anchor position and insertion number (carried by its rows,
    so that repeated frame numbers never mix two entries)."""

    frame: int
    anchor: np.ndarray  # (3,) float64 sensor position when the entry was opened
    seq: int


class _Rows:
    """One set of row arrays of capacity ``cap``: ``keys`` ``(cap,)`` int64 primary-table voxel keys,
    ``xyz`` ``(cap, 3)`` float32, ``labels`` ``(cap,)`` int64, ``conf`` ``(cap,)`` float32, ``frames``
    ``(cap,)`` int64, ``intensity`` ``(cap,)`` float32, ``seq`` ``(cap,)`` int32 (the row's window
    entry, its :attr:`_Entry.seq`). Rows ``0 .. m - 1`` are live, in key order."""

    FIELDS = (("keys", np.int64, ()), ("xyz", np.float32, (3,)), ("labels", np.int64, ()),
              ("conf", np.float32, ()), ("frames", np.int64, ()), ("intensity", np.float32, ()),
              ("seq", np.int32, ()))

    def __init__(self, cap: int) -> None:
        self.cap = int(cap)
        for name, dtype, tail in self.FIELDS:
            setattr(self, name, np.zeros((self.cap,) + tail, dtype))

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, name).nbytes for name, _, _ in self.FIELDS)


@register("accumulator", "voxel_window")
class VoxelWindowAccumulator(VoxelWindow):
    """Args: ``num_scans``, ``grid_size``, ``max_range``, ``min_motion``: the rule's
    (:class:`~labelprop.builtin.accumulator.reference.VoxelWindow`)."""

    DEFAULT_INDEX_CELL = 0.25
    """Cell size (m) of the primary table until :meth:`index_hint` names another (the vote radius of
    the default propagator rounded up to the grid)."""

    def __init__(self, num_scans: int = 20, grid_size: float = 0.05, max_range: float = 75.0,
                 min_motion: float = 0.0) -> None:
        self.index_cell = self.DEFAULT_INDEX_CELL
        self._version = 0
        self._plans = 0
        super().__init__(num_scans=num_scans, grid_size=grid_size, max_range=max_range, min_motion=min_motion)

    def index_hint(self, cell: float) -> None:
        """Order the rows by a key table of ``cell``-metre cells (rounded up to the grid), the table
        the propagator reads every frame (see :meth:`Accumulator.index_hint`). Takes effect at the
        next :meth:`reset`, at once while the reference is empty."""
        if cell > 0 and float(cell) != self.index_cell:
            self.index_cell = float(cell)
            if not self._m:
                self.reset()

    # ----------------------------------------------------------------------------------
    def reset(self) -> None:
        self._m = 0
        self._sets = [_Rows(0), _Rows(0)]  # the live rows, and the set the next insert writes
        self._live = 0
        self._next_seq = 0
        self._version += 1  # changes with every insert and reset (InsertPlan.matches)
        self._entries: Deque[_Entry] = deque()
        self.index = VoxelIndex(self.grid_size, self._live_coords)
        k = self.index.cells_for([self.index_cell] * 3)
        self._primary: KeyTable = self.index.table(k)
        self._primary.set_ordered(self._rows.keys[:0])

    @property
    def _rows(self) -> _Rows:
        return self._sets[self._live]

    def _live_coords(self):
        m = self._m
        return voxel_coords(self._rows.xyz[:m], self.grid_size), np.arange(m, dtype=np.int64)

    # ----------------------------------------------------------------------------------
    def reference(self) -> ReferenceCloud:
        """Zero-copy views of the live rows (in primary-table key order); valid until the next
        :meth:`insert` commits."""
        m, r = self._m, self._rows
        return ReferenceCloud(
            points=r.xyz[:m], labels=r.labels[:m], confidences=r.conf[:m],
            frames=r.frames[:m], intensity=r.intensity[:m], index=self.index,
        )

    @property
    def frames_in_window(self) -> list:
        return [e.frame for e in self._entries]

    def memory_bytes(self) -> int:
        """Bytes held: both sets of row arrays and the key tables."""
        return sum(rows.nbytes for rows in self._sets) + self.index.nbytes

    # ----------------------------------------------------------------------------------
    def prepare_insert(
        self, points: np.ndarray, frame: int, pose: np.ndarray, intensity: Optional[np.ndarray] = None
    ) -> Optional["InsertPlan"]:
        """The label-free part of inserting ``points`` ``(N, 3)`` float32 (world frame) and of the
        eviction that follows: which voxels are kept and where every row goes, and the new keys,
        points, frames and intensities, and the labels and confidences of the rows that stay,
        written into the row set the reference does not view. Nothing the reference shows
        changes: it stays valid for this frame's other stages. The pipeline runs this beside the
        clusterer and the densifier; :meth:`insert` with ``prepared=`` the plan then only writes
        the scan's labels and confidences. Only the latest plan can be used (a second call
        reuses the same arrays). None for an invalid pose (``insert`` raises the error)."""
        points = np.asarray(points, np.float32).reshape(-1, 3)
        pose = np.asarray(pose, np.float64)
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            return None
        return self._plan(points, int(frame), pose, intensity)

    def insert(
        self,
        points: np.ndarray,
        labels: np.ndarray,
        confidences: np.ndarray,
        frame: int,
        pose: np.ndarray,
        intensity: Optional[np.ndarray] = None,
        prepared: Optional["InsertPlan"] = None,
    ) -> None:
        """Insert one scan. ``points`` ``(N, 3)`` world frame, ``labels`` ``(N,)`` int64,
        ``confidences`` ``(N,)`` in [0, 1], ``pose`` ``(4, 4)`` world <- lidar. ``prepared``: this
        scan's :meth:`prepare_insert`, used when nothing has changed since (same points, frame and
        pose, no insert or other plan in between), else computed again."""
        points, labels, confidences, pose = check_insert(points, labels, confidences, frame, pose, intensity)
        plan = prepared if (prepared is not None
                            and prepared.matches(self._version, self._plans, points, int(frame), pose)) else None
        if prepared is not None and plan is None:
            log.debug("frame %s: the prepared insert is out of date; computing it again", frame)
        if plan is None:
            plan = self._plan(points, int(frame), pose, intensity)
        self._commit(plan, labels, confidences)
        self._version += 1

    def _kept_voxels(self, points: np.ndarray, pose: np.ndarray, frame: int):
        """The scan's voxels to insert: ``(lookup, rows, keys, pos, hit)``, one per voxel (its first
        point), points beyond ``max_range`` and non-finite ones left out; ``rows`` ``(k,)`` int64 scan
        rows, ``keys`` ``(k,)`` sorted primary-table keys, ``pos``/``hit`` their table positions
        (:class:`~labelprop.geometry.PointLookup`; computed by the propagator for this frame when
        the table has not changed since). None when no point is kept."""
        # squared distance to the sensor, one coordinate column at a time (a (N, 3) - (3,) broadcast and
        # einsum run 3-element inner loops: 2.3 ms against 0.5 for a scan); float32: the 75 m test needs no more
        r2 = None
        for ax, origin in enumerate(pose[:3, 3].astype(np.float32)):
            d = points[:, ax] - origin
            d *= d
            r2 = d if r2 is None else r2 + d
        keep = r2 <= np.float32(self.max_range**2)  # False for NaN / inf coordinates too
        unsure = np.flatnonzero(~np.isfinite(r2))
        if len(unsure):  # only those rows can hold non-finite coordinates
            bad = int((~np.isfinite(points[unsure]).all(axis=1)).sum())
            if bad:
                log.warning("frame %s: %d non-finite points not inserted into the reference", frame, bad)
        if not keep.any():
            return None
        lookup = self._primary.lookup(points, self.grid_size, cache=self.frame_cache)
        sel = np.flatnonzero(keep[lookup.rows])  # positions in the lookup of the points in range
        keys = lookup.keys[sel]
        first = run_starts(keys)  # the first row of each voxel wins
        sel, keys = sel[first], keys[first]
        return lookup, lookup.rows[sel], keys, lookup.pos[sel], lookup.hit[sel]

    def _plan(self, points: np.ndarray, frame: int, pose: np.ndarray,
              intensity: Optional[np.ndarray]) -> "InsertPlan":
        """:meth:`prepare_insert` on checked arrays."""
        m, live = self._m, self._rows
        # the window: the min-motion rule replaces the newest entry (keeping its anchor), a full
        # window drops the oldest; the entry that leaves loses the rows no new point takes over
        anchor = pose[:3, 3].copy()
        replaced = evicted = None
        if (self.min_motion > 0 and self._entries
                and np.linalg.norm(pose[:3, 3] - self._entries[-1].anchor) < self.min_motion):
            replaced = self._entries[-1]
            anchor = replaced.anchor
        elif len(self._entries) >= self.num_scans:
            evicted = self._entries[0]
        leaving = replaced or evicted
        kept = self._kept_voxels(points, pose, frame)
        if kept is None:
            lookup_points = np.array(points, np.float32)
            rows = keys = pos = np.zeros(0, np.int64)
            old = np.zeros(0, bool)
        else:
            lookup, rows, keys, pos, old = kept
            lookup_points = lookup.points
        # positions, not boolean masks: numpy compresses by a scattered mask several times slower
        new, old = np.flatnonzero(~old), np.flatnonzero(old)
        pos_old = np.take(pos, old)
        if leaving is not None:
            dead_mask = live.seq[:m] == leaving.seq
            dead_mask[pos_old] = False  # taken over by this scan
            dead = np.flatnonzero(dead_mask)
        else:
            dead = np.zeros(0, np.int64)
        moves = RowMoves.of(m, dead, np.take(pos, new), pos_old)
        plan = InsertPlan(
            version=self._version, plan=self._plans + 1, points=lookup_points, frame=frame, pose=pose.copy(),
            anchor=np.array(anchor, np.float64), seq=self._next_seq, replaced=replaced, evicted=evicted,
            new_rows=np.take(rows, new), old_rows=np.take(rows, old), moves=moves,
        )
        self._plans += 1
        out = self._write_label_free(plan, points, np.take(keys, new), intensity)
        # the new table's cell directory (its keys are final here): computed beside the frame's other
        # stages rather than by the next frame's first reader
        plan.directory = CellDirectory.of_keys(out.keys[:moves.new_m], self._primary.layout)
        return plan

    def _target(self, need: int) -> _Rows:
        """The row set that is not live, with room for ``need`` rows (reallocated when short: nothing
        reads it)."""
        idle = 1 - self._live
        if self._sets[idle].cap < need:
            self._sets[idle] = _Rows(max(need, int(self._sets[idle].cap * 1.5) + 1024))
        return self._sets[idle]

    def _write_label_free(self, plan: "InsertPlan", points: np.ndarray, new_keys: np.ndarray,
                          intensity: Optional[np.ndarray]) -> _Rows:
        """Keys, points, frames, intensity and window entries of the rows after ``plan``, into the idle
        set, and the rows that stay of the labels and confidences (the live ones do not change before
        the commit, which then only writes the scan's). Returns that row set."""
        mv, live = plan.moves, self._rows
        out = self._target(mv.new_m)
        new, old = plan.new_rows, plan.old_rows
        pts = row_view(np.ascontiguousarray(points))
        mv.apply(row_view(out.xyz), row_view(live.xyz), np.take(pts, new), np.take(pts, old))
        mv.apply(out.keys, live.keys, new_keys, None)  # a voxel taken over keeps its key
        mv.apply(out.frames, live.frames, plan.frame, plan.frame)
        inten = None if intensity is None else np.asarray(intensity, np.float32).reshape(-1)
        v_new, v_old = (0.0, 0.0) if inten is None else (inten[new], inten[old])
        mv.apply(out.intensity, live.intensity, v_new, v_old)
        mv.apply(out.seq, live.seq, plan.seq, plan.seq)
        mv.move(out.labels, live.labels)
        mv.move(out.conf, live.conf)
        return out

    @staticmethod
    def _row_values(labels: np.ndarray, confidences: np.ndarray, rows: np.ndarray):
        """Labels ``(k,)`` int64 (-1 for unknown) and confidences ``(k,)`` float32 in [0, 1] (0 where
        unknown) of the inserted ``rows``."""
        lab = labels[rows]
        cf = confidences[rows]
        np.nan_to_num(cf, copy=False, nan=0.0, posinf=1.0, neginf=0.0)
        np.clip(cf, 0.0, 1.0, out=cf)
        unknown = lab < 0
        cf[unknown] = 0.0
        lab[unknown] = -1
        return lab, cf

    def _commit(self, plan: "InsertPlan", labels: np.ndarray, confidences: np.ndarray) -> None:
        """Apply a plan: the scan's labels and confidences into the idle set (the rows that stay are
        there since the plan), which becomes the live one."""
        mv = plan.moves
        out = self._sets[1 - self._live]
        lab_new, cf_new = self._row_values(labels, confidences, plan.new_rows)
        lab_old, cf_old = self._row_values(labels, confidences, plan.old_rows)
        mv.place(out.labels, lab_new, lab_old)
        mv.place(out.conf, cf_new, cf_old)
        self._live = 1 - self._live
        self._m = mv.new_m
        self._primary.set_ordered(out.keys[:mv.new_m], directory=plan.directory)
        self.index.renumber(self._primary, mv.new_row_of, mv.new_at,
                            lambda: voxel_coords(out.xyz[mv.new_at], self.grid_size))
        self._next_seq = plan.seq + 1
        if plan.replaced is not None:
            self._entries.pop()
        elif plan.evicted is not None:
            self._entries.popleft()
        self._entries.append(_Entry(plan.frame, plan.anchor, plan.seq))


@dataclass
class RowMoves:
    """Where the rows go in one insert: ``m`` live rows, of which the sorted ``dead`` ``(d,)`` int64
    leave; ``merge_pos`` ``(a,)`` int64 where each new voxel merges in, ``new_at`` ``(a,)`` int64
    (ascending) the rows it lands on; ``old_at`` ``(o,)`` int64 the new rows of the live rows a new
    point takes over; ``src`` ``(new_m,)`` int64 the live row each new row comes from (any value
    where ``new_at``, up to ``m``), ``new_m`` the row count after."""

    m: int
    dead: np.ndarray
    merge_pos: np.ndarray
    new_at: np.ndarray
    old_at: np.ndarray
    src: np.ndarray
    new_m: int

    @staticmethod
    def of(m: int, dead: np.ndarray, merge_pos: np.ndarray, old_rows: np.ndarray) -> "RowMoves":
        """``merge_pos`` ``(a,)`` int64 ascending: where each new voxel merges in (its key's
        ``searchsorted`` position among the live rows); ``old_rows`` ``(o,)`` int64 live rows taken
        over (not in ``dead``)."""
        n_new, n_dead = len(merge_pos), len(dead)
        new_m = m - n_dead + n_new
        # a new voxel lands after the live rows before it that stay, and after the new voxels before it
        new_at = merge_pos - np.searchsorted(dead, merge_pos) + np.arange(n_new, dtype=np.int64)
        # src by one cumulative sum of steps: each new row advances by 1 (it takes the next live
        # row's place: src there is unused), each kept row by 1 plus the dead rows just before it
        step = np.ones(new_m, np.int64)
        if n_new:
            after = new_at + 1
            step[after[after < new_m]] -= 1  # the row after a new one repeats the live row it skipped
        if n_dead:
            # the dead row d_k is skipped by the first kept row after it: that row lands at or before
            # d_k - k + (new rows merged at or before d_k) (only new rows lie in between)
            at = dead - np.arange(n_dead, dtype=np.int64) + np.searchsorted(merge_pos, dead, side="right")
            first = run_starts(at)
            inside = at[first] < new_m  # dead rows at the end are skipped by no row
            step[at[first][inside]] += run_lengths(first, n_dead)[inside]
        step[:1] -= 1  # src starts at row 0 (plus the dead rows before the first kept one)
        src = np.cumsum(step, out=step)
        return RowMoves(m, dead, merge_pos, new_at, _shifted(old_rows, dead, merge_pos), src, new_m)

    def new_row_of(self, rows: np.ndarray) -> np.ndarray:
        """The new row ``(n,)`` int64 of live ``rows`` ``(n,)`` int64, -1 for the dead ones."""
        rows = np.asarray(rows, np.int64)
        out = _shifted(rows, self.dead, self.merge_pos)
        if len(self.dead):
            at = np.minimum(np.searchsorted(self.dead, rows), len(self.dead) - 1)
            out[self.dead[at] == rows] = -1
        return out

    def apply(self, out: np.ndarray, live: np.ndarray, new_values, old_values) -> None:
        """One row array after the move: ``out[:new_m]`` from ``live[:m]``, then ``new_values`` (array
        or scalar) at ``new_at`` and ``old_values`` (or None: kept) at ``old_at``."""
        self.move(out, live)
        self.place(out, new_values, old_values)

    def move(self, out: np.ndarray, live: np.ndarray) -> None:
        """The rows that stay: ``out[:new_m]`` from ``live[:m]`` (the rows where new values land hold
        any live value until :meth:`place`)."""
        if self.m:
            # no bounds test (2x faster): src is a live row except where new rows land, which can read
            # one past the live rows (clipped) and are overwritten by place()
            np.take(live[:self.m], self.src, out=out[:self.new_m], mode="clip")

    def place(self, out: np.ndarray, new_values, old_values) -> None:
        """The scan's values after :meth:`move`: ``new_values`` (array or scalar) at ``new_at`` and
        ``old_values`` (or None: kept) at ``old_at``."""
        dst = out[:self.new_m]
        if dst.dtype.kind == "V":  # opaque rows (the points): np.put is 2x faster than fancy assignment there
            np.put(dst, self.new_at, new_values)
            if old_values is not None:
                np.put(dst, self.old_at, old_values)
            return
        dst[self.new_at] = new_values
        if old_values is not None:
            dst[self.old_at] = old_values


def _shifted(rows: np.ndarray, dead: np.ndarray, merge_pos: np.ndarray) -> np.ndarray:
    """The new rows ``(n,)`` int64 of live ``rows`` ``(n,)`` int64 that stay, after the sorted ``dead``
    rows leave and new voxels merge in at ``merge_pos`` (see :class:`RowMoves`)."""
    return rows - np.searchsorted(dead, rows) + np.searchsorted(merge_pos, rows, side="right")


@dataclass
class InsertPlan(PreparedInsert):
    """The label-free part of one :meth:`VoxelWindowAccumulator.insert` (see ``prepare_insert``).

    ``version`` (the accumulator's state), ``plan`` (its number: only the latest plan's arrays are
    in the idle row set), ``points`` (a copy, ``(N, 3)`` float32), ``frame`` and ``pose`` identify
    what it was made for. ``anchor`` ``(3,)`` float64 and ``seq`` are the new window entry's;
    ``replaced`` (min-motion rule) or ``evicted`` (full window) the entry that leaves, or None;
    ``new_rows`` ``(a,)`` and ``old_rows`` ``(o,)`` int64 the scan rows kept (one per voxel, in
    voxel-key order) whose voxel is new, and those whose voxel is already live; ``moves`` where every
    row goes; ``directory`` the primary table's cell directory after the insert."""

    version: int
    plan: int
    points: np.ndarray
    frame: int
    pose: np.ndarray
    anchor: np.ndarray
    seq: int
    replaced: Optional[_Entry]
    evicted: Optional[_Entry]
    new_rows: np.ndarray
    old_rows: np.ndarray
    moves: RowMoves
    directory: Optional[CellDirectory] = None

    def matches(self, version: int, plan: int, points: np.ndarray, frame: int, pose: np.ndarray) -> bool:
        """True when made for this scan (bitwise equal points, equal frame and pose) on the
        accumulator's current state, and still its latest plan."""
        return (version == self.version and plan == self.plan and frame == self.frame
                and np.array_equal(pose, self.pose) and same_bits(points, self.points))
