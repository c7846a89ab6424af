"""Densifier ``subvoxel``: cluster densification with 4D neighbours (paper, "Cluster densification").

The world is cut into voxels of ``voxel_size`` (x, y) by ``z_size`` (z) metres.
Every voxel a cluster occupies is split into 3 x 3 x 3 sub-voxels. An occupied
sub-voxel at position ``s`` (0, 1, 2 per axis) selects its own voxel and the
neighbours towards the faces it touches: per axis the offsets ``{0}`` plus
``s - 1`` when ``s != 1``, combined over axes. The centre sub-voxel selects its
voxel only, a face sub-voxel 2 voxels, an edge one 4, a corner one 8 (its
voxel, 3 face, 3 edge and 1 corner neighbour) — the paper's figure in 3D.

Each cluster's point set is every current point in its selected voxels
(``context_current``; the paper's "contextual points inferred via the label
propagation module") followed by every reference point in them. With
``context_current=False`` only the cluster's own residual points are taken.

The reference points of the first ``REFERENCE_IN_THREAD`` of the selected voxels are gathered in a
second thread while this one takes the current points and the other reference points (both only
read; the batch is the same as in one thread, docs/performance.md).
"""

from __future__ import annotations

import logging
from typing import NamedTuple, Optional, Tuple

import numpy as np

from labelprop.errors import ConfigError
from labelprop.geometry import (
    CellLayout, KeyTable, VoxelIndex, argsort_stable, cell_slots, expand_ranges, finite_rows, floor_divide_rows, offsets_of,
    pack_keys, take_rows, unique_first_inverse, unique_sorted, voxel_coords,
)
from labelprop.registry import register
from labelprop.stages import Densifier
from labelprop.types import Clusters, PointSetBatch, ReferenceCloud, Scan
from labelprop.workers import InThread, one_torch_thread

log = logging.getLogger(__name__)

REFERENCE_IN_THREAD = 0.7
"""Share of the selected voxels whose reference points a second thread gathers while this one takes the
current points and the rest (the reference side costs ~2.3x the current side on the simulated drive)."""

_BITS = np.array([[bx, by, bz] for bx in (0, 1) for by in (0, 1) for bz in (0, 1)], np.int64)  # (8, 3)


