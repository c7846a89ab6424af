"""Accumulator ``voxel_window``: the reference cloud of the previous ``N_s`` scans.

World-frame points on a ``grid_size`` grid, one point per grid voxel (the
newest point wins), each with label, confidence, frame index and intensity.
Updated incrementally per frame:

* insert: the new scan's points (beyond ``max_range`` from the sensor dropped)
  are de-duplicated on the grid; voxels already present are overwritten in
  place, new voxels are appended and merged into the sorted key tables;
* evict: the voxels still owned by the scan that left the window are deleted
  by swap-remove (the tail rows fill the holes), so the arrays stay compact and
  the reference cloud is a zero-copy view.

No step re-sorts or re-hashes the whole cloud; memory is bounded by the window.
:meth:`~VoxelWindowAccumulator.prepare_insert` does the label-free part of an insert and of
its eviction ahead (the pipeline runs it beside the clusterer) without touching the reference;
``insert(..., prepared=plan)`` then writes the rows and swaps in the prepared table.
The :class:`~labelprop.geometry.VoxelIndex` travels as ``ReferenceCloud.index``:
the propagator and the densifier read its 0.25 m table (built here); a stage
asking for another cell size gets a table maintained incrementally from then on.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass
from typing import Deque, Optional, Tuple

import numpy as np

from labelprop.errors import ConfigError, DataError
from labelprop.geometry import (
    CellLayout, KeyTable, VoxelIndex, merge_sorted, row_view, run_starts, take_rows, voxel_coords,
)
from labelprop.registry import register
from labelprop.stages import Accumulator
from labelprop.types import ReferenceCloud

log = logging.getLogger(__name__)


@dataclass
class _Entry:
    """One scan of the window: its frame, anchor position and insertion number (carried by its rows,
    so that repeated frame numbers never mix two entries)."""

    frame: int
    anchor: np.ndarray  # (3,) float64 sensor position when the entry was opened
    seq: int


@register("accumulator", "voxel_window")
class VoxelWindowAccumulator(Accumulator):
    """Args:
    num_scans: N_s, scans kept in the reference cloud (paper: 20).
    grid_size: sub-sampling grid in metres, one point per voxel (paper: 0.05).
    max_range: points farther than this from the sensor that captured them are
        not inserted (paper: 75 m "acquisition range").
    min_motion: when > 0, a scan taken less than this distance (m) from the
        position where the newest window entry was opened *replaces* that entry
        instead of opening a new one (standing still does not flush the window).
    index_cell: cell size (m) of the key table built up front (the propagator's
        radius rounded up to the grid: 0.25 m for the defaults); other sizes are
        built on first request.
    """

    def __init__(
        self,
        num_scans: int = 20,
        grid_size: float = 0.05,
        max_range: float = 75.0,
        min_motion: float = 0.0,
        index_cell: float = 0.25,
    ) -> None:
        if int(num_scans) < 1:
            raise ConfigError(f"accumulator.num_scans={num_scans}: keep at least 1 scan")
        if not grid_size > 0:
            raise ConfigError(f"accumulator.grid_size={grid_size}: must be > 0 (metres)")
        if not max_range > 0:
            raise ConfigError(f"accumulator.max_range={max_range}: must be > 0 (metres)")
        if min_motion < 0:
            raise ConfigError(f"accumulator.min_motion={min_motion}: must be >= 0 (0 disables the rule)")
        self.num_scans = int(num_scans)
        self.grid_size = float(grid_size)
        self.max_range = float(max_range)
        self.min_motion = float(min_motion)
        self.index_cell = float(index_cell)
        self._version = 0
        self.reset()

    # ----------------------------------------------------------------------------------
    def reset(self) -> None:
        self._m = 0
        self._cap = 0
        self._xyz = np.zeros((0, 3), np.float32)
        self._labels = np.zeros(0, np.int64)
        self._conf = np.zeros(0, np.float32)
        self._frames = np.zeros(0, np.int64)
        self._intensity = np.zeros(0, np.float32)
        self._seq = np.zeros(0, np.int64)  # each row's window entry (its _Entry.seq)
        self._next_seq = 0
        self._version += 1  # changes with every insert and reset (InsertPlan.matches)
        self._entries: Deque[_Entry] = deque()
        self.index = VoxelIndex(self.grid_size, self._live_coords)
        k = self.index.cells_for([self.index_cell] * 3)
        self._primary: KeyTable = self.index.table(k)

    _ROW_ARRAYS = ("_xyz", "_labels", "_conf", "_frames", "_intensity", "_seq")

    def _live_coords(self) -> Tuple[np.ndarray, np.ndarray]:
        m = self._m
        return voxel_coords(self._xyz[:m], self.grid_size), np.arange(m, dtype=np.int64)

    def _grow(self, need: int) -> None:
        if need <= self._cap:
            return
        cap = max(need, int(self._cap * 1.5) + 1024)
        for name in self._ROW_ARRAYS:
            old = getattr(self, name)
            new = np.zeros((cap,) + old.shape[1:], old.dtype)
            new[: self._m] = old[: self._m]
            setattr(self, name, new)
        self._cap = cap

    # ----------------------------------------------------------------------------------
    def reference(self) -> ReferenceCloud:
        """Zero-copy views of the live rows; valid until the next :meth:`insert`."""
        m = self._m
        return ReferenceCloud(
            points=self._xyz[:m], labels=self._labels[:m], confidences=self._conf[:m],
            frames=self._frames[:m], intensity=self._intensity[:m], index=self.index,
        )

    @property
    def frames_in_window(self) -> list:
        return [e.frame for e in self._entries]

    def memory_bytes(self) -> int:
        """Bytes held: allocated point arrays, key tables and per-scan key lists."""
        arrays = sum(getattr(self, n).nbytes for n in self._ROW_ARRAYS)
        return arrays + self.index.nbytes

    # ----------------------------------------------------------------------------------
    def prepare_insert(
        self, points: np.ndarray, frame: int, pose: np.ndarray, intensity: Optional[np.ndarray] = None
    ) -> Optional["InsertPlan"]:
        """The label-free part of inserting ``points`` ``(N, 3)`` float32 (world frame) and of the
        eviction that follows: which voxels are kept and where their rows go, which rows leave the
        window, and the primary key table after both (built in new arrays). Nothing changes: the
        reference stays valid for this frame's other stages. The pipeline runs this beside the
        clusterer; :meth:`insert` with ``prepared=`` the plan then only writes the rows.

        Returns None when the plan cannot be made ahead (the min-motion rule replaces the newest
        entry, or a stage asked for key tables of other cell sizes): :meth:`insert` then does
        every step itself."""
        points = np.asarray(points, np.float32).reshape(-1, 3)
        pose = np.asarray(pose, np.float64)
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            return None  # insert raises the error
        return self._plan(points, int(frame), pose)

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
        pose, no insert in between), else computed again."""
        points = np.asarray(points, np.float32).reshape(-1, 3)
        n = len(points)
        labels = np.asarray(labels, np.int64).reshape(-1)
        confidences = np.asarray(confidences, np.float32).reshape(-1)
        if len(labels) != n or len(confidences) != n or (intensity is not None and len(intensity) != n):
            raise DataError(
                f"accumulator.insert(frame {frame}): {n} points but {len(labels)} labels, "
                f"{len(confidences)} confidences, {None if intensity is None else len(intensity)} intensities"
            )
        pose = np.asarray(pose, np.float64)
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise DataError(f"accumulator.insert(frame {frame}): pose must be a finite (4, 4) matrix")
        plan = prepared if (prepared is not None and len(self.index.tables) == 1
                            and prepared.matches(self._version, points, int(frame), pose)) else None
        if prepared is not None and plan is None:
            log.debug("frame %s: the prepared insert is out of date; computing it again", frame)
        if plan is None:
            plan = self._plan(points, int(frame), pose)
        if plan is None:
            self._insert_in_steps(points, labels, confidences, int(frame), pose, intensity)
        else:
            self._commit(plan, points, labels, confidences, intensity)
        self._version += 1

    def _kept_voxels(self, points: np.ndarray, pose: np.ndarray, frame: int):
        """The scan's voxels to insert: ``(lookup, rows, keys, pos, hit)``, one per voxel (its first
        point), points beyond ``max_range`` and non-finite ones left out; ``rows`` ``(k,)`` int64 scan
        rows, ``keys`` ``(k,)`` sorted primary-table keys, ``pos``/``hit`` their table positions
        (:class:`~labelprop.geometry.PointLookup`; computed by the propagator for this frame when
        the table has not changed since). None when no point is kept."""
        d = points - pose[:3, 3].astype(np.float32)  # float32: the 75 m test needs no more
        r2 = np.einsum("ij,ij->i", d, d)
        keep = r2 <= np.float32(self.max_range**2)  # False for NaN / inf coordinates too
        unsure = np.flatnonzero(~np.isfinite(r2))
        if len(unsure):  # only those rows can hold non-finite coordinates
            bad = int((~np.isfinite(points[unsure]).all(axis=1)).sum())
            if bad:
                log.warning("frame %s: %d non-finite points not inserted into the reference", frame, bad)
        if not keep.any():
            return None
        lookup = self._primary.lookup(points, self.grid_size)
        sel = np.flatnonzero(keep[lookup.rows])  # positions in the lookup of the points in range
        keys = lookup.keys[sel]
        first = run_starts(keys)  # the first row of each voxel wins
        sel, keys = sel[first], keys[first]
        return lookup, lookup.rows[sel], keys, lookup.pos[sel], lookup.hit[sel]

    def _plan(self, points: np.ndarray, frame: int, pose: np.ndarray) -> Optional["InsertPlan"]:
        """:meth:`prepare_insert` on checked arrays."""
        if len(self.index.tables) > 1:
            return None
        if (self.min_motion > 0 and self._entries
                and np.linalg.norm(pose[:3, 3] - self._entries[-1].anchor) < self.min_motion):
            return None
        if len(self._entries) > self.num_scans:
            return None  # more than one entry to evict (cannot happen through insert)
        tab = self._primary
        m = self._m
        kept = self._kept_voxels(points, pose, frame)
        if kept is None:
            lookup_points = np.array(points, np.float32)
            rows = keys = pos = np.zeros(0, np.int64)
            old = np.zeros(0, bool)
        else:
            lookup, rows, keys, pos, old = kept
            lookup_points = lookup.points
        new = ~old
        slots, n_new = self._slots(pos, old)
        evicted = self._entries[0] if len(self._entries) >= self.num_scans else None
        # the primary table after the insert (new voxels merged in), as KeyTable.insert_sorted does it
        table_keys, table_slots = merge_sorted(tab.keys, tab.slots, keys[new], slots[new], pos[new])
        m_all = m + n_new
        holes = movers = np.zeros(0, np.int64)
        new_m = m_all
        if evicted is not None:
            # the rows the leaving entry still owns after this insert (the voxels it overwrites change
            # hands), then the swap-remove: the tail rows that stay fill the holes
            dead = np.flatnonzero(self._seq[:m] == evicted.seq)
            taken = np.zeros(m, bool)
            taken[slots[old]] = True
            dead = dead[~taken[dead]]
            new_m, holes, movers = swap_remove(dead, m_all)
            table_pos = table_positions(table_slots)
            table_slots[table_pos[movers]] = holes
            alive = np.ones(m_all, bool)
            alive[table_pos[dead]] = False
            table_keys, table_slots = table_keys[alive], table_slots[alive]
        return InsertPlan(
            version=self._version, points=lookup_points, frame=frame, pose=pose.copy(), rows=rows, slots=slots,
            old=old, n_new=n_new, evicted=evicted, holes=holes, movers=movers, new_m=new_m,
            table_keys=table_keys, table_slots=table_slots,
        )

    def _slots(self, pos: np.ndarray, old: np.ndarray) -> Tuple[np.ndarray, int]:
        """The row ``(k,)`` int64 each kept voxel is written to, and how many are new: a voxel already
        in the primary table (``old``, at table position ``pos``) keeps its row, the new ones are
        appended after the live rows in key order."""
        slots = np.empty(len(pos), np.int64)
        slots[old] = self._primary.slots[pos[old]]
        n_new = len(pos) - int(np.count_nonzero(old))
        slots[~old] = np.arange(self._m, self._m + n_new)
        return slots, n_new

    def _row_values(self, labels: np.ndarray, confidences: np.ndarray, rows: np.ndarray):
        """Labels ``(k,)`` int64 (-1 for unknown) and confidences ``(k,)`` float32 in [0, 1] (0 where
        unknown) of the inserted ``rows``."""
        lab = labels[rows]
        cf = np.nan_to_num(confidences[rows], nan=0.0, posinf=1.0, neginf=0.0).clip(0.0, 1.0)
        cf[lab < 0] = 0.0
        lab[lab < 0] = -1
        return lab, cf

    def _write_rows(self, slots: np.ndarray, points: np.ndarray, rows: np.ndarray, labels: np.ndarray,
                    confidences: np.ndarray, frame: int, intensity: Optional[np.ndarray], seq: int) -> None:
        """The scan's ``rows`` into the row arrays at ``slots`` (existing voxels overwritten in place)."""
        lab, cf = self._row_values(labels, confidences, rows)
        row_view(self._xyz)[slots] = row_view(np.ascontiguousarray(points))[rows]
        self._labels[slots] = lab
        self._conf[slots] = cf
        self._frames[slots] = int(frame)
        self._intensity[slots] = 0.0 if intensity is None else np.asarray(intensity, np.float32)[rows]
        self._seq[slots] = seq

    def _move_rows(self, holes: np.ndarray, movers: np.ndarray) -> None:
        """Row ``movers[i]`` into row ``holes[i]``, in every row array."""
        if len(holes):
            for name in self._ROW_ARRAYS:
                arr = getattr(self, name)
                arr = row_view(arr) if arr.ndim == 2 else arr
                arr[holes] = arr[movers]

    def _new_entry(self, frame: int, anchor: np.ndarray) -> _Entry:
        seq = self._next_seq
        self._next_seq += 1
        return _Entry(int(frame), anchor, seq)

    def _commit(self, plan: "InsertPlan", points: np.ndarray, labels: np.ndarray, confidences: np.ndarray,
                intensity: Optional[np.ndarray]) -> None:
        """Apply a plan: the rows written, the leaving entry's rows swap-removed, the table replaced."""
        entry = self._new_entry(plan.frame, plan.pose[:3, 3].copy())
        self._grow(self._m + plan.n_new)
        if len(plan.rows):
            self._write_rows(plan.slots, points, plan.rows, labels, confidences, plan.frame, intensity, entry.seq)
        self._move_rows(plan.holes, plan.movers)
        self._primary.keys, self._primary.slots = plan.table_keys, plan.table_slots
        self._m = plan.new_m
        self._entries.append(entry)
        if plan.evicted is not None:
            self._entries.popleft()

    def _insert_in_steps(self, points: np.ndarray, labels: np.ndarray, confidences: np.ndarray, frame: int,
                         pose: np.ndarray, intensity: Optional[np.ndarray]) -> None:
        """The insert without a plan (min-motion replacement, or key tables of other sizes to keep):
        each step on the live arrays and every table."""
        centre = pose[:3, 3]
        # window bookkeeping: the min-motion rule replaces the newest entry
        anchor = centre.copy()
        if self.min_motion > 0 and self._entries:
            last = self._entries[-1]
            if np.linalg.norm(centre - last.anchor) < self.min_motion:
                self._evict(self._entries.pop())
                anchor = last.anchor
        entry = self._new_entry(frame, anchor)
        kept = self._kept_voxels(points, pose, frame)
        if kept is not None:
            tab = self._primary
            _, rows, keys, pos, old = kept
            new = ~old  # positions double as the merge positions of the new voxels
            slots, n_new = self._slots(pos, old)
            self._grow(self._m + n_new)
            self._m += n_new
            self._write_rows(slots, points, rows, labels, confidences, frame, intensity, entry.seq)
            self.index.insert(lambda: voxel_coords(take_rows(points, rows[new]), self.grid_size), slots[new],
                              known=tab, keys=keys[new], pos=pos[new])
        self._entries.append(entry)
        while len(self._entries) > self.num_scans:
            self._evict(self._entries.popleft())

    def _evict(self, entry: _Entry) -> None:
        """Delete the voxels ``entry`` still owns (newer scans may have taken some over): the rows
        that carry its insertion number, found by one pass over them, no key search."""
        m = self._m
        dead = np.flatnonzero(self._seq[:m] == entry.seq)  # sorted rows
        if not len(dead):
            return
        tab = self._primary
        new_m, holes, movers = swap_remove(dead, m)
        table_pos = table_positions(tab.slots)
        tab.slots[table_pos[movers]] = holes  # before the deletion shifts the positions
        # the other tables (a stage asked for another cell size) by coordinates, read before the rows move
        self.index.remove(lambda: voxel_coords(self._xyz[dead], self.grid_size), known=tab, pos=table_pos[dead])
        if len(holes):
            self._move_rows(holes, movers)
            self.index.reassign(lambda: voxel_coords(self._xyz[holes], self.grid_size), holes, known=tab)
        self._m = new_m


