"""The fast propagator's exact cell-based radius search (numpy, vectorised).

A query's ball of the vote radius lies in the 27 cells around its own cell of a
:class:`~labelprop.geometry.KeyTable` whose cells are at least the radius wide. Queries are
grouped by cell (:func:`cell_plan`: each group's 27 cells are 9 contiguous key ranges, one per
``(dx, dy)`` column); :func:`radius_blocks` cuts the groups into dense ``(k, Cn)`` blocks of
query-candidate pairs. :class:`CellLabelRanges` and :class:`LabelBoxes` bound the labels of the
voters that may reach a query, which lets :mod:`~labelprop.builtin.propagator.fast` settle the
queries with a single label in reach without weighing their votes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Iterator, Optional, Sequence, Tuple

import numpy as np

from labelprop.geometry import (
    CellDirectory, KeyTable, expand_ranges, locate_keys, offsets_of, run_lengths, run_ranks, run_starts, sort_stable,
    voxel_coords,
)


def reduce_columns(ufunc: np.ufunc, a: np.ndarray) -> np.ndarray:
    """``ufunc.reduce(a, axis=1)`` ``(g,)`` of a 2-D ``(g, c)`` array with a few columns (a plan's 9),
    one column at a time (numpy's reduction over short rows is slower than these few passes)."""
    out = a[:, 0].copy()
    for j in range(1, a.shape[1]):
        ufunc(out, a[:, j], out=out)
    return out


@dataclass
class CellBlock:
    """One chunk of an exact cell-based radius search (see :func:`radius_blocks`).

    ``k`` queries of each of ``S`` sub-groups share the candidates of their cell's
    27-cell neighbourhood; candidates of the ``S`` sub-groups are concatenated.

    Attributes:
        rows: ``(k, S)`` int64 query indices (column ``s`` = sub-group ``s``).
        cand: ``(Cn,)`` int64 positions in the table (``table.slots[cand]`` are the
            reference rows), sub-group by sub-group.
        counts: ``(S,)`` int64 candidates per sub-group (``counts.sum() == Cn``).
    """

    rows: np.ndarray
    cand: np.ndarray
    counts: np.ndarray

    def owner(self, scale: int = 1) -> np.ndarray:
        """``(Cn,)`` int64 sub-group of each candidate, times ``scale``."""
        return np.repeat(np.arange(0, len(self.counts) * scale, scale, dtype=np.int64), self.counts)


@dataclass
class CellPlan:
    """Queries grouped by table cell, with the 9 key ranges of each group's 27 cells.

    Attributes:
        order: ``(N,)`` int64 query indices sorted by voxel key (hence by cell).
        starts: ``(g,)`` int64 first position in ``order`` of each group.
        gcount: ``(g,)`` int64 queries per group.
        col_lo: ``(g, 9)`` int64 first table position of each column
            ``(cx + dx, cy + dy, cz - 1 .. cz + 1)``, column index ``3 * (dx + 1) + (dy + 1)``.
        col_cnt: ``(g, 9)`` int64 table entries of each column.
        col_cell, col_ncell: ``(g, 9)`` int64 first directory cell of each column and its
            number of occupied cells (0..3), see :class:`CellDirectory`.
        cell_key: ``(g,)`` int64 each group's own cell key (a table key without its in-cell bits).
        label_min, label_max: ``(g,)`` int64 label range over each group's 27 cells
            (see :meth:`with_labels`), or None.
    """

    order: np.ndarray
    starts: np.ndarray
    gcount: np.ndarray
    col_lo: np.ndarray
    col_cnt: np.ndarray
    col_cell: np.ndarray
    col_ncell: np.ndarray
    cell_key: np.ndarray
    label_min: Optional[np.ndarray] = None
    label_max: Optional[np.ndarray] = None

    _PER_GROUP = ("col_lo", "col_cnt", "col_cell", "col_ncell", "cell_key", "label_min", "label_max")

    def subset(self, active: np.ndarray, only: Optional[Sequence[str]] = None) -> "CellPlan":
        """The plan of the queries with ``active`` ``(N,)`` bool set (no new searches). ``only``: the
        per-group fields to keep (e.g. ``("col_lo", "col_cnt")``, what :func:`radius_blocks` reads
        without labels); the others are None in the result."""
        at = np.flatnonzero(active[self.order])  # positions in ``order`` of the queries kept
        order = self.order[at]
        if 8 * len(at) < len(self.order):  # a few queries: search their groups rather than label all
            gid = np.searchsorted(self.starts, at, side="right") - 1
        else:
            gid = np.repeat(np.arange(len(self.starts)), self.gcount)[at]
        first = run_starts(gid)
        groups = gid[first]
        # np.take along axis 0: fancy indexing of the (g, 9) rows is ~4x slower
        per_group = {name: (np.take(getattr(self, name), groups, axis=0) if only is None or name in only else None)
                     for name in self._PER_GROUP if getattr(self, name) is not None}
        return replace(self, order=order, starts=first, gcount=run_lengths(first, len(order)),
                       **per_group)

    def with_labels(self, table: KeyTable, labels: np.ndarray,
                    ranges: Optional["CellLabelRanges"] = None) -> "CellPlan":
        """This plan plus each group's label range over its 27 cells (``labels`` ``(M,)`` int64 in
        table order; negative labels ignored; no valid label: ``min > max``). Labels are reduced
        per cell first, so each group reads at most 27 cell values, not its candidates
        (``ranges``: that per-cell reduction, :meth:`CellLabelRanges.of`, if at hand)."""
        if ranges is None:
            ranges = CellLabelRanges.of(table.directory(), labels)
        u = ranges.win_max.shape[1] - 2
        flat = np.minimum(self.col_cell, u + 1) + self.col_ncell * (u + 2)  # (g, 9)
        g_max = reduce_columns(np.maximum, np.take(ranges.win_max, flat, mode="clip"))
        g_min = reduce_columns(np.minimum, np.take(ranges.win_min, flat, mode="clip"))
        return replace(self, label_min=g_min, label_max=g_max)

    def own_cells(self, table: KeyTable) -> "CellPlan":
        """The same groups with each group's candidates cut down to its own cell (an inexact search:
        for the propagator's first pass, whose decisions hold whatever the other cells add).
        Label ranges, when present, stay those of the full 27-cell neighbourhood."""
        directory = table.directory()
        lo = np.zeros_like(self.col_lo)
        cnt = np.zeros_like(self.col_cnt)
        if len(directory.cell_keys) and len(self.cell_key):
            i, hit = locate_keys(directory.cell_keys, self.cell_key)
            i = np.minimum(i, len(directory.cell_keys) - 1)
            lo[:, 4] = np.where(hit, directory.starts[i], 0)
            cnt[:, 4] = np.where(hit, directory.starts[i + 1] - directory.starts[i], 0)
        return replace(self, col_lo=lo, col_cnt=cnt)

    def cells_of(self, groups: np.ndarray, num_cells: int) -> np.ndarray:
        """Sorted directory indices ``(c,)`` int64 of the occupied cells in the 27-cell
        neighbourhoods of ``groups`` ``(G,)`` (``num_cells``: the directory's size)."""
        mask = np.zeros(num_cells + 1, bool)
        mask[expand_ranges(np.take(self.col_cell, groups, axis=0).ravel(),
                           np.take(self.col_ncell, groups, axis=0).ravel())] = True
        return np.flatnonzero(mask[:num_cells])


@dataclass
class CellLabelRanges:
    """The label range of every cell of a :class:`CellDirectory` and of every run of 2 or 3
    consecutive cells (a :class:`CellPlan` column is 0 to 3 consecutive cells from ``col_cell``),
    computed once per frame over the directory, so that each of a plan's ``g x 9`` columns reads one
    value instead of three and needs no emptiness mask.

    Attributes:
        win_min, win_max: ``(4, U + 2)`` int64; row ``n``, column ``u``: the smallest non-negative
            and the largest label of cells ``u .. u + n - 1`` (row 0 and the last two columns: empty,
            ``int64 max`` and -1).
    """

    win_min: np.ndarray
    win_max: np.ndarray

    @property
    def cell_range(self) -> Tuple[np.ndarray, np.ndarray]:
        """``(min (U,), max (U,))``, as :meth:`CellDirectory.label_range` gives them (views)."""
        return self.win_min[1, :-2], self.win_max[1, :-2]

    @staticmethod
    def of(directory: CellDirectory, labels: np.ndarray,
           out: Optional[Tuple[np.ndarray, np.ndarray]] = None) -> "CellLabelRanges":
        """The ranges of table-ordered ``labels`` ``(M,)`` int64, into ``out`` (two ``(4, U + 2)``
        int64 arrays, e.g. shared ones) when given."""
        cell_min, cell_max = directory.label_range(np.asarray(labels, np.int64))
        u = len(cell_min)
        if out is None:
            out = (np.empty((4, u + 2), np.int64), np.empty((4, u + 2), np.int64))
        win_min, win_max = out
        win_min.fill(np.iinfo(np.int64).max)
        win_max.fill(-1)
        win_max[1, :u], win_min[1, :u] = cell_max, cell_min
        for n in (2, 3):
            win_max[n, :u] = win_max[n - 1, :u]
            np.maximum(win_max[n, :u], win_max[1, n - 1:u + n - 1], out=win_max[n, :u])
            win_min[n, :u] = win_min[n - 1, :u]
            np.minimum(win_min[n, :u], win_min[1, n - 1:u + n - 1], out=win_min[n, :u])
        return CellLabelRanges(win_min, win_max)


@dataclass
class LabelBoxes:
    """Bounding boxes of each label's points in each cell of a :class:`CellDirectory`.

    Entries are grouped by cell in directory order: the entries of cell ``u`` are
    ``entry_start[u] .. entry_start[u + 1]`` (none for a cell without a labelled point,
    one for a single-label cell, one per label for a mixed cell). The entries of a
    directory range of cells (a column of :class:`CellPlan`) are therefore one range too.

    Attributes:
        entry_start: ``(U + 1,)`` int64.
        label: ``(E,)`` int64 the entry's label.
        lo, hi: ``(3, E)`` float32 a box holding the cell's points with that label (exactly
            their extent in a mixed cell, the extent of all the cell's points in a single-label
            cell; see :meth:`of`).
        reach2: ``(E,)`` float32 the largest squared reach (prefilter radius) of the entry's points,
            or None (every point reaches as far as the ``r2`` given to :meth:`reachable_range`).
    """

    entry_start: np.ndarray
    label: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    reach2: Optional[np.ndarray] = None

    @staticmethod
    def of(directory: "CellDirectory", xyz_t: np.ndarray, labels: np.ndarray,
           cell_range: Optional[Tuple[np.ndarray, np.ndarray]] = None,
           cells: Optional[np.ndarray] = None, reach2: Optional[np.ndarray] = None) -> "LabelBoxes":
        """Boxes from table-ordered ``xyz_t`` ``(3, M)`` float32 and ``labels`` ``(M,)`` int64
        (negative: not counted). ``cell_range``: :meth:`CellDirectory.label_range` of ``labels``,
        when already computed. ``cells``: ``(c,)`` sorted directory indices, the only cells that get
        entries (the others get none); default all. ``reach2``: ``(M,)`` float32 each point's squared
        reach (negative for points that cannot vote), reduced to the entries' :attr:`reach2`.

        A mixed cell's boxes are exactly its labels' extents. A single-label cell's box is the
        extent of *all* its points (unlabelled ones too): a box that holds more is still a bound,
        and it is reduced straight from the table-ordered rows, without gathering them.
        """
        cmin, cmax = cell_range if cell_range is not None else directory.label_range(labels)
        u = len(directory.cell_keys)
        if cells is None:
            cells = np.arange(u)
        first, end = directory.starts[cells], directory.starts[cells + 1]
        has = cmax[cells] >= 0
        single = has & (cmin[cells] == cmax[cells])
        per_cell = np.zeros(u, np.int64)
        per_cell[cells[single]] = 1
        # single-label cells: min / max over [start, end) of each
        s_first, s_end = first[single], end[single]
        s_lo, s_hi = _segment_extents(xyz_t, s_first, s_end)
        s_reach = _segment_extents(reach2[None, :], s_first, s_end)[1][0] if reach2 is not None else None
        # mixed cells (rare: ~2 % of the cells of a drive): labelled rows sorted by (cell, label)
        mixed = cells[has & ~single]
        m_first, m_count = directory.starts[mixed], directory.starts[mixed + 1] - directory.starts[mixed]
        pos = expand_ranges(m_first, m_count)
        lab = np.take(labels, pos, mode="clip")
        cell_of = np.repeat(mixed, m_count)
        keep = lab >= 0
        pos, lab, cell_of = pos[keep], lab[keep], cell_of[keep]
        width = int(lab.max()) + 1 if len(lab) else 1
        mkey = cell_of * width + lab
        mkey, order = sort_stable(mkey)
        pos = pos[order]
        runs = run_starts(mkey)
        m_cell = mkey[runs] // width
        per_cell += np.bincount(m_cell, minlength=u)
        mp = np.take(xyz_t, pos, axis=1, mode="clip")
        m_lo = np.minimum.reduceat(mp, runs, axis=1) if len(runs) else np.zeros((3, 0), np.float32)
        m_hi = np.maximum.reduceat(mp, runs, axis=1) if len(runs) else np.zeros((3, 0), np.float32)
        m_reach = None
        if reach2 is not None:
            m_reach = (np.maximum.reduceat(np.take(reach2, pos, mode="clip"), runs) if len(runs)
                       else np.zeros(0, np.float32))
        # entries in cell order: a single cell's one entry at its start, a mixed cell's in label order
        entry_start = np.zeros(len(per_cell) + 1, np.int64)
        np.cumsum(per_cell, out=entry_start[1:])
        e = int(entry_start[-1])
        label = np.empty(e, np.int64)
        lo = np.empty((3, e), np.float32)
        hi = np.empty((3, e), np.float32)
        reach = np.empty(e, np.float32) if reach2 is not None else None
        at = entry_start[cells[single]]
        label[at], lo[:, at], hi[:, at] = cmax[cells[single]], s_lo, s_hi
        if reach is not None:
            reach[at] = s_reach
        if len(runs):
            at = entry_start[m_cell] + run_ranks(run_lengths(run_starts(m_cell), len(runs)))
            label[at], lo[:, at], hi[:, at] = mkey[runs] % width, m_lo, m_hi
            if reach is not None:
                reach[at] = m_reach
        return LabelBoxes(entry_start, label, lo, hi, reach)

    def reachable_range(self, plan: "CellPlan", groups: np.ndarray, queries_t: np.ndarray,
                        r2: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Labels whose boxes come within ``sqrt(r2)`` of the queries of some plan groups.

        Args:
            plan: the queries' :class:`CellPlan` on the same table.
            groups: ``(G,)`` int64 group indices of ``plan``.
            queries_t: ``(3, N)`` float32 query coordinates.
            r2: squared reach (metres^2) of every point, or with :attr:`reach2` the cap of the
                entries' own reach.

        Returns ``rows`` ``(n,)`` int64 the groups' queries, and per query the smallest and largest
        label ``(n,)`` int64 of the entries whose box is within reach (none: ``min = int64 max``,
        ``max = -1``). A point of label ``L`` within reach of a query has its box within reach, so
        ``min == max`` proves that every such point carries that one label.

        Two steps: the boxes within reach of a group's query box (which holds for every query
        of the group that can reach them), then only those boxes for each query of a group
        whose reachable boxes carry several labels.
        """
        r2 = np.float32(r2)
        gcount = plan.gcount[groups]
        rows = plan.order[expand_ranges(plan.starts[groups], gcount)]
        q = [np.take(queries_t[ax], rows, mode="clip") for ax in range(3)]
        gfirst = offsets_of(gcount)
        cell = np.take(plan.col_cell, groups, axis=0)
        es = np.take(self.entry_start, cell)
        ee = np.take(self.entry_start, cell + np.take(plan.col_ncell, groups, axis=0))
        ent = expand_ranges(es.ravel(), (ee - es).ravel())  # group by group
        per_group = reduce_columns(np.add, ee - es)
        owner = np.repeat(np.arange(len(groups)), per_group)
        box = [(np.minimum.reduceat(q[ax], gfirst)[owner], np.maximum.reduceat(q[ax], gfirst)[owner])
               if len(rows) else (np.zeros(0, np.float32),) * 2 for ax in range(3)]
        reach = self._within(ent, box, self._reach(ent, r2))
        ent, owner = ent[reach], owner[reach]
        g_min, g_max = self._label_range(ent, np.bincount(owner, minlength=len(groups)))
        lmin, lmax = np.repeat(g_min, gcount), np.repeat(g_max, gcount)
        # queries of groups with several labels in reach: each query against its group's boxes in reach
        several = np.flatnonzero(g_min < g_max)
        if len(several):
            n_ent = np.bincount(owner, minlength=len(groups))
            e_first = offsets_of(n_ent)
            sel = expand_ranges(gfirst[several], gcount[several])  # positions in `rows`
            per_q = np.repeat(n_ent[several], gcount[several])
            ent_q = np.take(ent, expand_ranges(np.repeat(e_first[several], gcount[several]), per_q), mode="clip")
            at = np.repeat(sel, per_q)
            pts = [(np.take(q[ax], at, mode="clip"),) * 2 for ax in range(3)]
            reach_q = self._within(ent_q, pts, self._reach(ent_q, r2))
            lmin[sel], lmax[sel] = self._label_range(ent_q[reach_q], np.bincount(
                np.repeat(np.arange(len(sel)), per_q)[reach_q], minlength=len(sel)))
        return rows, lmin, lmax

    def _reach(self, ent: np.ndarray, r2: np.float32):
        """The squared reach of entries ``ent``: their own (:attr:`reach2`, at most ``r2``), else ``r2``."""
        if self.reach2 is None:
            return r2
        return np.minimum(np.take(self.reach2, ent, mode="clip"), r2)

    def _within(self, ent: np.ndarray, box, r2) -> np.ndarray:
        """``(p,)`` bool: entry box ``ent[i]`` within ``sqrt(r2)`` (a scalar, or ``(p,)`` per entry) of
        box ``i`` (``box``: per axis ``(lo, hi)`` ``(p,)`` float32; a point is a box with ``lo == hi``)."""
        d2 = None
        zero = np.zeros(len(ent), np.float32)  # maximum against an array: ~5x faster than against a scalar
        for ax, (lo, hi) in enumerate(box):
            gap = np.maximum(np.take(self.lo[ax], ent, mode="clip") - hi, lo - np.take(self.hi[ax], ent, mode="clip"))
            np.maximum(gap, zero, out=gap)
            gap *= gap
            d2 = gap if d2 is None else d2 + gap
        return d2 <= r2 if d2 is not None else np.zeros(0, bool)

    def _label_range(self, ent: np.ndarray, counts: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Smallest and largest label ``(s,)`` int64 of consecutive runs of ``counts`` ``(s,)`` entries
        (empty run: ``int64 max`` and -1)."""
        big = np.iinfo(np.int64).max
        lmin = np.full(len(counts), big, np.int64)
        lmax = np.full(len(counts), -1, np.int64)
        has = counts > 0
        if has.any():
            lab = np.take(self.label, ent, mode="clip")
            seg = offsets_of(counts)[has]
            lmin[has] = np.minimum.reduceat(lab, seg)
            lmax[has] = np.maximum.reduceat(lab, seg)
        return lmin, lmax


def _segment_extents(xyz_t: np.ndarray, first: np.ndarray, end: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Per-axis min and max ``(3, s)`` float32 of the columns ``first[i] .. end[i] - 1`` of ``xyz_t``
    ``(3, M)`` (``s`` non-empty, ascending, disjoint segments). Segments that cover most of their span
    are reduced in place (one reduceat over interleaved (start, end) indices, the gaps' results
    dropped); sparse ones (a split frame's part reads every other block of cells) are gathered first,
    so that the gaps are not read."""
    if not len(first):
        return np.zeros((3, 0), np.float32), np.zeros((3, 0), np.float32)
    m = xyz_t.shape[1]
    count = end - first
    if 2 * int(count.sum()) < int(end[-1] - first[0]):
        seg = offsets_of(count)
        cols = np.take(xyz_t, expand_ranges(first, count), axis=1, mode="clip")
        return np.minimum.reduceat(cols, seg, axis=1), np.maximum.reduceat(cols, seg, axis=1)
    idx = np.stack([first, end], axis=1).ravel()
    if idx[-1] >= m:
        idx = idx[:-1]  # the last segment of a reduceat runs to the end anyway
    return np.minimum.reduceat(xyz_t, idx, axis=1)[:, ::2], np.maximum.reduceat(xyz_t, idx, axis=1)[:, ::2]


def cell_plan(table: KeyTable, grid: float, queries: np.ndarray, radius: float,
              sorted_keys: Optional[np.ndarray] = None) -> CellPlan:
    """Group ``queries`` ``(N, 3)`` by the table's cells and find each group's 9 column ranges.

    The table's cells must be at least ``radius`` wide on each axis, so that a
    query's ball lies in the 27 cells around the query's own cell. Each group's 27
    cells are 9 contiguous key ranges (one per ``(dx, dy)`` column, ``dz`` in
    -1..1), looked up with 9 ``searchsorted`` calls of sorted needles in the
    table's :class:`CellDirectory` (each column ends within 3 entries of its start).
    ``sorted_keys``: the queries' voxel keys when the queries are already in key order.
    """
    layout = table.layout
    cell_m = np.asarray(layout.k, np.float64) * grid
    if (cell_m < radius - 1e-9).any():
        raise ValueError(f"radius {radius} exceeds the table's cell {tuple(cell_m)}")
    q = np.asarray(queries, np.float32).reshape(-1, 3)
    n = len(q)
    if sorted_keys is not None:  # the queries come sorted, with their keys (a PointLookup's)
        order, sk = np.arange(n, dtype=np.int64), np.asarray(sorted_keys, np.int64)
    else:
        qkeys = layout.keys(voxel_coords(q, grid))  # voxel keys, which sort by cell first
        sk, order = sort_stable(qkeys)
    base = sk >> sum(layout.sub_bits)  # cell keys
    starts = run_starts(base)
    base = base[starts]
    gcount = run_lengths(starts, n)
    g = len(starts)
    directory = table.directory()
    # cell keys are bit fields (cx, cy, cz): a neighbour cell's key is the group's key plus a constant
    # (the biased cell coordinates stay inside their fields, see COORD_LIMIT)
    shift_x, shift_y = layout.cell_bits[2] + layout.cell_bits[1], layout.cell_bits[2]
    # column c = 3 * (dx + 1) + (dy + 1): cells (cx + dx, cy + dy, cz - 1 .. cz + 1); all 9 columns of all
    # groups at once, as a (9, g) array (each row sorted, so the search reads the directory in 9 sweeps)
    off = np.array([(c // 3 - 1) * (1 << shift_x) + (c % 3 - 1) * (1 << shift_y) for c in range(9)], np.int64)
    lowest = base[None, :] + (off - 1)[:, None]  # (9, g) key of (.., cz - 1)
    keys = directory.cell_keys
    first = np.searchsorted(keys, lowest.ravel(), side="left")
    # the column's cells are the (at most 3) directory entries from `first` with keys <= (.., cz + 1):
    # three gathers instead of a second search, in the keys padded with 3 keys above any cell's
    last_key = lowest.ravel() + 2
    padded = np.concatenate([keys, np.full(3, np.iinfo(np.int64).max, np.int64)])
    count = (np.take(padded, first, mode="clip") <= last_key).astype(np.int64)
    at = first + 1
    for _ in range(2):
        count += np.take(padded, at, mode="clip") <= last_key
        at += 1
    col_cell = np.ascontiguousarray(first.reshape(9, g).T)  # (g, 9) rows: later steps gather whole groups
    col_ncell = np.ascontiguousarray(count.reshape(9, g).T)
    col_lo = np.take(directory.starts, col_cell)
    return CellPlan(order, starts, gcount, col_lo, np.take(directory.starts, col_cell + col_ncell) - col_lo, col_cell,
                    col_ncell, base)


def radius_blocks(
    table: KeyTable,
    grid: float,
    queries: np.ndarray,
    radius: float,
    max_pairs: int = 4_000_000,
    width: int = 8,
    plan: Optional[CellPlan] = None,
) -> Iterator[CellBlock]:
    """Candidate blocks of an exact radius search of ``queries`` ``(N, 3)`` in a :class:`KeyTable`.

    Every reference point within ``radius`` of a query is among the candidates of
    that query's block column (see :func:`cell_plan` for the cell scheme; pass
    ``plan`` to reuse one). Groups are split into sub-groups of at most ``width``
    queries; sub-groups of equal size ``k`` are batched so that the ``k x Cn``
    query-candidate distances of a block are one dense array of at most about
    ``max_pairs`` entries.
    """
    if len(queries) == 0 or len(table) == 0:
        return
    if plan is None:
        plan = cell_plan(table, grid, queries, radius)
    order, starts, gcount, col_lo, col_cnt = plan.order, plan.starts, plan.gcount, plan.col_lo, plan.col_cnt
    g = len(starts)
    if g == 0:
        return
    gcand = reduce_columns(np.add, col_cnt)  # candidates per group
    nsub = (gcount + width - 1) // width
    sub_group = np.repeat(np.arange(g), nsub)
    sub_rank = run_ranks(nsub)
    sub_start = starts[sub_group] + sub_rank * width
    sub_size = np.minimum(width, gcount[sub_group] - sub_rank * width)
    sub_size[gcand[sub_group] == 0] = 0  # sub-groups without candidates: none of the sizes below
    sizes, by_size = sort_stable(sub_size)  # the sub-groups of each size, ascending (one sort, not one pass per size)
    bounds = np.searchsorted(sizes, np.arange(1, width + 2)).tolist()
    for k in range(1, width + 1):
        subs = by_size[bounds[k - 1]:bounds[k]]
        if not len(subs):
            continue
        grp = sub_group[subs]
        m = gcand[grp]
        cum = np.cumsum(m * k)
        n_chunks = int(cum[-1] // max_pairs) + 1
        edges = [0, len(subs)]  # one chunk, usually: no array calls (their overhead is the step's cost)
        if n_chunks > 1:
            cuts = np.searchsorted(cum, np.arange(1, n_chunks) * max_pairs, side="left") + 1
            edges = sorted({0, len(subs), *np.minimum(cuts, len(subs)).tolist()})
        for a, b in zip(edges[:-1], edges[1:]):
            gs = grp[a:b]
            cand = expand_ranges(np.take(col_lo, gs, axis=0).ravel(), np.take(col_cnt, gs, axis=0).ravel())
            rows = order[sub_start[subs[a:b]][None, :] + np.arange(k)[:, None]]
            yield CellBlock(rows, cand, m[a:b])


def block_sq_dists(block: CellBlock, queries_t: np.ndarray, cand_t: np.ndarray) -> np.ndarray:
    """Squared distances ``(k, Cn)`` float32 between a block's queries and its candidates.

    Args:
        block: the block.
        queries_t: ``(3, N)`` float32 query coordinates (one contiguous row per axis).
        cand_t: ``(3, Cn)`` float32 coordinates of the block's candidates.

    Entry ``[j, c]`` is ``|q - p|^2`` for query ``rows[j, owner[c]]`` and candidate
    ``c``, summed as ``dx^2 + dy^2 + dz^2`` in float32 (the same rounding everywhere).
    """
    d2 = None
    for ax in range(3):
        diff = np.repeat(queries_t[ax][block.rows], block.counts, axis=1)  # (k, Cn)
        np.subtract(cand_t[ax][None, :], diff, out=diff)
        np.multiply(diff, diff, out=diff)
        if d2 is None:
            d2 = diff
        else:
            d2 += diff
    return d2


def prune_block(block: CellBlock, queries_t: np.ndarray, cand_t: np.ndarray,
                r2_c: np.ndarray) -> Tuple[CellBlock, np.ndarray, np.ndarray]:
    """The block without the candidates that reach none of their sub-group's queries, with the kept
    candidates' coordinates ``(3, Cn')`` float32 and squared radii ``(Cn',)`` float32.

    A candidate of sub-group ``s`` is kept when its squared distance to the bounding box of the
    sub-group's queries is at most its own squared radius ``r2_c`` ``(Cn,)`` float32 (candidates
    that cannot vote have ``r2_c < 0`` and go). The box distance is computed with the float32
    operations of :func:`block_sq_dists` in the same order (per axis ``max(lo - c, c - hi, 0)``,
    squared, summed x, y, z); rounding is monotone, so it never exceeds the distance to any query
    in the box: every pair with ``d^2 <= r2`` keeps its candidate, in the same order.
    ``cand_t``: the block's candidate coordinates ``(3, Cn)`` float32."""
    bd2 = None
    zero = np.zeros(len(block.cand), np.float32)  # numpy's maximum against an array is ~5x faster than against a scalar
    for ax in range(3):
        q = queries_t[ax][block.rows]  # (k, s)
        gap = np.repeat(q.min(axis=0), block.counts)  # lo, per candidate
        gap -= cand_t[ax]
        over = np.repeat(q.max(axis=0), block.counts)  # hi
        np.subtract(cand_t[ax], over, out=over)
        np.maximum(gap, over, out=gap)
        np.maximum(gap, zero, out=gap)
        gap *= gap
        bd2 = gap if bd2 is None else np.add(bd2, gap, out=bd2)
    # positions, not a boolean mask: numpy compresses (3, Cn) along axis 1 by a mask 4x slower than it takes
    keep = np.flatnonzero(bd2 <= r2_c)
    bounds = np.zeros(len(block.counts) + 1, np.int64)
    np.cumsum(block.counts, out=bounds[1:])
    counts = np.diff(np.searchsorted(keep, bounds))  # kept candidates per sub-group (keep ascends)
    return (CellBlock(block.rows, np.take(block.cand, keep), counts), np.take(cand_t, keep, axis=1),
            np.take(r2_c, keep))
