"""Benchmark of the whole method: every stage of a frame, network included (suite ``pipeline``).

``run(...)`` runs 3DLabelProp and, in the same process and on the same frames, the paper's two
baselines (single-scan and pseudo-dense) with the same backbone, each with its own shipped model
(``demo``, ``demo_single_scan``, ``demo_pseudo_dense``; ``srunet_small`` by default, ``kpconv_small``
ships the same three names). The scans come from the
simulator (sensor ``hdl64``, the unseen scene seed 90210 of docs/results.md) or from a SemanticKITTI
tree (``sequence_root``). The pipelines are built from the same config tree as ``labelprop-infer``
(``overrides`` reach every method), and every frame goes through :meth:`Pipeline.process`.

Per method it reports, over the frames after the reference window is full (``warmup`` frames,
``num_scans`` by default): the median milliseconds of each stage the pipeline times, the part of the
frame no stage claims (``other``: the world transform, the result's assembly), the frame's wall time
and CPU time (all threads and the propagator's worker processes),
Hz (frames per second of wall time over the measured frames), the share of the scan's points the
propagation labelled, the points sent to the network per frame, the network's own steps when the
segmenter records them (``prepare``, ``forward``, ``scores``), the peak resident memory while the
method ran and the method's mIoU over all its frames. ``ms_per_frame_mean`` holds the stages' means,
which add up to the mean frame exactly (medians need not). ``network_calibration`` is the
calibration of the network's labels on the current points over all frames (:class:`Calibration`):
the confidences 3DLabelProp inserts into its reference, so the share above 0.5 bounds what the
paper's rule can propagate from them.

The odometry stages are timed apart, on the same scans (``odometry``): the dataset poses and
KISS-ICP, with KISS-ICP's translation error against the dataset poses (anchored at the first scan's
pose) and its frame-to-frame motion's error against theirs. ``calibration_ms`` times the geometric
suite's fixed numpy workload before and after the methods: a shared machine's slowdown shows there.
``pipeline.png`` beside ``pipeline.json`` shows each method's stages and whole frame against 1 Hz
(:func:`chart`).
"""

from __future__ import annotations

import json
import logging
import re
import resource
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Sequence

import numpy as np

from labelprop.bench.geometric import calibration_figures, check_line, machine_check
from labelprop.errors import ConfigError
from labelprop.progress import FrameProgress

log = logging.getLogger(__name__)

METHODS: Dict[str, str] = {"labelprop": "labelprop", "single_scan": "single_scan", "pseudo_dense": "pseudo_dense"}
"""Method name in bench.json -> pipeline mode."""

DEFAULT_CHECKPOINTS: Dict[str, str] = {
    "labelprop": "demo", "single_scan": "demo_single_scan", "pseudo_dense": "demo_pseudo_dense",
}
"""The shipped model of each method, the same names for ``srunet_small`` and ``kpconv_small`` (docs/results.md)."""

UNSEEN_SCENE_SEED = 90210
"""The simulated drive no shipped model was trained on (docs/results.md, the sensor-shift table)."""

STAGE_ORDER = ("odometry", "accumulator", "propagator", "clusterer", "densifier", "segmenter", "fuser")


# --------------------------------------------------------------------------------------
# peak memory of one method
# --------------------------------------------------------------------------------------
def _status_kib(field: str) -> Optional[int]:
    try:
        text = Path("/proc/self/status").read_text()
    except OSError:
        return None
    found = re.search(rf"^{field}:\s+(\d+)\s+kB", text, re.M)
    return int(found.group(1)) if found else None


def reset_peak_memory() -> bool:
    """Reset this process's peak resident set size to its current one (Linux: ``clear_refs`` 5).

    Returns False where the kernel offers no reset; :func:`peak_memory_mb` then reads the process's
    peak since its start."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return _status_kib("VmHWM") is not None


def peak_memory_mb() -> float:
    """Peak resident memory in MiB since the last :func:`reset_peak_memory` (else since the start)."""
    kib = _status_kib("VmHWM")
    if kib is None:
        kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kib / 1024.0


@contextmanager
def torch_threads(threads: Optional[int]) -> Iterator[None]:
    """torch's intra-op threads set to ``threads`` inside the block (None: unchanged)."""
    import torch

    before = torch.get_num_threads()
    if threads:
        torch.set_num_threads(int(threads))
    try:
        yield
    finally:
        torch.set_num_threads(before)