@dataclass
class InsertPlan:
    """The label-free part of one :meth:`VoxelWindowAccumulator.insert` (see ``prepare_insert``).

    ``version``, ``points`` (a copy, ``(N, 3)`` float32), ``frame`` and ``pose`` identify the state
    and the scan it was made for. ``rows`` ``(k,)`` int64 scan rows kept (one per voxel, in voxel-key
    order), ``slots`` ``(k,)`` int64 the row each is written to
    (existing voxels: their row; new ones: appended), ``old`` ``(k,)`` bool existing voxels,
    ``n_new`` their complement's count; ``evicted``: the entry that leaves the window (or None),
    ``holes``/``movers`` ``(e,)`` int64 the swap-remove of its rows (row ``movers[i]`` into
    ``holes[i]``), ``new_m`` the row count after; ``table_keys``/``table_slots`` ``(new_m,)``
    int64 the primary table after the insert and the eviction."""

    version: int
    points: np.ndarray
    frame: int
    pose: np.ndarray
    rows: np.ndarray
    slots: np.ndarray
    old: np.ndarray
    n_new: int
    evicted: Optional[_Entry]
    holes: np.ndarray
    movers: np.ndarray
    new_m: int
    table_keys: np.ndarray
    table_slots: np.ndarray

    def matches(self, version: int, points: np.ndarray, frame: int, pose: np.ndarray) -> bool:
        """True when made for this scan (equal points, frame and pose) on the accumulator's current state."""
        return (version == self.version and frame == self.frame and np.array_equal(pose, self.pose)
                and np.array_equal(points, self.points, equal_nan=True))


