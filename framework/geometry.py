"""Shared voxel hashing, key packing and radius-search helpers (numpy, vectorised).

Conventions:

* A *grid* of size ``g`` maps a point ``p`` to integer voxel coordinates
  ``floor(p / g)`` (int64, ``(N, 3)``).
* A *cell* is a box of ``k = (kx, ky, kz)`` grid voxels (``k`` integers >= 1),
  aligned on the origin, so every grid voxel lies in exactly one cell.
* :func:`pack_cell_keys` packs ``(cell, position-of-the-voxel-inside-the-cell)``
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
from typing import Dict, Iterator, Sequence, Tuple

import numpy as np

from labelprop.errors import DataError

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


def pack_keys(coords: np.ndarray) -> np.ndarray:
    """``(N, 3)`` int64 voxel coordinates -> ``(N,)`` int64 keys (lexicographic x, y, z order)."""
    c = np.asarray(coords, dtype=np.int64) + PACK_BIAS
    return (c[:, 0] << (2 * AXIS_BITS)) | (c[:, 1] << AXIS_BITS) | c[:, 2]


def unpack_keys(keys: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pack_keys`: ``(N,)`` int64 -> ``(N, 3)`` int64."""
    mask = (1 << AXIS_BITS) - 1
    k = np.asarray(keys, dtype=np.int64)
    return np.stack([(k >> (2 * AXIS_BITS)) & mask, (k >> AXIS_BITS) & mask, k & mask], axis=1) - PACK_BIAS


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
        return np.floor_divide(coords, np.asarray(self.k, dtype=np.int64))

    def pack(self, cells: np.ndarray, sub: np.ndarray) -> np.ndarray:
        """Pack ``(N, 3)`` cell coords and ``(N, 3)`` in-cell positions into ``(N,)`` int64 keys."""
        cb, sb = self.cell_bits, self.sub_bits
        c = cells.astype(np.int64) + np.array([1 << (b - 1) for b in cb], dtype=np.int64)
        key = c[:, 0]
        key = (key << cb[1]) | c[:, 1]
        key = (key << cb[2]) | c[:, 2]
        s = sub.astype(np.int64)
        key = (key << sb[0]) | s[:, 0]
        key = (key << sb[1]) | s[:, 1]
        key = (key << sb[2]) | s[:, 2]
        return key

    def keys(self, coords: np.ndarray) -> np.ndarray:
        """``(N, 3)`` grid voxel coords -> ``(N,)`` unique-per-voxel keys, sorted by cell."""
        coords = np.asarray(coords, dtype=np.int64)
        cells = self.cells(coords)
        return self.pack(cells, coords - cells * np.asarray(self.k, dtype=np.int64))

    def cell_range(self, cells: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Smallest and largest key of the voxels of each cell ``(N, 3)`` -> two ``(N,)`` int64."""
        n = len(cells)
        lo = self.pack(cells, np.zeros((n, 3), np.int64))
        top = np.array([(1 << b) - 1 for b in self.sub_bits], dtype=np.int64)
        hi = self.pack(cells, np.broadcast_to(top, (n, 3)))
        return lo, hi


class KeyTable:
    """A sorted table ``key -> slot`` with unique keys, updated incrementally.

    Updates are merges (:meth:`insert`) and deletions (:meth:`remove`) of sorted
    runs: O(M) memory moves plus O(n log M) searches for ``n`` changed entries,
    never a re-sort or re-hash of the whole table.

    Attributes:
        layout: the key layout (cell size in grid voxels).
        keys: ``(M,)`` int64 sorted unique keys.
        slots: ``(M,)`` int64 row of each key in the owner's arrays.
    """

    def __init__(self, layout: CellLayout) -> None:
        self.layout = layout
        self.keys = np.zeros(0, np.int64)
        self.slots = np.zeros(0, np.int64)

    def __len__(self) -> int:
        return len(self.keys)

    @property
    def nbytes(self) -> int:
        return self.keys.nbytes + self.slots.nbytes

    def build(self, coords: np.ndarray, slots: np.ndarray) -> None:
        """Replace the table by ``(N, 3)`` grid coords (unique voxels) and their ``(N,)`` slots."""
        keys = self.layout.keys(coords)
        order = np.argsort(keys, kind="stable")
        self.keys, self.slots = keys[order], np.asarray(slots, np.int64)[order]

    def find(self, keys: np.ndarray) -> np.ndarray:
        """``(n,)`` int64 position of each key in the table, -1 when absent."""
        pos = np.searchsorted(self.keys, keys)
        pos_c = np.minimum(pos, max(len(self.keys) - 1, 0))
        hit = (pos < len(self.keys)) & (self.keys[pos_c] == keys) if len(self.keys) else np.zeros(len(keys), bool)
        return np.where(hit, pos, -1)

    def insert(self, coords: np.ndarray, slots: np.ndarray) -> None:
        """Add entries for voxels not yet in the table (``(n, 3)`` coords, ``(n,)`` slots)."""
        if not len(coords):
            return
        keys = self.layout.keys(coords)
        order = np.argsort(keys, kind="stable")
        keys, slots = keys[order], np.asarray(slots, np.int64)[order]
        pos = np.searchsorted(self.keys, keys)
        self.keys = np.insert(self.keys, pos, keys)
        self.slots = np.insert(self.slots, pos, slots)

    def remove(self, coords: np.ndarray) -> None:
        """Delete the entries of ``(n, 3)`` voxels (absent ones are ignored)."""
        if not len(coords):
            return
        pos = self.find(self.layout.keys(coords))
        pos = pos[pos >= 0]
        if len(pos):
            self.keys = np.delete(self.keys, pos)
            self.slots = np.delete(self.slots, pos)

    def reassign(self, coords: np.ndarray, slots: np.ndarray) -> None:
        """Point the entries of ``(n, 3)`` existing voxels at new ``(n,)`` slots."""
        if not len(coords):
            return
        pos = self.find(self.layout.keys(coords))
        if (pos < 0).any():
            raise RuntimeError("KeyTable.reassign: voxel not in the table (index out of sync)")
        self.slots[pos] = slots


class VoxelIndex:
    """Key tables over one set of unique grid voxels, one per requested cell size.

    The owner (the accumulator) calls :meth:`insert`, :meth:`remove` and
    :meth:`reassign` with grid coordinates; consumers ask :meth:`table` for a
    cell size: the first request builds that table from ``coords_fn`` (one
    sort), later frames keep it up to date incrementally.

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

    def insert(self, coords: np.ndarray, slots: np.ndarray) -> None:
        for tab in self.tables.values():
            tab.insert(coords, slots)

    def remove(self, coords: np.ndarray) -> None:
        for tab in self.tables.values():
            tab.remove(coords)

    def reassign(self, coords: np.ndarray, slots: np.ndarray) -> None:
        for tab in self.tables.values():
            tab.reassign(coords, slots)

    @property
    def nbytes(self) -> int:
        return sum(t.nbytes for t in self.tables.values())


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


def radius_pairs(
    table: KeyTable,
    grid: float,
    ref_points: np.ndarray,
    queries: np.ndarray,
    radius: float,
    max_pairs: int = 4_000_000,
) -> Iterator[Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Exact radius search of ``queries`` in the points a :class:`KeyTable` indexes.

    Yields chunks ``(rows (n_c,) int64, pair_row (p,) int64, ref_slot (p,) int64,
    d2 (p,) float32)``: the chunk's query indices, and for every pair with
    ``|q - r| <= radius`` (each exactly once) its position in ``rows``, the
    reference slot and the squared distance. Queries of a chunk are contiguous in
    cell order, so per-chunk accumulators stay small and cache-friendly.

    The table's cells must be at least ``radius`` wide on each axis, so that a
    query's ball lies in the 27 cells around the query's own cell. Queries are
    grouped by cell; each group's 27 cells are 9 contiguous key ranges (one per
    ``(dx, dy)`` column, ``dz`` in -1..1), looked up with 18 ``searchsorted`` calls
    on sorted needles.

    Args:
        table: key table over ``ref_points`` rows (``table.slots``).
        grid: grid voxel size the table's keys use.
        ref_points: ``(M, 3)`` float32 points addressed by the table's slots.
        queries: ``(N, 3)`` float32 query points.
        radius: search radius (metres).
        max_pairs: candidate pairs per chunk (memory bound).
    """
    layout = table.layout
    cell_m = np.asarray(layout.k, np.float64) * grid
    if (cell_m < radius - 1e-9).any():
        raise ValueError(f"radius {radius} exceeds the table's cell {tuple(cell_m)}")
    n = len(queries)
    if n == 0 or len(table) == 0:
        return
    q = np.asarray(queries, np.float32)
    qcells = layout.cells(voxel_coords(q, grid))
    qkeys = layout.pack(qcells, np.zeros_like(qcells))
    order = np.argsort(qkeys, kind="stable")
    sk = qkeys[order]
    starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    gcount = np.diff(np.r_[starts, n])
    gcells = qcells[order[starts]]
    g = len(starts)
    # 9 columns per group: [lo key of (cx+dx, cy+dy, cz-1), hi key of (cx+dx, cy+dy, cz+1)]
    col_lo = np.empty((g, 9), np.int64)
    col_hi = np.empty((g, 9), np.int64)
    c = 0
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            lo_cells = gcells + np.array([dx, dy, -1], np.int64)
            hi_cells = gcells + np.array([dx, dy, 1], np.int64)
            lo_key, _ = layout.cell_range(lo_cells)
            _, hi_key = layout.cell_range(hi_cells)
            col_lo[:, c] = np.searchsorted(table.keys, lo_key, side="left")
            col_hi[:, c] = np.searchsorted(table.keys, hi_key, side="right")
            c += 1
    col_cnt = col_hi - col_lo
    gcand = col_cnt.sum(axis=1)  # candidates per group
    r2 = np.float32(radius * radius)
    ref = np.asarray(ref_points, np.float32)
    qT = q.T.copy()  # (3, N) contiguous coordinate rows
    # split groups into sub-groups of at most `width` queries sharing the group's candidates, then
    # process sub-groups of equal size k together: the k queries x candidates distances are a dense
    # (k, C) broadcast instead of gathered pairs
    width = 8
    nsub = (gcount + width - 1) // width
    sub_group = np.repeat(np.arange(g), nsub)
    first_in_group = np.r_[0, np.cumsum(nsub)[:-1]]
    sub_rank = np.arange(len(sub_group)) - first_in_group[sub_group]
    sub_start = starts[sub_group] + sub_rank * width
    sub_size = np.minimum(width, gcount[sub_group] - sub_rank * width)
    for k in range(1, width + 1):
        subs = np.flatnonzero(sub_size == k)
        if not len(subs):
            continue
        grp = sub_group[subs]
        m = gcand[grp]
        cum = np.cumsum(m * k)
        n_chunks = int(cum[-1] // max_pairs) + 1
        cuts = np.searchsorted(cum, np.arange(1, n_chunks) * max_pairs, side="left") + 1
        edges = np.unique(np.clip(np.r_[0, cuts, len(subs)], 0, len(subs)))
        for a, b in zip(edges[:-1].tolist(), edges[1:].tolist()):
            gs = grp[a:b]
            mc = m[a:b]
            cand = expand_ranges(col_lo[gs].ravel(), col_cnt[gs].ravel())
            if not len(cand):
                continue
            cslot = table.slots[cand]
            cpts = ref[cslot].T.copy()  # (3, C) contiguous rows
            # (k, S) query rows of these sub-groups, in cell order
            rows = order[sub_start[subs[a:b]][None, :] + np.arange(k)[:, None]]
            d2 = None
            for ax in range(3):
                diff = np.repeat(qT[ax][rows], mc, axis=1)  # (k, C)
                np.subtract(cpts[ax][None, :], diff, out=diff)
                np.multiply(diff, diff, out=diff)
                if d2 is None:
                    d2 = diff
                else:
                    d2 += diff
            ncand = d2.shape[1]
            flat = np.flatnonzero(d2 <= r2)
            jj = flat // ncand
            cc = flat - jj * ncand
            owner = np.repeat(np.arange(b - a), mc)
            yield rows.ravel(), jj * (b - a) + owner[cc], cslot[cc], d2.ravel()[flat]


def brute_force_pairs(ref_points: np.ndarray, queries: np.ndarray, radius: float) -> set:
    """Reference implementation for tests: set of ``(query, ref)`` pairs within ``radius``."""
    d2 = ((queries[:, None, :].astype(np.float64) - ref_points[None, :, :].astype(np.float64)) ** 2).sum(-1)
    qi, ri = np.nonzero(d2 <= radius * radius)
    return set(zip(qi.tolist(), ri.tolist()))