def selected_voxels(cells: np.ndarray, sub: np.ndarray, cluster: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """The sub-voxel rule.

    Args:
        cells: ``(R, 3)`` int64 voxel of each cluster point.
        sub: ``(R, 3)`` int64 sub-voxel position (0..2 per axis) inside it.
        cluster: ``(R,)`` int64 cluster id.

    Returns:
        ``(cluster_id (S,) int64, voxel (S, 3) int64)``: unique selected voxels per
        cluster, sorted by cluster id.
    """
    if not len(cells):
        return np.zeros(0, np.int64), np.zeros((0, 3), np.int64)
    # one int64 key per (cluster, voxel, sub-voxel), so that one 1-D sort finds the distinct ones
    # (np.unique(axis=0) sorts rows, ~5x slower); C-order keys sort like the rows (cluster, x, y, z) would
    # one axis at a time throughout: (R, 3) broadcasts and reductions run 3-element inner loops
    axes = [cells[:, ax] for ax in range(3)]
    lo = [int(a.min()) - 1 for a in axes]  # room for the -1 / +1 neighbours
    dims = (int(cluster.max()) + 1,) + tuple(int(a.max()) - v + 2 for a, v in zip(axes, lo))
    c = [a - v for a, v in zip(axes, lo)]
    sub_code = sub[:, 0] * 9 + sub[:, 1] * 3 + sub[:, 2]
    occ = unique_sorted(np.ravel_multi_index((cluster, c[0], c[1], c[2], sub_code), dims + (27,)))
    cid, vx, vy, vz, sv = np.unravel_index(occ, dims + (27,))
    # the 8 neighbour offsets of each occupied sub-voxel: per axis 0 or (position - 1), (U, 8) each
    nb = [v[:, None] + _BITS[None, :, ax] * (s[:, None] - 1)
          for ax, (v, s) in enumerate(((vx, sv // 9), (vy, (sv // 3) % 3), (vz, sv % 3)))]
    sel = unique_sorted(np.ravel_multi_index((np.repeat(cid, 8), nb[0].ravel(), nb[1].ravel(), nb[2].ravel()), dims))
    sid, sx, sy, sz = np.unravel_index(sel, dims)
    out = np.empty((len(sel), 3), np.int64)
    for ax, (v, base) in enumerate(zip((sx, sy, sz), lo)):
        np.add(v, base, out=out[:, ax])
    return sid.astype(np.int64), out


@register("densifier", "subvoxel")
class SubvoxelDensifier(Densifier):
    """Args:
    voxel_size: x/y voxel size in metres (paper: 2 m).
    z_size: z voxel size in metres; 0 means ``voxel_size`` (paper: cubic 2 m
        voxels; the 2023 code used 2 x voxel_size = 4 m).
    context_current: include the already-propagated current points of the
        selected voxels (paper, 2023 code) or only the cluster's own points.
    """

    def __init__(self, voxel_size: float = 2.0, z_size: float = 0.0, context_current: bool = True) -> None:
        if not voxel_size > 0:
            raise ConfigError(f"densifier.voxel_size={voxel_size}: must be > 0 (metres)")
        if z_size < 0:
            raise ConfigError(f"densifier.z_size={z_size}: must be > 0 (metres), or 0 for voxel_size")
        self.voxel_size = float(voxel_size)
        self.z_size = float(z_size) if z_size > 0 else float(voxel_size)
        self.context_current = bool(context_current)

    @property
    def size(self) -> np.ndarray:
        return np.array([self.voxel_size, self.voxel_size, self.z_size], np.float64)

    def _voxelise(self, points: np.ndarray, index, with_sub: bool = True) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """``(n, 3)`` points -> voxel ``(n, 3)`` int64 and sub-voxel ``(n, 3)`` int64 in 0..2 (None
        without ``with_sub``)."""
        if isinstance(index, VoxelIndex):
            k = np.asarray(index.cells_for(self.size), np.int64)
            g = voxel_coords(points, index.grid)
            cells = floor_divide_rows(g, k)
            if not with_sub:
                return cells, None
            # which third of the voxel, on the grid (one column at a time: (n, 3) broadcasts are slow)
            sub = np.empty_like(cells)
            for ax in range(3):
                t = g[:, ax] - cells[:, ax] * k[ax]
                t *= 3
                np.floor_divide(t, k[ax], out=t)
                np.clip(t, 0, 2, out=sub[:, ax])
            return cells, sub
        t = np.asarray(points, np.float64) / self.size
        cells = np.floor(t).astype(np.int64)
        return cells, np.clip(np.floor((t - cells) * 3).astype(np.int64), 0, 2) if with_sub else None

    def _reference_rows(self, reference: ReferenceCloud, cells: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Reference rows in each voxel of ``cells`` ``(S, 3)``: ``(rows (T,), counts (S,))``.

        With the accumulator's index, the rows come from its existing key table (the
        propagator's, 0.25 m cells): each voxel is a box of that table's cells, one
        key range per cell column, so no table at the densifier's size is maintained.
        """
        index = reference.index
        if not len(reference) or not len(cells):
            return np.zeros(0, np.int64), np.zeros(len(cells), np.int64)
        if isinstance(index, VoxelIndex):
            k = np.asarray(index.cells_for(self.size), np.int64)  # voxel size in grid voxels
            table = index.any_table(tuple(int(v) for v in k))
            if len(table) == len(reference):
                pos, counts = table.box_query(cells * k, cells * k + (k - 1))
                rows = table.rows_of(pos)
                if not table.aligned(k):  # the cells overhang the voxel: keep the voxel's own points
                    owner = np.repeat(np.arange(len(cells)), counts)
                    g = voxel_coords(reference.points[rows], index.grid)
                    inside = (floor_divide_rows(g, k) == cells[owner]).all(axis=1)
                    rows, counts = rows[inside], np.bincount(owner[inside], minlength=len(cells)).astype(np.int64)
                return rows, counts
        # no incremental index: a one-off table (sort of the whole reference)
        table = KeyTable(CellLayout((1, 1, 1)))
        table.build(self._voxelise(reference.points, None, with_sub=False)[0],
                    np.arange(len(reference), dtype=np.int64))
        wanted = table.layout.keys(cells)
        lo = np.searchsorted(table.keys, wanted, side="left")
        hi = np.searchsorted(table.keys, wanted, side="right")
        counts = hi - lo
        return table.slots[expand_ranges(lo, counts)], counts

    def densify(self, points: np.ndarray, scan: Scan, clusters: Clusters, reference: ReferenceCloud) -> PointSetBatch:
        """``points`` ``(N, 3)`` world frame -> one point set per non-empty cluster."""
        points = np.ascontiguousarray(points, np.float32).reshape(-1, 3)
        if clusters.num_clusters == 0 or not len(clusters.point_index):
            return _empty_batch(scan, reference)
        index = reference.index
        pidx = clusters.point_index
        cells_c, sub_c = self._voxelise(points[pidx], index)
        set_of_sel, sel_cells = selected_voxels(cells_c, sub_c, clusters.cluster_id)
        b = clusters.num_clusters

        # the distinct selected voxels (clusters share neighbour voxels): each is looked up once
        sel_keys = pack_keys(sel_cells)
        uniq, first, inv = unique_first_inverse(sel_keys)

        def current_stream():  # the current points of the selected voxels, grouped by set
            if self.context_current:
                finite, every = finite_rows(points)
                cur_cells = self._voxelise(points if every else take_rows(points, finite), index, with_sub=False)[0]
                slot = cell_slots(sel_cells[first], cur_cells)  # each point's selected voxel (uniq order) or -1
                hit = np.flatnonzero(slot >= 0)
                slot = slot[hit]
                grouped = hit[argsort_stable(slot)]  # ascending rows inside each voxel
                n_u = np.bincount(slot, minlength=len(uniq))
                cnt = n_u[inv]
                rows = np.take(finite, np.take(grouped, expand_ranges(np.take(offsets_of(n_u), inv), cnt)))
                sets = np.repeat(set_of_sel, cnt)
            else:
                o = argsort_stable(clusters.cluster_id)
                rows, sets = pidx[o], clusters.cluster_id[o]
            # np.take rather than fancy indexing for these large gathers (~1.5x faster)
            labels = (np.take(scan.labels, rows).astype(np.int64, copy=False) if scan.labels is not None
                      else np.full(len(rows), -1, np.int64))
            intensity = (None if scan.intensity is None
                         else np.take(scan.intensity, rows).astype(np.float32, copy=False))
            return _Stream(rows, sets, take_rows(points, rows), labels, intensity)

        def reference_stream(a: int, z: int):  # the reference points of selected voxels a..z-1, grouped by set
            _, once, again = unique_first_inverse(sel_keys[a:z])
            rows_u, rcnt_u = self._reference_rows(reference, sel_cells[a:z][once])
            rcnt = np.take(rcnt_u, again)
            rows = np.take(rows_u, expand_ranges(np.take(offsets_of(rcnt_u), again), rcnt))
            sets = np.repeat(set_of_sel[a:z], rcnt)
            pts = take_rows(np.ascontiguousarray(reference.points, np.float32), rows)
            labels = np.take(reference.labels, rows).astype(np.int64, copy=False)
            intensity = None  # unknown for these points (none taken: an empty array)
            if reference.intensity is not None or not len(rows):
                intensity = (np.take(reference.intensity, rows) if len(rows) else np.zeros(0)).astype(np.float32, copy=False)
            return _Stream(rows, sets, pts, labels, intensity)

        # the streams only read, mostly in large numpy passes (which release the GIL): a thread takes
        # the reference points of the first selected voxels, this one the current points, then the rest
        split = int(round(len(sel_cells) * REFERENCE_IN_THREAD))
        with one_torch_thread():
            job = InThread(lambda: reference_stream(0, split), name="labelprop-densifier")
            streams = [current_stream(), reference_stream(split, len(sel_cells))]
            streams.insert(1, job.result())
        # each stream is grouped by set (ascending): each output array is the sets' slices of the streams
        # in turn, [current of set 0, reference of set 0 (both parts), current of set 1, ...], as blocks
        bounds = [[0] + np.cumsum(np.bincount(st.sets, minlength=b)).tolist() for st in streams]
        lengths = np.diff(np.sum(bounds, axis=0)).astype(np.int64)

        def interleave(arrays) -> np.ndarray:  # one array per stream -> set by set, stream by stream
            pieces = [arr[bd[i]:bd[i + 1]] for i in range(b) for arr, bd in zip(arrays, bounds)]
            return np.concatenate(pieces) if pieces else arrays[0][:0]

        cur, refs = streams[0], streams[1:]
        n_c = len(cur.rows)
        out_pts = interleave([st.points for st in streams])
        scan_index = interleave([cur.rows] + [np.full(len(r.rows), -1, np.int64) for r in refs])
        reference_index = interleave([np.full(n_c, -1, np.int64)] + [r.rows for r in refs])
        is_current = interleave([np.ones(n_c, bool)] + [np.zeros(len(r.rows), bool) for r in refs])
        labels = interleave([st.labels for st in streams])
        # intensity when the scan has it and every reference point taken has it too
        intensity = (interleave([st.intensity for st in streams])
                     if all(st.intensity is not None for st in streams) else None)
        keep = lengths > 0
        if not keep.all():  # cannot happen (a cluster holds its own points), kept for safety
            log.debug("densifier: %d empty sets dropped", (~keep).sum())
            lengths = lengths[keep]
        return PointSetBatch(
            points=out_pts, lengths=lengths, intensity=intensity, labels=labels,
            scan_index=scan_index, reference_index=reference_index, is_current=is_current,
        )


class _Stream(NamedTuple):
    """The points one stream of :meth:`SubvoxelDensifier.densify` takes, grouped by set (ascending):
    ``rows`` ``(p,)`` int64 (scan rows, or reference rows), ``sets`` ``(p,)`` int64, ``points``
    ``(p, 3)`` float32, ``labels`` ``(p,)`` int64, ``intensity`` ``(p,)`` float32 or None."""

    rows: np.ndarray
    sets: np.ndarray
    points: np.ndarray
    labels: np.ndarray
    intensity: Optional[np.ndarray]


def _empty_batch(scan: Scan, reference: ReferenceCloud) -> PointSetBatch:
    return PointSetBatch(
        points=np.zeros((0, 3), np.float32), lengths=np.zeros(0, np.int64),
        intensity=None if scan.intensity is None else np.zeros(0, np.float32),
        labels=np.zeros(0, np.int64), scan_index=np.zeros(0, np.int64),
        reference_index=np.zeros(0, np.int64), is_current=np.zeros(0, bool),
    )
