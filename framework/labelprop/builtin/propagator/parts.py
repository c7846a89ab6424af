"""The fast propagator over several processes (``propagator.workers > 1``).

A worker sorts the scan by voxel key while the owner shares the table's keys, the reference, its
cell directory and the per-cell label ranges; then the queries are split in whole cell groups
(:func:`part_rows`) and every part (the owner's part 0 and one per worker) runs the query side
(:func:`~labelprop.builtin.propagator.fast.solve_queries`) on the shared arrays, writing its labels
into shared output arrays. The steps the owner times, besides the query side's: ``lookup`` (the
hand-over of the scan and what is left to wait of its sort), ``share`` (the output arrays),
``wait`` (for the workers after the owner's part), ``collect`` (the results back).
"""

from __future__ import annotations

import contextlib
import os
import time
from typing import TYPE_CHECKING, Dict, Optional

import numpy as np

from labelprop.builtin.propagator.cells import CellDirectory, CellLabelRanges
from labelprop.geometry import CellLayout, KeyTable, locate_keys, sorted_voxel_keys, take_rows
from labelprop.stages import RunContext
from labelprop.types import Propagation, ReferenceCloud
from labelprop.workers import SharedArrays, WorkerPool, one_torch_thread

if TYPE_CHECKING:  # pragma: no cover
    from labelprop.builtin.propagator.fast import RadiusVotePropagator, _Laps, _Voters


def propagate_parts(prop: "RadiusVotePropagator", table: KeyTable, grid: float, reference: ReferenceCloud, points: np.ndarray,
                    out: Propagation, parts: int, lap: "_Laps") -> Propagation:
    """The frame over ``parts`` processes, all reading its arrays from shared memory. A worker
    sorts the scan by voxel key (:func:`labelprop.geometry.sorted_voxel_keys`) while this process
    shares the table's keys, the reference, the cell directory and the label ranges; then this one
    does part 0 of the query side, the workers the others, each finding its queries' table
    positions and writing its results into shared memory. The whole lookup is then kept for the
    accumulator's insert."""
    if prop._shared is None:
        prop._shared = SharedArrays()
        prop._pool = WorkerPool(prop.workers - 1)
    sh = prop._shared
    C = prop.context.label_set.num_classes
    with one_torch_thread():  # one core per process while both run
        m = len(table)
        sh.array("cell_keys", (m,), np.int64)  # sized for the most cells: the used length comes back
        sh.array("starts", (m + 1,), np.int64)
        for name, dtype in (("lk_rows", np.int64), ("lk_keys", np.int64), ("lk_pos", np.int64), ("lk_hit", bool)):
            sh.array(name, (len(points),), dtype)  # the scan's lookup, which every part reads
        lookup = table.remembered_lookup(points, grid, prop.frame_cache)
        pending = contextlib.nullcontext()  # looked up before on this table (by this process)
        located = lookup is not None  # else each part finds its own queries' table positions
        if not located:
            sh.put("points", points)  # the worker's keys read them, then every part its queries
            pending = prop._pool.run(sorted_keys_part, sh, 2, layout=table.layout.k, grid=grid)
            lap("lookup")  # the lookup's share of the frame: handing the scan over, then waiting
        with pending:
            if not located:
                sh.put("table_keys", table.keys)
            voters = prop._sorted_reference(table, reference, C, shared=sh)
            lap("reference")
            cells = share_cells(prop, table, voters, sh)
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
        params = {k: getattr(prop, k) for k in ("d_p", "search_voxel", "min_weight", "kernel", "confidence",
                                                 "hash_cell", "max_pairs")}
        task = dict(params=params, layout=table.layout.k, grid=grid, table_size=len(table),
                    label_set=prop.context.label_set, cells=cells, found=found, located=located,
                    full_reach=voters.full_reach)
        with prop._pool.run(solve_part, sh, parts, **task) as pending:
            solve_part(sh.views(), {"owner": prop}, 0, parts, lap=lap, **task)
            t0 = time.perf_counter()
            pending.wait()
            prop.step_seconds["wait"] = time.perf_counter() - t0
            lap.last = time.perf_counter()
    views = sh.views()
    out.labels[:] = views["out_labels"]
    out.confidences[:] = views["out_conf"]
    if not located:  # the whole lookup, now that every part has placed its queries: the insert reuses it
        table.remember_lookup(points, grid, *(views[k][:found].copy() for k in ("lk_rows", "lk_keys", "lk_pos", "lk_hit")),
                              cache=prop.frame_cache)
    lap("collect")
    return out


