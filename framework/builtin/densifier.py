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
"""

from __future__ import annotations

import logging
from typing import Tuple

import numpy as np

from labelprop.errors import ConfigError
from labelprop.geometry import CellLayout, KeyTable, VoxelIndex, expand_ranges, pack_keys, voxel_coords
from labelprop.registry import register
from labelprop.stages import Densifier
from labelprop.types import Clusters, PointSetBatch, ReferenceCloud, Scan

log = logging.getLogger(__name__)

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
    occ = np.unique(np.column_stack([cluster, cells, sub]), axis=0)  # occupied sub-voxels per cluster
    cid, vox, s = occ[:, 0], occ[:, 1:4], occ[:, 4:7]
    offsets = _BITS[None, :, :] * (s[:, None, :] - 1)  # (U, 8, 3)
    nb = (vox[:, None, :] + offsets).reshape(-1, 3)
    sel = np.unique(np.column_stack([np.repeat(cid, 8), nb]), axis=0)
    return sel[:, 0], sel[:, 1:4]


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

    def _voxelise(self, points: np.ndarray, index) -> Tuple[np.ndarray, np.ndarray]:
        """``(n, 3)`` points -> voxel ``(n, 3)`` int64 and sub-voxel ``(n, 3)`` int64 in 0..2."""
        if isinstance(index, VoxelIndex):
            k = np.asarray(index.cells_for(self.size), np.int64)
            g = voxel_coords(points, index.grid)
            cells = np.floor_divide(g, k)
            sub = np.clip(((g - cells * k) * 3) // k, 0, 2)  # which third of the voxel, on the grid
            return cells, sub
        t = np.asarray(points, np.float64) / self.size
        cells = np.floor(t).astype(np.int64)
        return cells, np.clip(np.floor((t - cells) * 3).astype(np.int64), 0, 2)

    def _reference_rows(self, reference: ReferenceCloud, cells: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Reference rows in each voxel of ``cells`` ``(S, 3)``: ``(rows (T,), counts (S,))``."""
        index = reference.index
        if not len(reference) or not len(cells):
            return np.zeros(0, np.int64), np.zeros(len(cells), np.int64)
        table = index.table(index.cells_for(self.size)) if isinstance(index, VoxelIndex) else None
        if table is not None and len(table) == len(reference):
            lo_key, hi_key = table.layout.cell_range(cells)
        else:  # no incremental index: a one-off table (sort of the whole reference)
            table = KeyTable(CellLayout((1, 1, 1)))
            keys = pack_keys(self._voxelise(reference.points, None)[0])
            order = np.argsort(keys, kind="stable")
            table.keys, table.slots = keys[order], order.astype(np.int64)
            lo_key = hi_key = pack_keys(cells)
        lo = np.searchsorted(table.keys, lo_key, side="left")
        hi = np.searchsorted(table.keys, hi_key, side="right")
        counts = hi - lo
        return table.slots[expand_ranges(lo, counts)], counts

    def densify(self, points: np.ndarray, scan: Scan, clusters: Clusters, reference: ReferenceCloud) -> PointSetBatch:
        """``points`` ``(N, 3)`` world frame -> one point set per non-empty cluster."""
        points = np.asarray(points, np.float32).reshape(-1, 3)
        if clusters.num_clusters == 0 or not len(clusters.point_index):
            return _empty_batch(scan, reference)
        index = reference.index
        pidx = clusters.point_index
        cells_c, sub_c = self._voxelise(points[pidx], index)
        set_of_sel, sel_cells = selected_voxels(cells_c, sub_c, clusters.cluster_id)
        b = clusters.num_clusters

        # current points
        if self.context_current:
            finite = np.flatnonzero(np.isfinite(points).all(axis=1))
            ck = pack_keys(self._voxelise(points[finite], index)[0])
            order = np.argsort(ck, kind="stable")
            ck_sorted = ck[order]
            sk = pack_keys(sel_cells)
            lo = np.searchsorted(ck_sorted, sk, side="left")
            cnt = np.searchsorted(ck_sorted, sk, side="right") - lo
            cur_rows = finite[order[expand_ranges(lo, cnt)]]
            cur_set = np.repeat(set_of_sel, cnt)
        else:
            o = np.argsort(clusters.cluster_id, kind="stable")
            cur_rows, cur_set = pidx[o], clusters.cluster_id[o]
        # reference points
        ref_rows, rcnt = self._reference_rows(reference, sel_cells)
        ref_set = np.repeat(set_of_sel, rcnt)

        n_cur = np.bincount(cur_set, minlength=b)
        n_ref = np.bincount(ref_set, minlength=b)
        lengths = n_cur + n_ref
        offsets = np.r_[0, np.cumsum(lengths)[:-1]]
        # place each stream contiguously inside its set: current first, then reference
        cur_start = np.r_[0, np.cumsum(n_cur)[:-1]]
        ref_start = np.r_[0, np.cumsum(n_ref)[:-1]]
        cur_pos = offsets[cur_set] + (np.arange(len(cur_rows)) - cur_start[cur_set])
        ref_pos = offsets[ref_set] + n_cur[ref_set] + (np.arange(len(ref_rows)) - ref_start[ref_set])
        total = int(lengths.sum())

        out_pts = np.empty((total, 3), np.float32)
        out_pts[cur_pos] = points[cur_rows]
        out_pts[ref_pos] = reference.points[ref_rows]
        scan_index = np.full(total, -1, np.int64)
        scan_index[cur_pos] = cur_rows
        reference_index = np.full(total, -1, np.int64)
        reference_index[ref_pos] = ref_rows
        is_current = scan_index >= 0
        labels = np.empty(total, np.int64)
        labels[cur_pos] = scan.labels[cur_rows] if scan.labels is not None else -1
        labels[ref_pos] = reference.labels[ref_rows]
        intensity = None
        if scan.intensity is not None and (reference.intensity is not None or not len(ref_rows)):
            intensity = np.empty(total, np.float32)
            intensity[cur_pos] = scan.intensity[cur_rows]
            if len(ref_rows):
                intensity[ref_pos] = reference.intensity[ref_rows]
        keep = lengths > 0
        if not keep.all():  # cannot happen (a cluster holds its own points), kept for safety
            log.debug("densifier: %d empty sets dropped", (~keep).sum())
            lengths = lengths[keep]
        return PointSetBatch(
            points=out_pts, lengths=lengths, intensity=intensity, labels=labels,
            scan_index=scan_index, reference_index=reference_index, is_current=is_current,
        )


def _empty_batch(scan: Scan, reference: ReferenceCloud) -> PointSetBatch:
    return PointSetBatch(
        points=np.zeros((0, 3), np.float32), lengths=np.zeros(0, np.int64),
        intensity=None if scan.intensity is None else np.zeros(0, np.float32),
        labels=np.zeros(0, np.int64), scan_index=np.zeros(0, np.int64),
        reference_index=np.zeros(0, np.int64), is_current=np.zeros(0, bool),
    )