def swap_remove(dead: np.ndarray, m: int) -> Tuple[int, np.ndarray, np.ndarray]:
    """Deleting the sorted distinct rows ``dead`` ``(e,)`` int64 of ``m`` rows by swap-remove:
    ``(new_m, holes, movers)``, the live rows after, and the tail rows that stay (``movers``) moved
    into the dead rows below ``new_m`` (``holes``), both ``(h,)`` int64 ascending, so that the rows
    stay compact without shifting the others."""
    new_m = m - len(dead)
    tail_dead = np.zeros(len(dead), bool)
    tail_dead[dead[dead >= new_m] - new_m] = True
    return new_m, dead[dead < new_m], np.arange(new_m, m)[~tail_dead]


def table_positions(slots: np.ndarray) -> np.ndarray:
    """Each row's position ``(m,)`` int64 in a key table whose ``slots`` ``(m,)`` cover rows 0..m-1
    (one scatter): the entries of rows to move or delete are found without searching their keys."""
    pos = np.empty(len(slots), np.int64)
    pos[slots] = np.arange(len(slots), dtype=np.int64)
    return pos


def layout_for(grid: float, cell: float) -> CellLayout:
    """The layout of cubic cells of ``cell`` metres on a ``grid`` grid (helper for tests)."""
    k = max(1, int(np.ceil(cell / grid - 1e-9)))
    return CellLayout((k, k, k))
