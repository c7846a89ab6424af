"""Benchmark of the geometric stages (accumulate, propagate, cluster, densify, fuse).

``run(sequence_root, frames, num_scans, out_dir)`` runs the ``labelprop``
pipeline with dataset poses and the ground-truth oracle (odometry and the
network excluded from the figures) over a SemanticKITTI sequence, or over a
synthetic ~120k-point street sequence generated here when no root is given.
It reports per-stage milliseconds per frame (median over the frames after the
window is full), peak memory, and two straightforward baselines as ratios,
timed in the same run on the last ``baseline_frames`` frames' scans after all
frames (their seconds-long runs would disturb the frames that follow them):

* ``radius_vote_reference`` (the plain vote: a scipy ``cKDTree`` ball query and one weighted
  ``bincount``) versus ``radius_vote``, with the share of equal labels;
* ``scipy.cluster.vq.kmeans2`` on the same residual points versus ``kmeans``.

A second, accumulator-only run inserts ``memory_frames`` synthetic scans and
reports the reference cloud's memory at frame 100 and at the last frame.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import resource
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Dict, Iterator, List, Optional

import numpy as np

from labelprop.builtin.accumulator import VoxelWindowAccumulator
from labelprop.builtin.clusterer import KMeansClusterer
from labelprop.builtin.densifier import SubvoxelDensifier
from labelprop.builtin.fusion import NetworkOverrideFuser
from labelprop.builtin.ground_truth import GroundTruthSegmenter
from labelprop.io import atomic
from labelprop.builtin.poses import DatasetPoses
from labelprop.builtin.propagator import RadiusVotePropagator, RadiusVoteReference
from labelprop.labelsets import load_label_set
from labelprop.pipeline import Pipeline
from labelprop.stages import RunContext
from labelprop.types import Scan

log = logging.getLogger(__name__)

GEOMETRIC = ("accumulator", "propagator", "clusterer", "densifier", "fuser")


# --------------------------------------------------------------------------------------
# synthetic street: a 64-beam spinning LiDAR driving down a street canyon
# --------------------------------------------------------------------------------------
def synthetic_street(frames: int, seed: int = 0, beams: int = 64, azimuths: int = 1875, speed: float = 1.0) -> Iterator[Scan]:
    """Yield ``frames`` scans of about ``beams * azimuths`` (120k) points.

    Road (|y| < 6 m) and sidewalk planes, building facades at |y| = 12 m with
    regularly spaced poles and trees (boxes), parked cars (static boxes) and
    two moving cars. The ego drives ``speed`` m per frame along x. Labels are
    SemanticKITTI training ids; poses are exact.
    """
    ls = load_label_set("semantickitti")
    cid = {c: i for i, c in enumerate(ls.classes)}
    rng = np.random.default_rng(seed)
    elev = np.radians(np.linspace(-24.8, 2.0, beams))
    azim = np.linspace(-np.pi, np.pi, azimuths, endpoint=False)
    el, az = np.meshgrid(elev, azim, indexing="ij")
    dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)
    # static boxes along the street: (xmin, xmax, ymin, ymax, zmin, zmax, label), repeated every 30 m
    period = 30.0
    base_boxes = [
        (2, 6.5, -4.8, -3.0, -1.73, -0.2, cid["car"]),  # parked car
        (14, 14.3, 6.5, 6.8, -1.73, 4.0, cid["pole"]),
        (22, 23, 8.5, 9.5, -1.73, 1.5, cid["trunk"]),
        (21, 24, 7.5, 10.5, 1.5, 5.0, cid["vegetation"]),
        (8, 8.3, -7.0, -6.7, -1.73, 3.0, cid["traffic-sign"]),
    ]
    for f in range(frames):
        ego = np.array([speed * f, 0.0, 0.0])
        x0 = ego[0]
        k0 = math.floor((x0 - 80) / period)
        boxes = [
            (b[0] + k * period, b[1] + k * period, *b[2:]) for k in range(k0, k0 + int(160 / period) + 2) for b in base_boxes
        ]
        # two moving cars, faster than the ego, in the lanes
        for lane, off, v in ((2.0, 10.0, 1.6), (-2.0, -15.0, 0.4)):
            cx = off + v * speed * f
            boxes.append((cx, cx + 4.5, lane - 0.9, lane + 0.9, -1.4, -0.1, cid["car"]))
        bx = np.array([b[:6] for b in boxes], np.float64)
        blab = np.array([b[6] for b in boxes], np.int64)
        o = np.array([0.0, 0.0, 0.0])  # sensor at its own origin; world = sensor + ego
        t_best = np.full(len(dirs), np.inf)
        lab = np.full(len(dirs), -1, np.int64)
        with np.errstate(divide="ignore", invalid="ignore"):
            tg = np.where(dirs[:, 2] < 0, -1.73 / dirs[:, 2], np.inf)
            for y_wall in (12.0, -12.0):
                tw = (y_wall - o[1]) / dirs[:, 1]
                tw = np.where((tw > 0) & (o[2] + tw * dirs[:, 2] < 15.0), tw, np.inf)
                better = tw < t_best
                t_best[better], lab[better] = tw[better], cid["building"]
            better = tg < t_best
            hit_g = tg[better]
            t_best[better] = hit_g
            y_g = np.abs(dirs[better, 1] * hit_g)
            lab[better] = np.where(y_g < 6.0, cid["road"], cid["sidewalk"])
            # boxes (slab test), in sensor coordinates
            lo = bx[:, [0, 2, 4]] - ego
            hi = bx[:, [1, 3, 5]] - ego
            inv = 1.0 / dirs  # (N, 3)
            t1 = (lo[None, :, :] - o) * inv[:, None, :]
            t2 = (hi[None, :, :] - o) * inv[:, None, :]
            tmin = np.nanmax(np.minimum(t1, t2), axis=2)
            tmax = np.nanmin(np.maximum(t1, t2), axis=2)
            tb = np.where((tmax >= tmin) & (tmin > 0), tmin, np.inf)
            j = tb.argmin(axis=1)
            tbj = tb[np.arange(len(dirs)), j]
            better = tbj < t_best
            t_best[better], lab[better] = tbj[better], blab[j[better]]
        ok = np.isfinite(t_best) & (t_best < 120.0)
        r = t_best[ok] + rng.normal(0, 0.01, ok.sum())
        pts = (dirs[ok] * r[:, None]).astype(np.float32)
        pose = np.eye(4)
        pose[:3, 3] = ego
        yield Scan(points=pts, intensity=rng.uniform(0, 1, len(pts)).astype(np.float32), labels=lab[ok],
                   pose=pose, sequence="synthetic", frame=f)


def _dataset_scans(root: str, frames: int) -> Iterator[Scan]:
    from labelprop.datasets.semantickitti import SemanticKittiDataset

    ds = SemanticKittiDataset(root)
    seq = ds.sequences()[0]
    for f in ds.frame_ids(seq)[:frames]:
        scan = ds.read(seq, f)
        if scan.labels is None:  # the oracle needs labels: unlabelled frames time the same with -1
            scan.labels = np.full(len(scan), -1, np.int64)
        yield scan


# --------------------------------------------------------------------------------------
# baselines
# --------------------------------------------------------------------------------------
def reference_propagator(prop: RadiusVotePropagator) -> RadiusVoteReference:
    """The baseline: ``radius_vote_reference`` (a k-d tree ball query and the plain vote) with the vote
    rule of ``prop``."""
    ref = RadiusVoteReference(d_p=prop.d_p, min_weight=prop.min_weight, kernel=prop.kernel, confidence=prop.confidence)
    ref.bind(prop.context)
    return ref


SECOND_CORE_BUSY = 1.5
"""Both-cores check over the one-core one above which the summary says the second core was taken:
on the 2-core machine with nothing else running the ratio read 1.0-1.4 (memory bandwidth is
shared), with the other core fully taken it would read ~2."""


def machine_check(repeats: int = 5, seed: int = 0) -> Dict[str, float]:
    """``{"one_core": ms, "both_cores": ms}``: median ms of a fixed numpy workload like the stages'
    passes (random gathers, a sort, a sorted search, elementwise passes over 1M elements), on one
    thread, then on two threads at once (numpy leaves the GIL in these passes; the slower thread's
    median). Shared CPUs drift in speed within minutes, so the bench times it before and after the
    frames: two runs compare fairly only when it agrees. The two-thread figure stays close to the
    one-thread one when the machine gives the bench both cores and reaches up to twice it when other
    work holds one (which halves what the propagator's two processes and the pipeline's two threads
    get, and which the one-thread figure cannot show)."""
    rng = np.random.default_rng(seed)
    n = 1 << 20
    keys = np.sort(rng.integers(0, 1 << 40, n))
    needles = np.sort(rng.integers(0, 1 << 40, n // 8))
    perm = rng.permutation(n)
    x = rng.random(n, dtype=np.float32)

    def median_ms() -> float:
        laps = []
        for _ in range(max(1, int(repeats))):
            t0 = time.perf_counter()
            y = np.take(x, perm)
            np.searchsorted(keys, needles)
            np.argsort(perm[: n // 4], kind="stable")
            y *= y
            np.exp(-y, out=y)
            np.flatnonzero(y > 0.5)
            laps.append(time.perf_counter() - t0)
        return _median_ms(laps)

    one_core = median_ms()
    with ThreadPoolExecutor(max_workers=2) as pool:  # both threads only read the arrays above
        both_cores = max(job.result() for job in [pool.submit(median_ms) for _ in range(2)])
    return {"one_core": one_core, "both_cores": both_cores}


def check_line(cal: Dict[str, float], what: str) -> str:
    """The summary's machine-check line for ``calibration_ms`` figures (``start``, ``end`` and, when
    timed, ``both_cores_start``, ``both_cores_end``), ``what``: what ran in between."""
    line = (f"  machine check: a fixed numpy workload took {cal['start']:.1f} ms before the {what} and "
            f"{cal['end']:.1f} ms after (runs compare fairly when these agree)")
    if "both_cores_start" in cal and "both_cores_end" in cal:
        ratio = max(cal["both_cores_start"] / cal["start"], cal["both_cores_end"] / cal["end"])
        verdict = ("the second core was busy elsewhere: the run had less than two cores" if ratio > SECOND_CORE_BUSY
                   else "both cores free")
        line += (f"; on both cores at once {cal['both_cores_start']:.1f} and {cal['both_cores_end']:.1f} ms "
                 f"({ratio:.2f}x, {verdict})")
    return line


def calibration_figures(before: Dict[str, float], after: Dict[str, float]) -> Dict[str, float]:
    """The ``calibration_ms`` entry of the figures from two :func:`machine_check` results."""
    return {"start": before["one_core"], "end": after["one_core"],
            "both_cores_start": before["both_cores"], "both_cores_end": after["both_cores"]}


def _median_ms(values: List[float]) -> float:
    return float(np.median(values) * 1000.0) if values else float("nan")


def _simulated_scans(sensor: str, frames: int, seed: int, folder: Path) -> Iterator[Scan]:
    """A drive of the project's simulator (SemanticKITTI tree under ``folder``, reused when complete)."""
    from labelprop.simulator import simulate_sequence

    velodyne = folder / "sequences" / "00" / "velodyne"
    if not velodyne.is_dir() or len(list(velodyne.glob("*.bin"))) < frames:
        simulate_sequence(folder, sensor=sensor, scene_seed=seed + 1, frames=frames, progress=False)
    return _dataset_scans(str(folder), frames)


