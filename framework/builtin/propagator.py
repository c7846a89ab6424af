"""Propagator ``radius_vote``: the paper's label propagation (section "Propagation of Labels").

For each current point ``p_j`` and every reference point ``p_i`` in its
neighbourhood, the vote weight is ``w(i, j) = c_i * K(|p_i - p_j|)`` with

* ``kernel="exp"`` (paper):  ``K(d) = exp(-d^2 / d_p^2)``;
* ``kernel="pow2"`` (2023 code): ``K(d) = 2^(-d^2 / d_p^2)`` (d_p is the half-weight distance).

Votes with ``w <= min_weight`` are discarded; the label is the argmax of the
per-class summed weights; a dynamic winner (``label_set.dynamic_ids``) leaves
the point at -1 (residual). Since ``c_i <= 1``, only neighbours with
``K(d) > min_weight`` can vote, so the neighbourhood is the exact ball of radius
``r = d_p * sqrt(-ln(min_weight))`` (exp; ``log2`` for pow2): 0.25 m for the
defaults. The radius search is exact (every pair within ``r`` once) and uses
the accumulator's incremental voxel index when the reference carries one.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from labelprop.errors import ConfigError
from labelprop.geometry import CellLayout, KeyTable, VoxelIndex, radius_pairs, voxel_coords
from labelprop.registry import register
from labelprop.stages import Propagator
from labelprop.types import Propagation, ReferenceCloud

log = logging.getLogger(__name__)

KERNELS = ("exp", "pow2")
CONFIDENCES = ("sum", "mean")


@register("propagator", "radius_vote")
class RadiusVotePropagator(Propagator):
    """Args:
    d_p: kernel distance in metres (paper: 0.30).
    search_voxel: the paper's hash voxel (0.8 m). The search is exact for any
        value; it is the *largest* cell the index uses: cells are the vote radius
        rounded up to the reference grid (0.25 m), capped at ``search_voxel``,
        unless ``hash_cell="search_voxel"``.
    min_weight: votes with ``w <= min_weight`` are discarded (paper: 0.5).
    kernel: ``exp`` (paper) or ``pow2`` (2023 code).
    confidence: ``sum`` (paper: the winning class's summed weight, clipped to
        [0, 1] as confidences must be) or ``mean`` (2023 code: mean confidence of
        the winning class's voters).
    hash_cell: ``radius`` (cells of the radius) or ``search_voxel`` (cells of
        exactly ``search_voxel``, all 27 neighbours visited; slower, same result).
    max_pairs: candidate pairs per processing chunk (bounds memory).
    """

    def __init__(
        self,
        d_p: float = 0.3,
        search_voxel: float = 0.8,
        min_weight: float = 0.5,
        kernel: str = "exp",
        confidence: str = "sum",
        hash_cell: str = "radius",
        max_pairs: int = 2_000_000,
    ) -> None:
        if not d_p > 0:
            raise ConfigError(f"propagator.d_p={d_p}: must be > 0 (metres)")
        if not search_voxel > 0:
            raise ConfigError(f"propagator.search_voxel={search_voxel}: must be > 0 (metres)")
        if not 0 < min_weight:
            raise ConfigError(f"propagator.min_weight={min_weight}: must be > 0 (0 would make every point a neighbour)")
        if kernel not in KERNELS:
            raise ConfigError(f"propagator.kernel={kernel!r}: choose one of {', '.join(KERNELS)}")
        if confidence not in CONFIDENCES:
            raise ConfigError(f"propagator.confidence={confidence!r}: choose one of {', '.join(CONFIDENCES)}")
        if hash_cell not in ("radius", "search_voxel"):
            raise ConfigError(f"propagator.hash_cell={hash_cell!r}: choose 'radius' or 'search_voxel'")
        self.d_p = float(d_p)
        self.search_voxel = float(search_voxel)
        self.min_weight = float(min_weight)
        self.kernel = kernel
        self.confidence = confidence
        self.hash_cell = hash_cell
        self.max_pairs = int(max_pairs)
        log_base = math.log(1.0 / self.min_weight) if kernel == "exp" else math.log2(1.0 / self.min_weight)
        self.radius = self.d_p * math.sqrt(log_base) if self.min_weight < 1 else 0.0
        if self.radius > self.search_voxel:
            raise ConfigError(
                f"propagator: vote radius {self.radius:.3f} m (from d_p={d_p}, min_weight={min_weight}) exceeds "
                f"search_voxel={search_voxel}; raise search_voxel"
            )

    def weights(self, conf: np.ndarray, d2: np.ndarray) -> np.ndarray:
        """Vote weights ``(p,)`` float32 from confidences and squared distances ``(p,)``."""
        scale = np.float32(1.0 / (self.d_p * self.d_p))
        if self.kernel == "exp":
            return conf * np.exp(-d2 * scale)
        return conf * np.exp2(-d2 * scale)

    def _table(self, reference: ReferenceCloud):
        """(KeyTable, grid) over the reference rows: the accumulator's, or a one-off one."""
        index = reference.index
        if isinstance(index, VoxelIndex):
            cell = self.search_voxel if self.hash_cell == "search_voxel" else min(
                self.search_voxel, max(self.radius, index.grid)
            )
            k = index.cells_for([cell] * 3)
            table = index.table(k)
            if len(table) == len(reference):
                return table, index.grid
            log.warning("propagator: the reference's index does not match its %d points; using a one-off table",
                        len(reference))
        # no incremental index: one table for this frame (a sort of the whole reference)
        cell = self.search_voxel if self.hash_cell == "search_voxel" else max(self.radius, 1e-3)
        cell = min(cell, self.search_voxel)
        table = KeyTable(CellLayout((1, 1, 1)))
        keys = table.layout.keys(voxel_coords(reference.points, cell))
        order = np.argsort(keys, kind="stable")
        table.keys, table.slots = keys[order], order.astype(np.int64)
        return table, cell

    def propagate(self, reference: ReferenceCloud, points: np.ndarray) -> Propagation:
        """``points`` ``(N, 3)`` float32 world frame -> labels ``(N,)`` int64, confidences ``(N,)`` float32."""
        points = np.asarray(points, np.float32).reshape(-1, 3)
        n = len(points)
        out = Propagation.unlabelled(n)
        if n == 0 or len(reference) == 0 or self.radius <= 0:
            return out
        num_classes = self.context.label_set.num_classes
        finite = np.isfinite(points).all(axis=1)
        rows = np.flatnonzero(finite)
        if not len(rows):
            return out
        table, grid = self._table(reference)
        ref_labels = reference.labels
        ref_conf = reference.confidences.astype(np.float32, copy=False)
        dynamic = self.context.label_set.is_dynamic
        C = num_classes
        for chunk_rows, pq, slot, d2 in radius_pairs(
            table, grid, reference.points, points[rows], self.radius, self.max_pairs
        ):
            lab = ref_labels[slot]
            conf = ref_conf[slot]
            w = self.weights(conf, d2)
            ok = np.flatnonzero((w > self.min_weight) & (lab >= 0) & (lab < C))
            if not len(ok):
                continue
            nc = len(chunk_rows)
            idx = pq[ok] * C + lab[ok]
            sums = np.bincount(idx, weights=w[ok], minlength=nc * C).reshape(nc, C)
            best = sums.argmax(axis=1)
            pick = np.arange(nc), best
            best_w = sums[pick]
            good = (best_w > 0) & ~dynamic[best]
            if self.confidence == "sum":
                cval = np.minimum(best_w, 1.0)
            else:
                csum = np.bincount(idx, weights=conf[ok], minlength=nc * C).reshape(nc, C)[pick]
                cnt = np.bincount(idx, minlength=nc * C).reshape(nc, C)[pick]
                cval = np.where(cnt > 0, csum / np.maximum(cnt, 1), 0.0)
            sel = rows[chunk_rows[good]]
            out.labels[sel] = best[good]
            out.confidences[sel] = cval[good].astype(np.float32)
        return out
