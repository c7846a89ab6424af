"""The tasks of the fast propagator's split frame (``propagator.workers > 1``), which the owner
(:meth:`~.fast.RadiusVotePropagator._propagate_parts`) hands to its worker processes.

A worker sorts the scan by voxel key (:func:`sorted_keys_part`) while the owner shares the table's
keys, the reference, its cell directory and the per-cell label ranges (:func:`share_cells`); then
the queries are split in whole cell groups (:func:`part_rows`) and every part (the owner's part 0
and one per worker) runs the query side (:func:`~.query.solve_queries`) on the shared arrays
(:func:`solve_part`), writing its labels into shared output arrays. A task reads only shared
arrays and its arguments (the vote's numbers come as a :class:`~.query.QueryRule`), so a worker
keeps no stage.
"""

from __future__ import annotations

import os
from typing import Dict, Optional

import numpy as np

from labelprop.builtin.propagator.cells import CellDirectory, CellLabelRanges
from labelprop.builtin.propagator.query import Laps, QueryRule, TableView, Voters, solve_queries
from labelprop.geometry import CellLayout, KeyTable, locate_keys, sorted_voxel_keys, take_rows
from labelprop.types import Propagation
from labelprop.workers import SharedArrays


def share_cells(table: KeyTable, voter_labels: np.ndarray, confidence: str, sh: SharedArrays) -> int:
    """The table's cell directory and (``confidence="sum"``) the per-cell label ranges of the voters'
    table-ordered ``voter_labels`` ``(M,)`` int64
    (:class:`~labelprop.builtin.propagator.cells.CellLabelRanges`), once for all the parts, into ``sh`` (this
    process computes them while a worker sorts the scan). Returns the number of cells."""
    directory = table.directory()
    u = len(directory.cell_keys)
    v = sh.views()
    v["cell_keys"][:u], v["starts"][:u + 1] = directory.cell_keys, directory.starts
    if confidence == "sum":
        CellLabelRanges.of(directory, voter_labels, out=(
            sh.array("win_min", (4, u + 2), np.int64), sh.array("win_max", (4, u + 2), np.int64)))
    return u


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def sorted_keys_part(arrays: Dict[str, np.ndarray], state: Dict, part: int, parts: int, layout,
                     grid: float) -> int:
    """Worker task: the table-free part of the scan's lookup (:func:`labelprop.geometry.sorted_voxel_keys`)
    into the shared ``lk_rows`` and ``lk_keys`` (each part then finds its own queries' table positions).
    Returns the number of finite points (their used length)."""
    rows, keys = sorted_voxel_keys(CellLayout(tuple(layout)), arrays["points"], grid)
    f = len(rows)
    arrays["lk_rows"][:f], arrays["lk_keys"][:f] = rows, keys
    return f


PART_BLOCK = 64
"""Query groups per block when a frame is split: part ``p`` of ``P`` takes the blocks ``b`` with
``b % P == p``, so that every part gets a share of the dense and of the mixed regions."""


def part_rows(keys: np.ndarray, sub_bits: int, part: int, parts: int) -> np.ndarray:
    """Positions ``(k,)`` int64 (ascending) of the sorted voxel ``keys`` ``(n,)`` that belong to ``part``:
    whole cell groups (keys equal above ``sub_bits``), in blocks of :data:`PART_BLOCK` groups."""
    cells = keys >> sub_bits
    new_group = np.empty(len(cells), bool)
    new_group[:1] = True
    np.not_equal(cells[1:], cells[:-1], out=new_group[1:])
    group = np.cumsum(new_group) - 1
    return np.flatnonzero((group // PART_BLOCK) % parts == part)


def solve_part(arrays: Dict[str, np.ndarray], state: Dict, part: int, parts: int, rule: QueryRule, layout,
               grid: float, table_size: int, cells: int, found: int, located: bool = True,
               full_reach: bool = False, lap: Optional[Laps] = None) -> int:
    """Task: part ``part`` of ``parts`` of a split frame, in a worker or in the owner (part 0).
    ``rule``: the vote's numbers; ``cells``: the used length of the shared cell directory; ``found``:
    of the lookup arrays (the scan's finite points); ``located``: the lookup's table positions are
    known, else the part finds those of its queries in the shared table keys and writes them (and
    the hits) into the lookup arrays; ``full_reach``: the owner's :attr:`~.query.Voters.full_reach`.
    Returns the part's query count."""
    directory = CellDirectory(arrays["cell_keys"][:cells], arrays["starts"][:cells + 1])
    table = TableView(CellLayout(tuple(layout)), directory, table_size)
    voters = Voters(arrays["xyz_t"], arrays["r2"], arrays["r2_in"], arrays["voter_labels"], arrays["conf"], full_reach)
    keys = arrays["lk_keys"][:found]
    sel = part_rows(keys, sum(table.layout.sub_bits), part, parts)
    out = Propagation(labels=arrays["out_labels"], confidences=arrays["out_conf"])
    ranges = CellLabelRanges(arrays["win_min"], arrays["win_max"]) if rule.confidence == "sum" else None
    rows = arrays["lk_rows"][:found][sel]
    if located:
        pos = arrays["lk_pos"][:found][sel]
    else:
        pos, hit = locate_keys(arrays["table_keys"], keys[sel])
        arrays["lk_pos"][:found][sel], arrays["lk_hit"][:found][sel] = pos, hit
    solve_queries(rule, table, grid, take_rows(arrays["points"], rows), keys[sel], pos,
                  rows, voters, out, lap if lap is not None else Laps({}), ranges=ranges)
    return len(sel)