def share_cells(prop: "RadiusVotePropagator", table: KeyTable, voters: "_Voters", sh: SharedArrays) -> int:
    """The table's cell directory and (``confidence="sum"``) the voters' per-cell label ranges
    (:class:`~labelprop.builtin.propagator.cells.CellLabelRanges`), once for all the parts, into ``sh`` (this
    process computes them while a worker sorts the scan). Returns the number of cells."""
    directory = table.directory()
    u = len(directory.cell_keys)
    v = sh.views()
    v["cell_keys"][:u], v["starts"][:u + 1] = directory.cell_keys, directory.starts
    if prop.confidence == "sum":
        CellLabelRanges.of(directory, voters.voter_labels, out=(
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


def solve_part(arrays: Dict[str, np.ndarray], state: Dict, part: int, parts: int, params: Dict, layout, grid: float,
               table_size: int, label_set, cells: int, found: int, located: bool = True,
               full_reach: bool = False, lap: Optional["_Laps"] = None) -> int:
    """One part of a split frame (see :func:`propagate_parts`): in a worker, or in
    the owner for part 0 (``state["owner"]``: the owner's propagator). ``cells``: the used length of
    the shared cell directory; ``found``: of the lookup arrays (the scan's finite points);
    ``located``: the lookup's table positions are known, else the part finds those of its queries
    in the shared table keys and writes them (and the hits) into the lookup arrays;
    ``full_reach``: the owner's :attr:`_Voters.full_reach`. Returns the part's query count."""
    from labelprop.builtin.propagator.fast import RadiusVotePropagator, _Laps, _TableView, _Voters, solve_queries

    prop = state.get("owner")
    if prop is None:  # a worker: its propagator is built once per configuration and label set
        key = (tuple(sorted(params.items())), label_set.name, tuple(label_set.classes), tuple(label_set.dynamic))
        if state.get("key") != key:
            prop = RadiusVotePropagator(**params)
            prop.bind(RunContext(label_set=label_set))
            state.update(key=key, prop=prop)
        prop = state["prop"]
    directory = CellDirectory(arrays["cell_keys"][:cells], arrays["starts"][:cells + 1])
    table = _TableView(CellLayout(tuple(layout)), directory, table_size)
    voters = _Voters(arrays["xyz_t"], arrays["r2"], arrays["r2_in"], arrays["voter_labels"], arrays["conf"], full_reach)
    keys = arrays["lk_keys"][:found]
    sel = part_rows(keys, sum(table.layout.sub_bits), part, parts)
    out = Propagation(labels=arrays["out_labels"], confidences=arrays["out_conf"])
    ranges = CellLabelRanges(arrays["win_min"], arrays["win_max"]) if prop.confidence == "sum" else None
    rows = arrays["lk_rows"][:found][sel]
    if located:
        pos = arrays["lk_pos"][:found][sel]
    else:
        pos, hit = locate_keys(arrays["table_keys"], keys[sel])
        arrays["lk_pos"][:found][sel], arrays["lk_hit"][:found][sel] = pos, hit
    solve_queries(prop, table, grid, take_rows(arrays["points"], rows), keys[sel], pos,
                  rows, voters, out, lap if lap is not None else _Laps({}), ranges=ranges)
    return len(sel)
