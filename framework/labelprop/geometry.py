"""Voxel hashing, key packing and array helpers shared by the built-in stages (numpy, vectorised).

The propagator's own cell search lives in :mod:`labelprop.builtin.propagator.cells`.

Conventions:

* A *grid* of size ``g`` maps a point ``p`` to integer voxel coordinates
  ``floor(p / g)`` (int64, ``(N, 3)``).
* A *cell* is a box of ``k = (kx, ky, kz)`` grid voxels (``k`` integers >= 1),
  aligned on the origin, so every grid voxel lies in exactly one cell.
* :meth:`CellLayout.keys` packs ``(cell, position-of-the-voxel-inside-the-cell)``
  into one int64 such that (a) each grid voxel has a unique key and (b) sorting
  by key sorts by cell first, with ``z`` the fastest cell axis. The voxels of a
  cell, and of a vertical run of cells ``(cx, cy, cz0..cz1)``, are therefore one
  contiguous key range. This is what makes a sorted key table both a unique
  voxel dictionary and a cell hash for range lookups.

Grid coordinates must satisfy ``|ix| < 2**19`` (about 26 km at 5 cm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Dict, Optional, Sequence, Tuple

import numpy as np
import torch

from labelprop.errors import DataError

if TYPE_CHECKING:  # pragma: no cover
    from labelprop.frame_cache import FrameCache

AXIS_BITS = 21
"""Bits per axis in a packed key (3 x 21 = 63 bits)."""
PACK_BIAS = 1 << (AXIS_BITS - 1)
COORD_LIMIT = 1 << (AXIS_BITS - 2)
"""Largest |grid coordinate| accepted (2**19: 26 km at 5 cm), leaving room for cell keys."""


def voxel_coords(points: np.ndarray, size) -> np.ndarray:
    """``(N, 3)`` float points -> ``(N, 3)`` int64 ``floor(points / size)``.

    ``size`` is a scalar or a ``(3,)`` per-axis size (metres). The division runs in
    the points' dtype so that the same point always lands in the same voxel.
    Raises DataError for coordinates outside the packable range.
    """
    pts = np.asarray(points).reshape(-1, 3)
    dtype = np.float64 if pts.dtype == np.float64 else np.float32
    coords = np.floor(pts / np.asarray(size, dtype=dtype)).astype(np.int64)
    if len(coords) and (np.abs(coords).max() >= COORD_LIMIT):
        raise DataError(
            f"point coordinates reach {np.abs(pts).max():.0f} m: more than 2**19 voxels of {size} m from the "
            "origin; re-centre the poses or use a coarser grid"
        )
    return coords


def floor_divide_rows(coords: np.ndarray, k: Sequence[int]) -> np.ndarray:
    """``(N, 3)`` int64 ``floor(coords / k)`` for a ``(3,)`` integer ``k``, one axis at a time: numpy
    divides by a scalar several times faster than by a broadcast row."""
    coords = np.asarray(coords, np.int64).reshape(-1, 3)
    out = np.empty_like(coords)
    for ax in range(3):
        np.floor_divide(coords[:, ax], int(k[ax]), out=out[:, ax])
    return out


def row_view(a: np.ndarray) -> np.ndarray:
    """``(N,)`` view of a C-contiguous ``(N, k)`` array with one opaque element per row.

    Fancy indexing moves whole rows on it (one memcpy per row instead of a strided k-element
    loop). Writes go through.
    """
    if a.ndim != 2 or not a.flags.c_contiguous:
        raise ValueError("row_view needs a C-contiguous 2-D array")
    return a.view(np.dtype((np.void, a.dtype.itemsize * a.shape[1]))).reshape(-1)


def take_rows(a: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``a[index]`` for a 2-D array ``(N, k)`` -> ``(n, k)``, through :func:`row_view` (``np.take`` of
    the opaque rows, with the same bounds check as fancy indexing)."""
    a = np.ascontiguousarray(a)
    return np.take(row_view(a), index).view(a.dtype).reshape(-1, a.shape[1])


TORCH_SORT_MIN = 32768
"""Arrays at least this long are sorted by torch (:func:`sort_stable`)."""
SMALL_RANGE_MIN = 1024
"""Integer arrays at least this long whose values span fewer than 2^16 are radix-sorted (:func:`sort_stable`)."""