def run(
    sequence_root: Optional[str] = None,
    frames: int = 40,
    num_scans: int = 20,
    out_dir: str = ".",
    baseline_frames: int = 3,
    memory_frames: int = 1000,
    seed: int = 0,
    sensor: Optional[str] = "hdl64",
    workers: int = 1,
    overlap: bool = True,
) -> Dict[str, object]:
    """Run the benchmark; returns (and writes to ``out_dir/geometric.json``) the figures.

    The scans come from ``sequence_root`` (a SemanticKITTI tree), else from the
    simulator with ``sensor`` (scene seed ``seed + 1``), else (``sensor=None``)
    from :func:`synthetic_street`. Stage times are medians over the frames after
    the window holds ``num_scans`` scans (all frames after the first when the run
    is shorter). ``workers``: the propagator's processes (``propagator.workers``); ``overlap``: the
    clusterer and the densifier beside the insert's preparation (``pipeline.overlap``)."""
    ls = load_label_set("semantickitti")
    ctx = RunContext(label_set=ls, seed=seed)
    stages = dict(
        odometry=DatasetPoses(), accumulator=VoxelWindowAccumulator(num_scans=num_scans),
        propagator=RadiusVotePropagator(workers=workers), clusterer=KMeansClusterer(), densifier=SubvoxelDensifier(),
        segmenter=GroundTruthSegmenter(), fuser=NetworkOverrideFuser(),
    )
    pipe = Pipeline("labelprop", stages, ctx, overlap=overlap)
    if sequence_root:
        scans, source = _dataset_scans(sequence_root, frames), str(sequence_root)
    elif sensor:
        scans = _simulated_scans(sensor, frames, seed, Path(out_dir) / "data" / sensor)
        source = f"simulator:{sensor}"
    else:
        scans, source = synthetic_street(frames, seed), "synthetic_street"
    warm = max(1, min(num_scans, frames - 1))  # measure once the window is full
    per_stage: Dict[str, List[float]] = {k: [] for k in GEOMETRIC}
    prop_steps: Dict[str, List[float]] = {}
    totals: List[float] = []
    base_prop: List[float] = []
    ours_prop: List[float] = []
    base_km: List[float] = []
    ours_km: List[float] = []
    agree: List[float] = []
    sizes: List[int] = []
    ref_sizes: List[int] = []
    batch_sizes: List[int] = []
    residual: List[int] = []
    measured = 0
    from tqdm import tqdm

    frame_wall: List[float] = []
    frame_cpu: List[float] = []
    baseline_inputs: List[tuple] = []
    check_before = machine_check(seed=seed)
    for i, scan in enumerate(tqdm(scans, total=frames, desc="geometric bench", unit="frame", disable=None)):
        ref = pipe.accumulator.reference()
        # CPU of this process and of the propagator's worker processes
        cpu0, wall0 = time.process_time() + pipe.propagator.worker_cpu_seconds(), time.perf_counter()
        res = pipe.process(scan)
        cpu1, wall1 = time.process_time() + pipe.propagator.worker_cpu_seconds(), time.perf_counter()
        if i < warm:
            continue
        measured += 1
        # CPU time of all the process's threads against the wall time of the same frame: more CPU than
        # the stages' own threads can use means helper threads spin (numpy's OpenBLAS did, see
        # docs/performance.md)
        frame_cpu.append(cpu1 - cpu0)
        frame_wall.append(wall1 - wall0)
        secs = res.seconds
        for k in GEOMETRIC:
            per_stage[k].append(secs.get(k, 0.0))
        totals.append(sum(secs.get(k, 0.0) for k in GEOMETRIC))
        for k, v in getattr(pipe.propagator, "step_seconds", {}).items():
            prop_steps.setdefault(k, []).append(v)
        sizes.append(len(scan))
        ref_sizes.append(len(ref))
        batch_sizes.append(len(res.batch))
        residual.append(len(res.propagation.residual))
        if len(ref):  # the last frames' inputs for the baselines, timed after the frames
            baseline_inputs = (baseline_inputs + [(res.points_world, res.propagation.residual)])[-baseline_frames:]
    calibration = calibration_figures(check_before, machine_check(seed=seed))
    # the baselines after the measured frames, so that their seconds-long runs disturb none of them:
    # both propagations on the final reference (identical work for both), K-means on each frame's residual
    ref_now = pipe.accumulator.reference()
    plain = reference_propagator(pipe.propagator)
    for points_world, res_rows in baseline_inputs if len(ref_now) else []:
        t0 = time.perf_counter()
        ours = pipe.propagator.propagate(ref_now, points_world)
        ours_prop.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        theirs = plain.propagate(ref_now, points_world).labels
        base_prop.append(time.perf_counter() - t0)
        agree.append(float((ours.labels == theirs).mean()))
        rpts = points_world[res_rows].astype(np.float64)
        if len(rpts) >= 20:
            from scipy.cluster.vq import kmeans2

            km = KMeansClusterer()
            km.bind(ctx)
            t0 = time.perf_counter()
            km.cluster(points_world, res_rows)
            ours_km.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            kmeans2(rpts, 20, iter=km.max_iterations, minit="++", seed=seed)
            base_km.append(time.perf_counter() - t0)
    peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    # memory over a long sequence, accumulator only
    memory = {}
    if memory_frames > 0:
        acc = VoxelWindowAccumulator(num_scans=num_scans)
        t_ins: List[float] = []
        # the street repeats every 30 m and the ego drives 1 m per frame: scan f + 30 equals scan f in the
        # sensor frame (static parts), so 30 generated scans, shifted along the road, make any length; a run
        # of fewer frames generates only the scans it inserts (each costs ~0.3 s; the first ones are the same)
        cycle = list(itertools.islice(synthetic_street(30, seed + 1), memory_frames))
        for f in tqdm(range(memory_frames), desc="reference memory", unit="frame", disable=None):
            scan = cycle[f % 30]
            pose = scan.pose.copy()
            pose[0, 3] = float(f)
            w = (scan.points.astype(np.float64) + pose[:3, 3]).astype(np.float32)
            t0 = time.perf_counter()
            acc.insert(w, scan.labels, np.ones(len(w), np.float32), f, pose, scan.intensity)
            t_ins.append(time.perf_counter() - t0)
            if f + 1 in (100, memory_frames):
                memory[f"frame_{f + 1}_mb"] = acc.memory_bytes() / 2**20
                memory[f"frame_{f + 1}_points"] = len(acc.reference())
        memory["insert_ms_median"] = _median_ms(t_ins)
        if "frame_100_mb" in memory:
            memory["ratio_last_over_100"] = memory[f"frame_{memory_frames}_mb"] / memory["frame_100_mb"]

    pipe.propagator.close()
    figures: Dict[str, object] = {
        "source": source,
        "propagator_workers": pipe.propagator.workers,
        "pipeline_overlap": pipe.overlap,
        "frames_measured": measured,
        "num_scans": num_scans,
        "points_per_scan_median": float(np.median(sizes)) if sizes else 0.0,
        "reference_points_median": float(np.median(ref_sizes)) if ref_sizes else 0.0,
        "residual_points_median": float(np.median(residual)) if residual else 0.0,
        "batch_points_median": float(np.median(batch_sizes)) if batch_sizes else 0.0,
        "ms_per_frame_median": {k: _median_ms(v) for k, v in per_stage.items()},
        "geometric_total_ms_median": _median_ms(totals),
        "propagator_steps_ms_median": {k: _median_ms(v) for k, v in prop_steps.items()},
        "frame_wall_ms_median": _median_ms(frame_wall),
        "frame_process_cpu_ms_median": _median_ms(frame_cpu),
        "peak_rss_mb": peak_rss_mb,
        "calibration_ms": calibration,
        "baselines": {
            "propagation_ours_ms": _median_ms(ours_prop),
            "propagation_reference_ms": _median_ms(base_prop),
            "propagation_speedup": (float(np.median(base_prop) / np.median(ours_prop)) if ours_prop else None),
            "propagation_label_agreement": float(np.mean(agree)) if agree else None,
            "kmeans_ours_ms": _median_ms(ours_km),
            "kmeans_scipy_kmeans2_ms": _median_ms(base_km),
            "kmeans_speedup": (float(np.median(base_km) / np.median(ours_km)) if ours_km else None),
        },
        "memory": memory,
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / "geometric.json", json.dumps(figures, indent=2))
    if measured:
        from labelprop.viz import write_png

        write_png(out / "geometric.png", chart(figures))
    log.info("geometric benchmark:\n%s", json.dumps(figures, indent=2))
    log.info("\n%s", summary(figures))
    return figures