# --------------------------------------------------------------------------------------
# data
# --------------------------------------------------------------------------------------
def simulated_root(folder: Path, sensor: str, scene_seed: int, frames: int) -> Path:
    """A simulated SemanticKITTI tree of at least ``frames`` scans under ``folder`` (reused when complete)."""
    from labelprop.simulator import simulate_sequence

    velodyne = folder / "sequences" / "00" / "velodyne"
    if not velodyne.is_dir() or len(list(velodyne.glob("*.bin"))) < frames:
        log.info("simulating %d %s scans of scene %d into %s", frames, sensor, scene_seed, folder)
        simulate_sequence(folder, sensor=sensor, scene_seed=scene_seed, frames=frames, progress=False)
    return folder


@dataclass
class Calibration:
    """Confidence against correctness of the labels a method inserts into its reference (the
    ``c_i`` of the propagation rule ``c_i * K(d) > 0.5``), over labelled points, in ``bins`` equal
    confidence bins. Accumulated frame by frame (memory independent of the sequence length)."""

    bins: int = 10
    counts: np.ndarray = field(init=False)
    correct: np.ndarray = field(init=False)
    confidence: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.counts = np.zeros(self.bins, np.int64)
        self.correct = np.zeros(self.bins, np.int64)
        self.confidence = np.zeros(self.bins, np.float64)

    def update(self, confidences: np.ndarray, labels: np.ndarray, truth: np.ndarray) -> None:
        """``(n,)`` float32 confidences and int64 predicted labels of points whose ``truth`` is known."""
        keep = truth >= 0
        conf = np.asarray(confidences, np.float64)[keep]
        b = np.minimum((conf * self.bins).astype(np.int64), self.bins - 1)
        self.counts += np.bincount(b, minlength=self.bins)
        self.correct += np.bincount(b, weights=(labels[keep] == truth[keep]), minlength=self.bins).astype(np.int64)
        self.confidence += np.bincount(b, weights=conf, minlength=self.bins)

    def figures(self) -> Dict[str, object]:
        """``ece`` (expected calibration error), ``accuracy``, ``mean_confidence``, the share of points
        above 0.5 (those the rule can propagate from), and the reliability diagram's rows."""
        total = int(self.counts.sum())
        if not total:
            return {"points": 0}
        nz = self.counts > 0
        acc = np.where(nz, self.correct / np.maximum(self.counts, 1), np.nan)
        conf = np.where(nz, self.confidence / np.maximum(self.counts, 1), np.nan)
        ece = float(np.nansum(self.counts / total * np.abs(acc - conf)))
        return {
            "points": total,
            "ece": ece,
            "accuracy": float(self.correct.sum() / total),
            "mean_confidence": float(self.confidence.sum() / total),
            "above_half_share": float(self.counts[self.bins // 2:].sum() / total) if self.bins % 2 == 0 else None,
            "reliability": [{"bin": [i / self.bins, (i + 1) / self.bins], "points": int(self.counts[i]),
                             "accuracy": None if not nz[i] else float(acc[i]),
                             "confidence": None if not nz[i] else float(conf[i])} for i in range(self.bins)],
        }


def fit_temperature(probabilities: np.ndarray, truth: np.ndarray, low: float = 0.05, high: float = 20.0,
                    steps: int = 60) -> float:
    """The softmax temperature ``T`` minimising the negative log-likelihood of ``truth`` under
    ``softmax(log(p) / T)`` (temperature scaling; the logits are ``log p`` up to a constant per row).

    Args:
        probabilities: ``(n, C)`` float32 class probabilities of validation points (rows sum to 1).
        truth: ``(n,)`` int64 their labels (rows with -1 are left out).
        low, high: the search interval; steps: golden-section iterations on ``log T``.
    """
    keep = truth >= 0
    logp = np.log(np.clip(np.asarray(probabilities, np.float64)[keep], 1e-12, 1.0))
    y = np.asarray(truth)[keep]
    if not len(y):
        raise ConfigError("fit_temperature: no labelled validation point")

    def nll(log_t: float) -> float:
        z = logp / np.exp(log_t)
        z -= z.max(axis=1, keepdims=True)
        return float(np.mean(np.log(np.exp(z).sum(axis=1)) - z[np.arange(len(y)), y]))

    a, b = np.log(low), np.log(high)
    g = (np.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = nll(c), nll(d)
    for _ in range(int(steps)):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = nll(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = nll(d)
    return float(np.exp((a + b) / 2.0))


def _median_ms(values: Sequence[float]) -> float:
    return float(np.median(values) * 1000.0) if len(values) else float("nan")


def _mean_ms(values: Sequence[float]) -> float:
    return float(np.mean(values) * 1000.0) if len(values) else float("nan")


# --------------------------------------------------------------------------------------
# one method
# --------------------------------------------------------------------------------------
def run_method(method: str, root: str, frames: int, warmup: int, overrides: Sequence[str],
               segmenter_options: Optional[Dict[str, object]] = None) -> Dict[str, object]:
    """Run one method over the first ``frames`` scans of the tree's first sequence; its figures.

    ``segmenter_options``: values for the segmenter's keys that it has (e.g. ``device``,
    ``checkpoint``; the oracle has neither), set after ``overrides``."""
    from omegaconf import open_dict

    from labelprop.api import compose
    from labelprop.apps.build import build_dataset, build_pipeline
    from labelprop.runner import RunStats

    cfg = compose("infer", [f"dataset.root={root}", f"pipeline={METHODS[method]}", *overrides])
    with open_dict(cfg):
        for key, value in (segmenter_options or {}).items():
            if key in cfg.segmenter:
                cfg.segmenter[key] = value
    dataset = build_dataset(cfg)
    seq = dataset.sequences()[0]
    ids = dataset.frame_ids(seq)[:frames]
    if len(ids) <= warmup:
        raise ConfigError(f"pipeline bench: {len(ids)} frame(s) in {root} sequence {seq}, need more than "
                          f"warmup={warmup}; raise frames or lower warmup")
    pipe = build_pipeline(cfg, dataset.label_set)
    stats = RunStats(dataset.label_set)
    per_stage: Dict[str, List[float]] = {}
    steps: Dict[str, List[float]] = {}
    walls: List[float] = []
    cpus: List[float] = []
    shares: List[float] = []
    net_points: List[int] = []
    sets: List[int] = []
    scan_points: List[int] = []
    calibration = Calibration()
    reset = reset_peak_memory()
    before_mb = peak_memory_mb()
    pipe.reset()
    bar = FrameProgress(ids, f"pipeline bench: {method}")
    try:
        for i, frame in enumerate(bar):
            scan = dataset.read(seq, frame)
            cpu0, t0 = _cpu_seconds(pipe), time.perf_counter()
            res = pipe.process(scan)
            wall = time.perf_counter() - t0
            cpu = _cpu_seconds(pipe) - cpu0
            stats.update(res, wall)
            bar.after(res.seconds, wall)
            net = res.fused.source == res.fused.SOURCE_NETWORK
            if scan.labels is not None and net.any():
                calibration.update(res.fused.confidences[net], res.fused.labels[net], scan.labels[net])
            if i < warmup:
                continue
            walls.append(wall)
            cpus.append(cpu)
            for k in STAGE_ORDER:
                if k in res.seconds or k in per_stage:
                    per_stage.setdefault(k, []).append(res.seconds.get(k, 0.0))
            per_stage.setdefault("other", []).append(wall - sum(res.seconds.values()))
            for k, v in (getattr(pipe.segmenter, "step_seconds", None) or {}).items():
                steps.setdefault(k, []).append(v)
            n = len(scan)
            scan_points.append(n)
            shares.append(float((res.propagation.labels >= 0).sum()) / n if n else 0.0)
            net_points.append(len(res.batch))
            sets.append(res.batch.num_sets)
    finally:
        close = getattr(pipe.propagator, "close", None)
        if close is not None:
            close()
    summary = stats.summary()
    total_s = float(np.sum(walls))
    seg = cfg.segmenter
    return {
        "mode": pipe.mode,
        "checkpoint": seg.get("checkpoint"),
        "temperature": seg.get("temperature"),
        "frames": len(ids),
        "frames_measured": len(walls),
        "hz": len(walls) / total_s if total_s > 0 else None,
        "frame_ms_median": _median_ms(walls),
        "frame_ms_mean": _mean_ms(walls),
        "frame_cpu_ms_median": _median_ms(cpus),
        "ms_per_frame_median": {k: _median_ms(v) for k, v in per_stage.items()},
        "ms_per_frame_mean": {k: _mean_ms(v) for k, v in per_stage.items()},
        "segmenter_steps_ms_median": {k: _median_ms(v) for k, v in steps.items()},
        "propagated_share": float(np.mean(shares)) if shares else 0.0,
        "propagated_share_median": float(np.median(shares)) if shares else 0.0,
        "network_points_median": float(np.median(net_points)) if net_points else 0.0,
        "network_sets_median": float(np.median(sets)) if sets else 0.0,
        "scan_points_median": float(np.median(scan_points)) if scan_points else 0.0,
        "peak_memory_mb": peak_memory_mb(),
        "peak_memory_scope": "method" if reset else "process",
        "memory_before_mb": before_mb,
        "miou": summary["miou"],
        "miou_frames": summary["frames_labelled"],
        "network_calibration": calibration.figures(),
    }


def _cpu_seconds(pipe) -> float:
    """CPU seconds of this process's threads and of the propagator's worker processes (a shared
    machine slows the wall clock of a frame, much less the CPU time its work takes)."""
    workers = getattr(pipe.propagator, "worker_cpu_seconds", None)
    return time.process_time() + (workers() if workers is not None else 0.0)


def time_odometry(name: str, root: str, frames: int, overrides: Sequence[str]) -> Dict[str, object]:
    """Median ms per scan of odometry ``name`` over the first ``frames`` scans, and for a stage other
    than the dataset poses its translation error against them (anchored at the first scan's pose)."""
    from labelprop.api import compose
    from labelprop.apps.build import build_dataset, build_stages
    from labelprop.stages import RunContext

    extra = ["odometry.anchor=dataset"] if name == "kiss_icp" else []
    cfg = compose("infer", [f"dataset.root={root}", f"odometry={name}", *extra, *overrides])
    dataset = build_dataset(cfg)
    stage = build_stages(cfg, "labelprop")["odometry"]
    stage.bind(RunContext(label_set=dataset.label_set, seed=int(cfg.seed)))
    stage.reset()
    call = getattr(stage, "estimate", None) or stage.register  # the stage's per-scan method
    seq = dataset.sequences()[0]
    laps: List[float] = []
    errors: List[float] = []
    steps: List[float] = []
    failures = 0
    previous = None
    for frame in dataset.frame_ids(seq)[:frames]:
        scan = dataset.read(seq, frame)
        t0 = time.perf_counter()
        out = call(scan)
        laps.append(time.perf_counter() - t0)
        failures += int(not out.ok)
        if scan.pose is None:
            previous = None
            continue
        est, ref = np.asarray(out.pose, np.float64), np.asarray(scan.pose, np.float64)
        errors.append(float(np.linalg.norm(est[:3, 3] - ref[:3, 3])))
        if previous is not None:  # the frame-to-frame motion against the dataset's
            step = np.linalg.solve(previous[0], est)[:3, 3] - np.linalg.solve(previous[1], ref)[:3, 3]
            steps.append(float(np.linalg.norm(step)))
        previous = (est, ref)
    figures: Dict[str, object] = {"ms_median": _median_ms(laps), "frames": len(laps), "failures": failures}
    if name != "poses" and errors:
        figures["translation_error_m_median"] = float(np.median(errors))
        figures["translation_error_m_max"] = float(np.max(errors))
        if steps:
            figures["step_translation_error_m_median"] = float(np.median(steps))
    return figures


# --------------------------------------------------------------------------------------
# the suite
# --------------------------------------------------------------------------------------
def run(
    sequence_root: Optional[str] = None,
    sensor: str = "hdl64",
    scene_seed: int = UNSEEN_SCENE_SEED,
    frames: int = 30,
    num_scans: int = 20,
    warmup: Optional[int] = None,
    segmenter: str = "srunet_small",
    checkpoints: Optional[Dict[str, Optional[str]]] = None,
    methods: Sequence[str] = tuple(METHODS),
    odometry: Sequence[str] = ("poses", "kiss_icp"),
    device: str = "cpu",
    threads: Optional[int] = None,
    overrides: Sequence[str] = ("propagator.workers=2",),
    out_dir: str = ".",
) -> Dict[str, object]:
    """Run the suite; returns (and writes to ``out_dir/pipeline.json``) the figures.

    Args:
        sequence_root: a SemanticKITTI tree (its first sequence); None: simulate ``frames`` scans of
            ``sensor`` with ``scene_seed`` under ``out_dir/data``.
        frames: scans per method; ``warmup``: the first frames left out of the timings (None:
            ``num_scans``, so that the reference window is full, at most ``frames - 1``).
        num_scans: ``N_s`` (``accumulator.num_scans``).
        segmenter: the backbone of every method; ``checkpoints``: method -> checkpoint (None or a
            missing entry: the shipped one of :data:`DEFAULT_CHECKPOINTS`; an empty string: none).
        methods: any of ``labelprop``, ``single_scan``, ``pseudo_dense``.
        odometry: the odometry stages timed apart (``poses``, ``kiss_icp``); the methods themselves
            use the config's odometry (``overrides`` may choose one).
        device: ``segmenter.device``; ``threads``: torch's intra-op threads during the suite (None:
            unchanged).
        overrides: more ``labelprop-infer`` overrides, given to every method (default: the propagator
            in 2 processes, as the geometric suite: the suite's goal is for 2 cores).
    """
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ConfigError(f"pipeline bench: unknown method(s) {unknown}; choose from {', '.join(METHODS)}")
    if frames < 2:
        raise ConfigError(f"pipeline bench: frames={frames} must be at least 2")
    warm = min(num_scans, frames - 1) if warmup is None else int(warmup)
    if not 0 <= warm < frames:
        raise ConfigError(f"pipeline bench: warmup={warm} must be in [0, frames={frames})")
    out = Path(out_dir)
    if sequence_root:
        root, source = str(sequence_root), str(sequence_root)
    else:
        root = str(simulated_root(out / "data" / f"{sensor}_{scene_seed}", sensor, scene_seed, frames))
        source = f"simulator:{sensor}:scene_{scene_seed}"
    chosen = dict(DEFAULT_CHECKPOINTS)
    chosen.update({k: v for k, v in (checkpoints or {}).items() if v is not None})
    common = [f"dataset.num_frames={frames}", f"accumulator.num_scans={num_scans}", f"segmenter={segmenter}",
              "progress=false"]
    figures: Dict[str, object] = {
        "source": source,
        "segmenter": segmenter,
        "device": device,
        "frames": frames,
        "warmup": warm,
        "num_scans": num_scans,
        "overrides": list(overrides),
        "methods": {},
        "odometry": {},
    }
    import torch

    check_before = machine_check()
    with torch_threads(threads):
        figures["torch_threads"] = torch.get_num_threads()
        for name in odometry:
            figures["odometry"][name] = time_odometry(name, root, frames, list(overrides))
        for method in methods:
            ckpt = chosen.get(method) or None
            log.info("pipeline bench: %s (%s, checkpoint %s) over %d frames", method, segmenter, ckpt or "none", frames)
            figures["methods"][method] = run_method(method, root, frames, warm, [*common, *overrides],
                                                    {"device": device, "checkpoint": ckpt})
    figures["calibration_ms"] = calibration_figures(check_before, machine_check())
    out.mkdir(parents=True, exist_ok=True)
    (out / "pipeline.json").write_text(json.dumps(figures, indent=2))
    if figures["methods"]:
        from labelprop.viz import write_png

        write_png(out / "pipeline.png", chart(figures))
    log.info("\n%s", summary(figures))
    return figures


GOAL_MS = 1000.0
"""The issue's goal for a whole 3DLabelProp frame (1 Hz on 2 CPU cores)."""

METHOD_COLORS = {"labelprop": (70, 110, 180), "single_scan": (230, 150, 50), "pseudo_dense": (120, 170, 90)}
"""Bar colours of the methods in :func:`chart`."""


def chart(figures: Dict[str, object]) -> np.ndarray:
    """Where a frame's time goes, per method, as an ``(H, W, 3)`` uint8 picture: the stages' median ms
    side by side, the whole frame last, against the 1 Hz goal (written as ``pipeline.png``)."""
    from labelprop.viz import bar_chart

    methods = figures["methods"]
    stages = [k for k in (*STAGE_ORDER, "other")
              if any(m["ms_per_frame_median"].get(k, 0.0) >= 0.5 for m in methods.values())]
    values = np.array([[m["ms_per_frame_median"].get(k, np.nan) for k in stages] + [m["frame_ms_median"]]
                       for m in methods.values()])
    colors = np.array([METHOD_COLORS.get(name, (128, 128, 128)) for name in methods], np.uint8)
    top = max(float(np.nanmax(values)) if np.isfinite(values).any() else 0.0, GOAL_MS) * 1.15
    series = [f"{name} {m['hz'] or 0.0:.2f} Hz" for name, m in methods.items()]
    return bar_chart(stages + ["frame"], series, values, colors, y_max=top, y_label="median ms per frame",
                     title=f"whole frame, {figures['segmenter']} on {figures['device']}",
                     lines=[(GOAL_MS, "1 Hz")])


def summary(figures: Dict[str, object]) -> str:
    """The figures a person reads first: one row per method, then the stages' medians."""
    lines = [f"whole frame on {figures['source']}, segmenter {figures['segmenter']} on {figures['device']} "
             f"({figures['frames']} frames, {figures['warmup']} of warm-up, N_s = {figures['num_scans']}, "
             f"torch threads {figures.get('torch_threads')}):"]
    lines.append(f"  {'method':<13s} {'Hz':>6s} {'frame ms':>9s} {'CPU ms':>8s} {'propagated':>10s} {'net points':>10s} "
                 f"{'peak MB':>8s} {'mIoU':>6s} {'ECE':>6s} {'conf>0.5':>8s}")
    for name, m in figures["methods"].items():
        hz = m["hz"] or 0.0
        miou = "-" if m["miou"] is None else f"{m['miou']:.1f}"
        cal = m.get("network_calibration") or {}
        ece = f"{cal['ece']:.3f}" if "ece" in cal else "-"
        half = f"{cal['above_half_share']:.1%}" if cal.get("above_half_share") is not None else "-"
        lines.append(f"  {name:<13s} {hz:6.2f} {m['frame_ms_median']:9.0f} {m['frame_cpu_ms_median']:8.0f} "
                     f"{m['propagated_share']:10.1%} "
                     f"{m['network_points_median']:10.0f} {m['peak_memory_mb']:8.0f} {miou:>6s} {ece:>6s} {half:>8s}")
    for name, m in figures["methods"].items():
        stages = ", ".join(f"{k} {v:.0f}" for k, v in m["ms_per_frame_median"].items())
        lines.append(f"  {name} stages (median ms): {stages}")
        if m["segmenter_steps_ms_median"]:
            lines.append(f"  {name} network steps (median ms): "
                         + ", ".join(f"{k} {v:.0f}" for k, v in m["segmenter_steps_ms_median"].items()))
    for name, o in figures["odometry"].items():
        err = ""
        if "translation_error_m_median" in o:
            err = f", translation error median {o['translation_error_m_median']:.2f} m"
        if "step_translation_error_m_median" in o:
            err += f", frame-to-frame {o['step_translation_error_m_median']:.3f} m"
        lines.append(f"  odometry {name}: {o['ms_median']:.1f} ms per scan{err}")
    cal = figures.get("calibration_ms") or {}
    if "start" in cal and "end" in cal:
        lines.append(check_line(cal, "methods"))
    return "\n".join(lines)