def sort_stable(values: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """``(sorted (n,), order (n,) int64)`` of a 1-D numeric array: a stable sort (equal values keep
    their order) with the permutation that applies it.

    Integer arrays of a small range (fewer than 2^16 distinct values from the smallest) are
    radix-sorted as uint16 offsets. Other long arrays go through ``torch.sort(stable=True)`` on the
    CPU (zero-copy both ways), faster than numpy's stable argsort plus the gather of the sorted
    values (docs/decisions.md), and on the process's intra-op threads."""
    v = np.ascontiguousarray(values)
    if v.ndim == 1 and len(v) >= SMALL_RANGE_MIN and v.dtype.kind in "iu":
        lo, hi = int(v.min()), int(v.max())
        if hi - lo < 1 << 16:  # small range (cluster ids, indices into a few thousand voxels): numpy's
            # stable sort is a radix sort on 16-bit integers, 2-6x faster than the general sorts
            order = np.argsort((v - lo).astype(np.uint16), kind="stable")
            return v[order], order
    if v.ndim != 1 or len(v) < TORCH_SORT_MIN or v.dtype not in (np.int64, np.int32, np.float32, np.float64):
        order = np.argsort(v, kind="stable")
        return v[order], order
    ordered, order = torch.sort(torch.from_numpy(v), stable=True)
    return ordered.numpy(), order.numpy()


def search_sorted(haystack: np.ndarray, needles: np.ndarray) -> np.ndarray:
    """``np.searchsorted(haystack, needles)`` (side ``left``) ``(n,)`` int64 for a sorted 1-D int64
    ``haystack``. Many needles go through ``torch.searchsorted``, which splits them over the
    process's intra-op threads; one
    thread keeps numpy's, which is faster alone on sorted needles."""
    h = np.ascontiguousarray(haystack)
    v = np.ascontiguousarray(needles)
    if (len(v) < TORCH_SORT_MIN or torch.get_num_threads() < 2 or h.dtype != np.int64 or v.dtype != np.int64
            or h.ndim != 1 or v.ndim != 1):
        return np.searchsorted(h, v)
    return torch.searchsorted(torch.from_numpy(h), torch.from_numpy(v)).numpy()


def argsort_stable(values: np.ndarray) -> np.ndarray:
    """``(n,)`` int64 stable argsort of a 1-D numeric array (see :func:`sort_stable`)."""
    return sort_stable(values)[1]


def unique_first_inverse(values: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(values, return_index=True, return_inverse=True)`` for a 1-D array, through
    :func:`sort_stable`: ``(unique (u,), first (u,) int64 position of each value's first
    occurrence, inverse (n,) int64)``."""
    ordered, order = sort_stable(values)
    head = run_starts(ordered)
    inverse = np.empty(len(ordered), np.int64)
    flags = np.zeros(len(ordered), np.int64)
    flags[head] = 1
    inverse[order] = np.cumsum(flags) - 1
    return ordered[head], order[head], inverse


def unique_sorted(values: np.ndarray) -> np.ndarray:
    """``np.unique(values)`` for a 1-D array, through :func:`sort_stable`."""
    ordered = sort_stable(values)[0]
    return ordered[run_starts(ordered)]


def finite_rows(points: np.ndarray) -> Tuple[np.ndarray, bool]:
    """``(rows (n,) int64, all_finite)``: the rows of ``points`` ``(N, 3)`` with three finite
    coordinates. Scans are almost always all finite: one flat test then replaces the per-row
    reduction, and callers can use the points as they are (no compacted copy)."""
    pts = np.asarray(points).reshape(-1, 3)
    if np.isfinite(pts).all():
        return np.arange(len(pts), dtype=np.int64), True
    return np.flatnonzero(np.isfinite(pts).all(axis=1)), False


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two float32 arrays hold the same bits (equal shapes; NaN equals the same NaN): an
    integer comparison, several times faster than ``array_equal(..., equal_nan=True)``."""
    a, b = np.ascontiguousarray(a, np.float32), np.ascontiguousarray(b, np.float32)
    return a.shape == b.shape and bool(np.array_equal(a.view(np.uint32), b.view(np.uint32)))


def run_starts(sorted_values: np.ndarray) -> np.ndarray:
    """``(u,)`` int64 first position of each run of equal values in a sorted ``(n,)`` array."""
    head = np.empty(len(sorted_values), bool)
    if len(sorted_values):
        head[0] = True
        np.not_equal(sorted_values[1:], sorted_values[:-1], out=head[1:])
    return np.flatnonzero(head)


def offsets_of(counts: np.ndarray) -> np.ndarray:
    """``(s,)`` int64 exclusive prefix sums of ``counts`` ``(s,)``: where each run starts when runs of
    these lengths are laid out one after another (``np.r_[0, cumsum(counts)[:-1]]`` without
    ``np.r_``, whose per-call cost shows at a few dozen calls per frame)."""
    out = np.empty(len(counts), np.int64)
    if len(out):
        out[0] = 0
        np.cumsum(counts[:-1], out=out[1:])
    return out


def run_lengths(starts: np.ndarray, n: int) -> np.ndarray:
    """``(u,)`` int64 length of each run from its start ``starts`` ``(u,)`` (ascending) to the next
    one, the last to ``n`` (``np.diff(np.r_[starts, n])``)."""
    out = np.empty(len(starts), np.int64)
    if len(out):
        np.subtract(starts[1:], starts[:-1], out=out[:-1])
        out[-1] = n - starts[-1]
    return out


def run_ranks(counts: np.ndarray) -> np.ndarray:
    """``(sum(counts),)`` int64 ``0 .. c - 1`` for each run length ``c`` of ``counts`` ``(s,)``: each
    element's position in its run, for elements laid out run after run."""
    counts = np.asarray(counts, np.int64)
    return np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(offsets_of(counts), counts)


def pack_keys(coords: np.ndarray) -> np.ndarray:
    """``(N, 3)`` int64 voxel coordinates -> ``(N,)`` int64 keys (lexicographic x, y, z order)."""
    c = np.asarray(coords, dtype=np.int64) + PACK_BIAS
    return (c[:, 0] << (2 * AXIS_BITS)) | (c[:, 1] << AXIS_BITS) | c[:, 2]


@dataclass(frozen=True)
class CellLayout:
    """Bit layout of keys for cells of ``k`` grid voxels per axis.

    Attributes:
        k: ``(3,)`` cell size in grid voxels.
        sub_bits: ``(3,)`` bits for the voxel position inside a cell.
        cell_bits: ``(3,)`` bits for the cell coordinate.
    """

    k: Tuple[int, int, int]
    sub_bits: Tuple[int, int, int] = field(init=False)
    cell_bits: Tuple[int, int, int] = field(init=False)

    def __post_init__(self) -> None:
        if any(int(v) < 1 for v in self.k):
            raise ValueError(f"cell of {self.k} grid voxels: each axis needs >= 1")
        sub = tuple(int(math.ceil(math.log2(int(v)))) if int(v) > 1 else 0 for v in self.k)
        object.__setattr__(self, "k", tuple(int(v) for v in self.k))
        object.__setattr__(self, "sub_bits", sub)
        object.__setattr__(self, "cell_bits", tuple(AXIS_BITS - s for s in sub))

    def cells(self, coords: np.ndarray) -> np.ndarray:
        """``(N, 3)`` grid coords -> ``(N, 3)`` int64 cell coords."""
        return floor_divide_rows(coords, self.k)

    def pack(self, cells: np.ndarray, sub: np.ndarray) -> np.ndarray:
        """Pack ``(N, 3)`` cell coords and ``(N, 3)`` in-cell positions into ``(N,)`` int64 keys."""
        cb, sb = self.cell_bits, self.sub_bits
        # one column at a time: an (N, 3) + (3,) broadcast runs 3-element inner loops
        key = cells[:, 0].astype(np.int64) + (1 << (cb[0] - 1))
        for ax in (1, 2):
            key <<= cb[ax]
            key |= cells[:, ax].astype(np.int64) + (1 << (cb[ax] - 1))
        for ax in range(3):
            key <<= sb[ax]
            key |= sub[:, ax].astype(np.int64)
        return key

    def keys(self, coords: np.ndarray) -> np.ndarray:
        """``(N, 3)`` grid voxel coords -> ``(N,)`` unique-per-voxel keys, sorted by cell.

        The same keys as ``pack(cells(coords), in-cell position)``, one axis at a time with a
        scalar divisor (numpy divides by a scalar several times faster than by a ``(3,)`` row)."""
        coords = np.asarray(coords, dtype=np.int64).reshape(-1, 3)
        key = None
        subs = []
        for ax in range(3):
            v, k = coords[:, ax], self.k[ax]
            cell = v // k if k > 1 else v.copy()
            subs.append(v - cell * k if k > 1 else None)
            cell += 1 << (self.cell_bits[ax] - 1)
            if key is None:
                key = cell
            else:
                key <<= self.cell_bits[ax]
                key |= cell
        for ax, sub in enumerate(subs):
            key <<= self.sub_bits[ax]
            if sub is not None:
                key |= sub
        return key

    def cell_range(self, cells: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Smallest and largest key of the voxels of each cell ``(N, 3)`` -> two ``(N,)`` int64."""
        n = len(cells)
        lo = self.pack(cells, np.zeros((n, 3), np.int64))
        top = np.array([(1 << b) - 1 for b in self.sub_bits], dtype=np.int64)
        hi = self.pack(cells, np.broadcast_to(top, (n, 3)))
        return lo, hi


class KeyTable:
    """A sorted table ``key -> slot`` with unique keys, updated incrementally.

    Updates are merges (:meth:`insert`) of sorted runs and masked deletions: O(M) memory
    moves plus O(n log M) searches for ``n`` changed entries, never a re-sort or re-hash of
    the whole table.

    Attributes:
        layout: the key layout (cell size in grid voxels).
        keys: ``(M,)`` int64 sorted unique keys.
        slots: ``(M,)`` int64 row of each key in the owner's arrays.
        ordered: True when the owner keeps its rows in this table's key order (``slots[i] == i``,
            see :meth:`set_ordered`): readers then take table positions as rows, with no gather.
    """

    def __init__(self, layout: CellLayout) -> None:
        self.layout = layout
        self._keys = np.zeros(0, np.int64)
        self._slots: Optional[np.ndarray] = np.zeros(0, np.int64)
        self._identity: Optional[np.ndarray] = None
        self._directory: Optional["CellDirectory"] = None
        self._version = 0  # changes with the keys (a kept lookup is only valid for one version)

    @property
    def keys(self) -> np.ndarray:
        return self._keys

    @keys.setter
    def keys(self, value: np.ndarray) -> None:
        self._keys = value
        self._directory = None  # any change of the keys invalidates the cell directory and lookups
        self._version += 1
        self._identity = None

    @property
    def slots(self) -> np.ndarray:
        if self._slots is not None:
            return self._slots
        if self._identity is None or len(self._identity) != len(self._keys):  # made only when asked for
            self._identity = np.arange(len(self._keys), dtype=np.int64)
        return self._identity

    @slots.setter
    def slots(self, value: np.ndarray) -> None:
        self._slots = value

    @property
    def ordered(self) -> bool:
        return self._slots is None

    def set_ordered(self, keys: np.ndarray, directory: Optional["CellDirectory"] = None) -> None:
        """The owner's rows are in key order: ``keys`` ``(M,)`` int64 sorted unique, row ``i`` has
        ``keys[i]`` (no slot array is kept). ``directory``: :meth:`CellDirectory.of_keys` of these
        keys when the owner computed it beforehand (the accumulator does, beside the frame's other
        stages), else computed on first use."""
        self.keys = keys
        self._slots = None
        if directory is not None:
            if len(directory.starts) != len(directory.cell_keys) + 1 or int(directory.starts[-1]) != len(keys):
                raise ValueError("set_ordered: the directory was made for other keys")
            self._directory = directory

    def rows_of(self, pos: np.ndarray) -> np.ndarray:
        """The owner's rows ``(n,)`` int64 at table positions ``pos`` ``(n,)`` int64."""
        return pos if self._slots is None else self._slots[pos]

    def lookup(self, points: np.ndarray, grid: float, cache: Optional["FrameCache"] = None) -> "PointLookup":
        """The voxels of ``points`` ``(N, 3)`` float32 (grid ``grid``) in this table, see :class:`PointLookup`.

        The stages of one frame ask for the same scan (the propagator for its queries, the
        accumulator before inserting it): with the pipeline's ``cache`` the result is kept there, with
        a copy of the points, and returned again for points equal to those while the table's keys are
        unchanged, so the keys are computed, sorted and searched once per frame. The comparison (bit
        for bit, a fraction of a millisecond) makes a changed or reused buffer safe: it is looked up
        again.
        """
        pts = np.asarray(points, np.float32).reshape(-1, 3)
        memo = self.remembered_lookup(pts, grid, cache)
        if memo is not None:
            return memo
        return self.remember_lookup(pts, grid, *lookup_arrays(self.layout, self.keys, pts, grid), cache=cache)

    def remembered_lookup(self, points: np.ndarray, grid: float,
                          cache: Optional["FrameCache"]) -> Optional["PointLookup"]:
        """The :meth:`lookup` of ``points`` ``(N, 3)`` float32 kept in ``cache``, if it was made on this
        table as it is now, else None."""
        kept = None if cache is None else cache.get("scan_lookup")
        if kept is None:
            return None
        table, version, memo = kept
        pts = np.asarray(points, np.float32).reshape(-1, 3)
        if table is self and version == self._version and memo.grid == grid and same_bits(memo.points, pts):
            return memo
        return None

    def remember_lookup(self, points: np.ndarray, grid: float, rows: np.ndarray, keys: np.ndarray,
                        pos: np.ndarray, hit: np.ndarray, cache: Optional["FrameCache"] = None) -> "PointLookup":
        """``(rows, keys, pos, hit)``, computed by :func:`lookup_arrays` on this table's keys (here or in a
        worker process), as the :meth:`lookup` of ``points``, kept in ``cache`` when given; returns it."""
        arrays = (np.array(points, np.float32).reshape(-1, 3), rows, keys, pos, hit)
        for a in arrays:  # shared by the stages of a frame: nobody may change it under the others
            a.setflags(write=False)
        memo = PointLookup(arrays[0], float(grid), *arrays[1:])
        if cache is not None:
            cache.put("scan_lookup", (self, self._version, memo))
        return memo

    def directory(self) -> "CellDirectory":
        """The occupied cells of the table (computed once per change of the keys)."""
        if self._directory is None:
            self._directory = CellDirectory.of(self)
        return self._directory

    def __len__(self) -> int:
        return len(self.keys)

    @property
    def nbytes(self) -> int:
        """Bytes of the keys and slots. An ordered table's keys are its owner's row array
        (:meth:`set_ordered`), which the owner counts."""
        return self.keys.nbytes + self._slots.nbytes if self._slots is not None else 0

    def build(self, coords: np.ndarray, slots: np.ndarray) -> None:
        """Replace the table by ``(N, 3)`` grid coords (unique voxels) and their ``(N,)`` slots."""
        keys, order = sort_stable(self.layout.keys(coords))
        self.keys, self.slots = keys, np.asarray(slots, np.int64)[order]

    def locate(self, keys: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """``(pos (n,) int64, hit (n,) bool)``: each key's ``searchsorted`` position (where a new key
        would be inserted) and whether the table holds it there."""
        return locate_keys(self.keys, keys)

    def insert(self, coords: np.ndarray, slots: np.ndarray) -> None:
        """Add entries for voxels not yet in the table (``(n, 3)`` coords, ``(n,)`` slots)."""
        if not len(coords):
            return
        keys, order = sort_stable(self.layout.keys(coords))
        self.insert_sorted(keys, np.asarray(slots, np.int64)[order])

    def insert_sorted(self, keys: np.ndarray, slots: np.ndarray, pos: Optional[np.ndarray] = None) -> None:
        """:meth:`insert` for ``(n,)`` sorted new keys of this layout; ``pos`` is
        ``searchsorted(self.keys, keys)`` when the caller already has it."""
        if len(keys):
            self.keys, self.slots = merge_sorted(self.keys, self.slots, keys, slots, pos)

    def box_query(self, lo: np.ndarray, hi: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Table positions of the voxels in the cells that cover grid boxes.

        Args:
            lo, hi: ``(S, 3)`` int64 inclusive grid-coordinate corners of ``S`` boxes.

        Returns:
            ``(pos (T,) int64, counts (S,) int64)``: the positions of every entry whose
            cell intersects each box, box by box. They are exactly the box's voxels
            when the box edges lie on cell edges (:meth:`aligned`); otherwise the
            caller filters by coordinates. Each x-slab of a box is one range of the
            cell directory (two searches), filtered by the cells' z.
        """
        lo = np.asarray(lo, np.int64).reshape(-1, 3)
        hi = np.asarray(hi, np.int64).reshape(-1, 3)
        s = len(lo)
        if s == 0 or not len(self.keys):
            return np.zeros(0, np.int64), np.zeros(s, np.int64)
        layout = self.layout
        clo, chi = layout.cells(lo), layout.cells(hi)
        nx = chi[:, 0] - clo[:, 0] + 1
        box = np.repeat(np.arange(s), nx)  # one (box, cx) slab per row
        cx = clo[box, 0] + run_ranks(nx)
        # cell keys are bit fields (cx, cy, cz): the cells (cx, cy_lo.., cz_lo) .. (cx, cy_hi, cz_hi) are one
        # range of the cell directory (two searches per slab); it also holds the cells of the slab's
        # columns above and below the box, dropped by their cz
        sb = sum(layout.sub_bits)
        directory = self.directory()
        zero = np.zeros((len(box), 3), np.int64)
        first = layout.pack(np.column_stack([cx, clo[box, 1], clo[box, 2]]), zero) >> sb
        last = layout.pack(np.column_stack([cx, chi[box, 1], chi[box, 2]]), zero) >> sb
        c0 = np.searchsorted(directory.cell_keys, first, side="left")
        c1 = np.searchsorted(directory.cell_keys, last, side="right")
        cells = expand_ranges(c0, c1 - c0)  # directory cells of each slab, slab by slab
        owner = box[np.repeat(np.arange(len(box)), c1 - c0)]
        cz_bits = layout.cell_bits[2]
        cz = (directory.cell_keys[cells] & ((1 << cz_bits) - 1)) - (1 << (cz_bits - 1))  # unbiased (see pack)
        inside = (cz >= clo[owner, 2]) & (cz <= chi[owner, 2])
        cells, owner = cells[inside], owner[inside]
        a = directory.starts[cells]
        cnt = directory.starts[cells + 1] - a
        return expand_ranges(a, cnt), np.bincount(owner, weights=cnt, minlength=s).astype(np.int64)

    def aligned(self, box_size: Sequence[int]) -> bool:
        """True when boxes of ``box_size`` grid voxels starting at multiples of it are unions of cells."""
        return all(int(b) % int(k) == 0 for b, k in zip(box_size, self.layout.k))


def merge_sorted(table_keys: np.ndarray, table_slots: np.ndarray, keys: np.ndarray, slots: np.ndarray,
                 pos: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """A key table ``(M,)`` int64 sorted unique ``table_keys`` with ``table_slots`` plus ``(n,)`` new
    sorted keys absent from it and their slots: ``(keys (M + n,), slots (M + n,))``, new arrays (the
    inputs are left as they are). ``pos``: ``searchsorted(table_keys, keys)`` when known."""
    n, m = len(keys), len(table_keys)
    if pos is None:
        pos = np.searchsorted(table_keys, keys)
    # keys are unique and sorted: new key i lands at pos[i] + i, the old entries fill the other
    # places in order (np.insert's rule, with one mask for both arrays instead of one per call)
    dest = np.asarray(pos, np.int64) + np.arange(n, dtype=np.int64)
    old = np.ones(m + n, bool)
    old[dest] = False
    merged_keys = np.empty(m + n, np.int64)
    merged_keys[dest] = keys
    merged_keys[old] = table_keys
    merged_slots = np.empty(m + n, np.int64)
    merged_slots[dest] = slots
    merged_slots[old] = table_slots
    return merged_keys, merged_slots


def locate_keys(table_keys: np.ndarray, keys: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """:meth:`KeyTable.locate` on sorted ``table_keys`` ``(M,)`` int64."""
    keys = np.asarray(keys, np.int64)
    m = len(table_keys)
    pos = search_sorted(table_keys, keys)
    hit = (pos < m) & (table_keys[np.minimum(pos, max(m - 1, 0))] == keys) if m else np.zeros(len(keys), bool)
    return pos, hit


def lookup_arrays(layout: CellLayout, table_keys: np.ndarray, points: np.ndarray,
                  grid: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The fields ``(rows, keys, pos, hit)`` of a :class:`PointLookup` of ``points`` ``(N, 3)`` float32
    in a table of ``layout`` with sorted keys ``table_keys`` (see :meth:`KeyTable.lookup`)."""
    rows, keys = sorted_voxel_keys(layout, points, grid)
    pos, hit = locate_keys(table_keys, keys)
    return rows, keys, pos, hit


def sorted_voxel_keys(layout: CellLayout, points: np.ndarray, grid: float) -> Tuple[np.ndarray, np.ndarray]:
    """The table-free part of :func:`lookup_arrays`: ``(rows (n,), keys (n,))`` int64, the rows of the
    finite points of ``points`` ``(N, 3)`` float32 sorted by their voxel keys in ``layout``
    (ascending rows within a voxel), and those keys."""
    pts = np.asarray(points, np.float32).reshape(-1, 3)
    rows, every = finite_rows(pts)
    keys = layout.keys(voxel_coords(pts if every else take_rows(pts, rows), grid))
    keys, order = sort_stable(keys)  # stable: a voxel's rows stay ascending
    return rows[order], keys


@dataclass
class PointLookup:
    """A point array's voxels in a :class:`KeyTable` (see :meth:`KeyTable.lookup`).

    Attributes:
        points: ``(N, 3)`` float32 a copy of the points looked up (to recognise them).
        grid: the grid voxel size of the keys.
        rows: ``(n,)`` int64 the rows of its finite points, sorted by voxel key (ascending rows
            within a voxel).
        keys: ``(n,)`` int64 their voxel keys in the table's layout (sorted).
        pos: ``(n,)`` int64 ``searchsorted(table.keys, keys)``.
        hit: ``(n,)`` bool whether the table holds the key at ``pos``.
    """

    points: np.ndarray
    grid: float
    rows: np.ndarray
    keys: np.ndarray
    pos: np.ndarray
    hit: np.ndarray


@dataclass
class CellDirectory:
    """The occupied cells of a :class:`KeyTable`, in key order.

    Attributes:
        cell_keys: ``(U,)`` int64 sorted cell keys (a table key without its in-cell bits).
        starts: ``(U + 1,)`` int64 first table position of each cell, then ``len(table)``.

    Searching ``U`` cell keys instead of ``M`` voxel keys (fewer, and small enough for the
    CPU caches) is what makes the per-frame cell lookups cheap.
    """

    cell_keys: np.ndarray
    starts: np.ndarray

    @staticmethod
    def of(table: "KeyTable") -> "CellDirectory":
        """The directory of a table's sorted keys."""
        return CellDirectory.of_keys(table.keys, table.layout)

    @staticmethod
    def of_keys(keys: np.ndarray, layout: "CellLayout") -> "CellDirectory":
        """The directory of sorted unique keys ``(M,)`` int64 of ``layout``."""
        cid = keys >> sum(layout.sub_bits)
        first = run_starts(cid)
        starts = np.empty(len(first) + 1, np.int64)
        starts[:-1], starts[-1] = first, len(cid)
        return CellDirectory(cid[first], starts)

    def label_range(self, labels: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Per-cell smallest non-negative and largest label ``(U,)`` of ``labels`` ``(M,)`` (table order).

        A cell without a non-negative label gets ``min = int64 max`` and ``max < 0``."""
        if not len(self.cell_keys):
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        labels = np.asarray(labels, np.int64)
        first = self.starts[:-1]
        big = np.iinfo(np.int64).max
        # most cells hold one label value: their range is their first entry's. Only the cells where
        # the value changes between neighbouring entries are reduced, over their own entries (a
        # reduceat over all cells costs ~25 ns per cell; this, ~3 passes over the labels)
        head = labels[first]
        lmax = head.copy()
        lmin = np.where(head >= 0, head, big)
        change = np.flatnonzero(labels[1:] != labels[:-1]) + 1  # entries unlike the previous one
        cell_of = np.searchsorted(self.starts, change, side="right") - 1
        mixed = cell_of[change != self.starts[cell_of]]  # changes inside a cell, ascending cells
        if len(mixed):
            mixed = mixed[run_starts(mixed)]
            count = self.starts[mixed + 1] - self.starts[mixed]
            sub = np.take(labels, expand_ranges(self.starts[mixed], count), mode="clip")
            seg = offsets_of(count)
            lmax[mixed] = np.maximum.reduceat(sub, seg)
            lmin[mixed] = np.minimum.reduceat(np.where(sub >= 0, sub, big), seg)
        return lmin, lmax


class VoxelIndex:
    """Key tables over one set of unique grid voxels, one per requested cell size.

    The owner (the accumulator) keeps its own table (the first one) up to date and calls
    :meth:`renumber` after each change of its rows; consumers ask :meth:`table` for a cell
    size: the first request builds that table from ``coords_fn`` (one sort), later frames
    keep it up to date incrementally.

    Args:
        grid: grid voxel size in metres.
        coords_fn: returns ``((M, 3) int64 coords, (M,) int64 slots)`` of every
            live voxel (used only to build a newly requested table).
    """

    def __init__(self, grid: float, coords_fn) -> None:
        self.grid = float(grid)
        self._coords_fn = coords_fn
        self.tables: Dict[Tuple[int, int, int], KeyTable] = {}

    def cells_for(self, size: Sequence[float]) -> Tuple[int, int, int]:
        """Cell size in metres ``(3,)`` -> grid voxels per axis (rounded up, >= 1)."""
        return tuple(max(1, int(math.ceil(float(s) / self.grid - 1e-9))) for s in size)  # type: ignore[return-value]

    def table(self, k: Tuple[int, int, int]) -> KeyTable:
        """The table for cells of ``k`` grid voxels (built on first request)."""
        k = tuple(int(v) for v in k)
        tab = self.tables.get(k)
        if tab is None:
            tab = KeyTable(CellLayout(k))
            coords, slots = self._coords_fn()
            tab.build(coords, slots)
            self.tables[k] = tab
        return tab

    def any_table(self, k: Tuple[int, int, int]) -> KeyTable:
        """The first table built (the owner's primary), else the table for cells of ``k``."""
        return next(iter(self.tables.values())) if self.tables else self.table(k)

    def _others(self, known: Optional[KeyTable]):
        return [t for t in self.tables.values() if t is not known]

    def renumber(self, known: Optional[KeyTable], new_row_of, added_rows: np.ndarray, added_coords_fn) -> None:
        """The owner rewrote its rows: every table but ``known`` (the owner's own, already up to
        date) follows. ``new_row_of(rows)`` maps ``(n,)`` int64 old rows to their new rows (-1: the
        voxel left); ``added_rows`` ``(a,)`` int64 are the rows of voxels new to the index, whose
        grid coordinates ``added_coords_fn()`` returns (called only when another table exists)."""
        others = self._others(known)
        if not others:
            return
        coords = added_coords_fn() if len(added_rows) else None
        for tab in others:
            rows = new_row_of(tab.slots)
            keep = rows >= 0
            tab.keys, tab.slots = tab.keys[keep], rows[keep]  # the keys stay sorted: only entries leave
            if coords is not None:
                tab.insert(coords, added_rows)

    @property
    def nbytes(self) -> int:
        return sum(t.nbytes for t in self.tables.values())


DENSE_CELLS_MAX = 1 << 22
"""Largest bounding box (in cells) that :func:`cell_slots` indexes with a dense array (16 MB of int32)."""


def cell_slots(known: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Index of each of ``cells`` ``(n, 3)`` int64 in ``known`` ``(U, 3)`` int64 (distinct cells), or -1.

    A few thousand known cells (the densifier's selected voxels) are looked up by a dense int32
    array over their bounding box: one gather per query instead of a binary search. Boxes beyond :data:`DENSE_CELLS_MAX` cells fall back to a sorted search."""
    cells = np.asarray(cells, np.int64).reshape(-1, 3)
    known = np.asarray(known, np.int64).reshape(-1, 3)
    out = np.full(len(cells), -1, np.int64)
    if not len(known) or not len(cells):
        return out
    lo = known.min(axis=0)
    dims = known.max(axis=0) - lo + 1
    if int(np.prod(dims)) > DENSE_CELLS_MAX:
        sorted_keys, order = sort_stable(pack_keys(known))
        at, found = locate_keys(sorted_keys, pack_keys(cells))
        out[found] = order[at[found]]
        return out
    dense = np.full(int(np.prod(dims)), -1, np.int32)
    rel = known - lo
    dense[(rel[:, 0] * dims[1] + rel[:, 1]) * dims[2] + rel[:, 2]] = np.arange(len(known), dtype=np.int32)
    flat = None
    inside = None
    for ax in range(3):  # one axis at a time: no (n, 3) temporaries
        c = cells[:, ax] - lo[ax]
        ok = (c >= 0) & (c < dims[ax])
        inside = ok if inside is None else inside & ok
        flat = c if flat is None else flat * dims[ax] + c
    rows = np.flatnonzero(inside)
    out[rows] = np.take(dense, flat[rows], mode="clip")
    return out


def expand_ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Concatenate ``arange(s, s + c)`` for every pair: ``(sum(counts),)`` int64, vectorised."""
    counts = np.asarray(counts, np.int64)
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    nz = counts > 0
    s, c = np.asarray(starts, np.int64)[nz], counts[nz]
    out = np.ones(total, np.int64)
    ends = np.cumsum(c)
    out[0] = s[0]
    # at the start of each run jump from the previous run's last value to the new start
    out[ends[:-1]] = s[1:] - (s[:-1] + c[:-1] - 1)
    return np.cumsum(out)