GOAL_MS = 100.0
"""The issue's goal for all geometric stages together (10 Hz on 2 CPU cores)."""


def chart(figures: Dict[str, object]) -> np.ndarray:
    """What dominates a frame, as an ``(H, W, 3)`` uint8 picture: the stages' median ms against the
    goal, then the propagator's steps (written as ``geometric.png`` beside ``geometric.json``)."""
    from labelprop.viz import bar_chart, stack_images

    ms = dict(figures["ms_per_frame_median"])
    total = float(figures["geometric_total_ms_median"])
    stages = bar_chart(list(ms) + ["total"], ["median ms per frame"], np.array([list(ms.values()) + [total]]),
                       np.array([[70, 110, 180]], np.uint8), y_max=max(total, GOAL_MS) * 1.15,
                       title=f"geometric stages: {total:.0f} ms per frame", y_label="ms",
                       lines=[(GOAL_MS, f"goal {GOAL_MS:.0f} ms")])
    steps = figures.get("propagator_steps_ms_median") or {}
    if not steps:
        return stages
    step_img = bar_chart(list(steps), ["median ms per frame"], np.array([list(steps.values())]),
                         np.array([[200, 120, 60]], np.uint8), title="propagator steps", y_label="ms")
    return stack_images([stages, step_img], gap=12)


def summary(figures: Dict[str, object]) -> str:
    """The figures a person reads first, as a small table."""
    ms = figures["ms_per_frame_median"]
    total = figures["geometric_total_ms_median"]
    lines = [f"geometric stages on {figures['source']} ({figures['frames_measured']} frames measured, "
             f"{figures['points_per_scan_median']:.0f} points per scan, reference {figures['reference_points_median']:.0f}, "
             f"propagator workers {figures.get('propagator_workers', 1)}, "
             f"overlap {'on' if figures.get('pipeline_overlap', False) else 'off'}):"]
    lines += [f"  {k:<12s} {v:8.1f} ms" for k, v in ms.items()]
    verdict = "met" if total <= GOAL_MS else f"NOT met, {total / GOAL_MS:.1f}x over"
    lines.append(f"  {'total':<12s} {total:8.1f} ms   (goal {GOAL_MS:.0f} ms: {verdict})")
    steps = figures.get("propagator_steps_ms_median") or {}
    if steps:
        lines.append("  propagator steps (ms): " + ", ".join(f"{k} {v:.1f}" for k, v in steps.items()))
    if figures.get("frame_wall_ms_median", 0) > 0:
        cpu, wall = figures["frame_process_cpu_ms_median"], figures["frame_wall_ms_median"]
        lines.append(f"  whole frame: {wall:.1f} ms wall, {cpu:.1f} ms CPU over all threads and workers "
                     f"({cpu / wall:.2f} cores busy)")
    cal = figures.get("calibration_ms") or {}
    if cal:
        lines.append(check_line(cal, "frames"))
    base = figures["baselines"]
    if base.get("propagation_speedup"):
        lines.append(f"  propagation vs radius_vote_reference: {base['propagation_speedup']:.1f}x "
                     f"(label agreement {base['propagation_label_agreement']:.3f})")
    if base.get("kmeans_speedup"):
        lines.append(f"  K-means vs kmeans2: {base['kmeans_speedup']:.2f}x")
    mem = figures.get("memory") or {}
    if "ratio_last_over_100" in mem:
        last = [k for k in mem if k.startswith("frame_") and k.endswith("_mb") and k != "frame_100_mb"]
        lines.append(f"  reference memory: {mem['frame_100_mb']:.2f} MB at frame 100, {mem[last[0]]:.2f} MB at "
                     f"{last[0][6:-3]} (ratio {mem['ratio_last_over_100']:.6f})")
    lines.append(f"  peak RSS {figures['peak_rss_mb']:.0f} MB")
    return "\n".join(lines)


if __name__ == "__main__":  # python -m labelprop.bench.geometric [root] [frames]
    import sys

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    root = sys.argv[1] if len(sys.argv) > 1 and sys.argv[1] != "-" else None
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 40
    mem = int(sys.argv[3]) if len(sys.argv) > 3 else 1000
    run(root, n, 20, "bench_out", memory_frames=mem)
