"""The pipeline runner: wires the stages per frame.

Three modes, the method and the paper's two baselines:

* ``labelprop``: odometry -> propagate from the reference cloud -> cluster the
  residual points -> densify -> segment the clusters -> fuse -> insert.
* ``single_scan``: the segmenter on the current scan alone (sensor frame); no
  odometry, no reference cloud.
* ``pseudo_dense``: the segmenter on the whole accumulated cloud plus the
  current scan, expressed in the current sensor frame; the scan's labels are
  read off that prediction and inserted into the reference.

After each frame the current scan enters the reference cloud with its fused
labels and confidences, or with ground truth at confidence 1 when the
segmenter is the oracle (``segmenter=ground_truth``): the training-cluster
generation mode.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from typing import Dict, Optional

import numpy as np

from labelprop.errors import ConfigError
from labelprop.frame_cache import FrameCache
from labelprop.stages import (
    Accumulator,
    Clusterer,
    Densifier,
    Fuser,
    Odometry,
    Propagator,
    RunContext,
    Segmenter,
)
from labelprop.types import (
    Clusters,
    FusedLabels,
    PointSetBatch,
    Propagation,
    ReferenceCloud,
    Scan,
    SegmentationScores,
)
from labelprop.workers import InThread, one_torch_thread

log = logging.getLogger(__name__)

MODES = ("labelprop", "single_scan", "pseudo_dense")
STAGES_USED = {
    "labelprop": ("odometry", "accumulator", "propagator", "clusterer", "densifier", "segmenter", "fuser"),
    "single_scan": ("segmenter", "fuser"),
    "pseudo_dense": ("odometry", "accumulator", "segmenter", "fuser"),
}


def _prepared(plan) -> dict:
    """The keyword that hands a stage its prepared plan: passed only when there is one, so stages
    without the optional step keep their plain signature."""
    return {} if plan is None else {"prepared": plan}


def _overrides(stage: object, base: type, hook: str) -> bool:
    """True when ``stage`` implements the optional ``hook`` of its ``base`` class."""
    return getattr(type(stage), hook) is not getattr(base, hook)


def _thread_safe(*stages: object) -> bool:
    """True when every one of ``stages`` may run in a thread beside the others (:attr:`Stage.thread_safe`)."""
    return all(getattr(stage, "thread_safe", False) for stage in stages)


def transform(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Apply a ``(4, 4)`` pose to ``(N, 3)`` points; float32 out (computed in float64).

    One output column at a time, without a matrix product: numpy's product goes through OpenBLAS,
    whose threads then spin for a while on the other cores, slowing the next stages' torch threads."""
    pose = np.asarray(pose, dtype=np.float64)
    p = np.asarray(points, np.float64).reshape(-1, 3)
    out = np.empty((len(p), 3), np.float32)
    for i in range(3):
        col = p[:, 0] * pose[i, 0]
        col += p[:, 1] * pose[i, 1]
        col += p[:, 2] * pose[i, 2]
        col += pose[i, 3]
        out[:, i] = col
    return out


@dataclass
class FrameResult:
    """Everything one frame produced (the training datamodule harvests ``batch``).

    Attributes:
        scan: the input scan (sensor frame).
        pose: ``(4, 4)`` float64 pose used for the frame.
        odometry_ok: False when odometry reported a failure (the scan was kept out
            of the reference cloud and propagation was skipped).
        odometry_message: the failure reason.
        odometry_health: the odometry stage's per-frame figures (:attr:`OdometryResult.health`).
        points_world: ``(N, 3)`` float32 scan in the world frame.
        propagation, clusters, batch, scores, fused: each stage's output.
        seconds: wall time per stage.
    """

    scan: Scan
    pose: np.ndarray
    odometry_ok: bool
    odometry_message: str
    points_world: np.ndarray
    propagation: Propagation
    clusters: Clusters
    batch: PointSetBatch
    scores: SegmentationScores
    fused: FusedLabels
    seconds: Dict[str, float] = field(default_factory=dict)
    odometry_health: Dict[str, object] = field(default_factory=dict)


class Pipeline:
    """Runs one mode over scans, frame by frame; stages keep their own state.

    Args:
        mode: ``labelprop``, ``single_scan`` or ``pseudo_dense``.
        stages: stage kind -> instance; only the kinds the mode uses are required.
        context: label set, seed, device, given to each stage.
        overlap: in ``labelprop`` mode, run the clusterer and then the densifier in a thread while
            this one prepares the accumulator's insert (:meth:`Accumulator.prepare_insert`), when the
            accumulator has such a step and all three stages are ``thread_safe``; and in every mode,
            the fuser's score-free part (:meth:`Fuser.prepare_fuse`, when the fuser has one and both
            it and the segmenter are ``thread_safe``) in a thread while the segmenter runs. This is
            the only place stages run in threads beside each other; torch keeps one thread meanwhile.
            Results are the same either way. The frame's ``seconds`` then give the accumulator the
            preparation, the clusterer and the densifier what is left to wait of each, and the
            fuser what is left to wait of its part after the segmenter (the stages still add up to
            the frame's time).
    """

    def __init__(self, mode: str, stages: Dict[str, object], context: RunContext, overlap: bool = True) -> None:
        if mode not in MODES:
            raise ConfigError(f"pipeline.mode={mode!r}: choose one of {', '.join(MODES)}")
        missing = [k for k in STAGES_USED[mode] if stages.get(k) is None]
        if missing:
            raise ConfigError(f"pipeline={mode} needs the stage(s) {', '.join(missing)}; choose them in the config")
        self.mode = mode
        # the stages' context: the caller's, with this pipeline's per-frame cache
        self.context = dataclasses.replace(context, frame_cache=FrameCache())
        context = self.context
        self.overlap = bool(overlap)
        self.odometry: Optional[Odometry] = stages.get("odometry")  # type: ignore[assignment]
        self.accumulator: Optional[Accumulator] = stages.get("accumulator")  # type: ignore[assignment]
        self.propagator: Optional[Propagator] = stages.get("propagator")  # type: ignore[assignment]
        self.clusterer: Optional[Clusterer] = stages.get("clusterer")  # type: ignore[assignment]
        self.densifier: Optional[Densifier] = stages.get("densifier")  # type: ignore[assignment]
        self.segmenter: Segmenter = stages["segmenter"]  # type: ignore[assignment]
        self.fuser: Fuser = stages["fuser"]  # type: ignore[assignment]
        for kind in STAGES_USED[mode]:
            stages[kind].bind(context)  # type: ignore[union-attr]
        cell = self.propagator.index_cell() if mode == "labelprop" else None
        if cell:
            self.accumulator.index_hint(cell)

    @property
    def used_stages(self):
        return [getattr(self, k) for k in STAGES_USED[self.mode]]

    def reset(self) -> None:
        """Start a new sequence: every stage forgets its state."""
        for stage in self.used_stages:
            stage.reset()

    # ---------------------------------------------------------------------------------
    def process(self, scan: Scan) -> FrameResult:
        """Segment one scan and update the reference cloud."""
        self.context.frame_cache.clear()
        try:
            return self._process(scan)
        finally:
            self.context.frame_cache.clear()  # nothing of this frame outlives it

    def _process(self, scan: Scan) -> FrameResult:
        seconds: Dict[str, float] = {}
        tick = time.perf_counter

        def timed(name: str, fn, *args, **kwargs):
            t0 = tick()
            out = fn(*args, **kwargs)
            seconds[name] = seconds.get(name, 0.0) + tick() - t0
            return out

        n = len(scan)
        ok, message = True, ""
        health: Dict[str, object] = {}
        pose = np.eye(4)
        if self.mode != "single_scan":
            odo = timed("odometry", self.odometry.estimate, scan)
            pose, ok, message = odo.pose, odo.ok, odo.message
            health = dict(getattr(odo, "health", {}) or {})
            if not ok:
                log.warning("frame %s/%06d: odometry failure (%s); scan kept out of the reference", scan.sequence, scan.frame, message)
        points_world = transform(scan.points, pose) if self.mode != "single_scan" else scan.points
        clusters = Clusters.none()
        propagation = Propagation.unlabelled(n)
        prepared = None

        if self.mode == "single_scan":
            batch = PointSetBatch.from_scan(scan)
        elif self.mode == "pseudo_dense":
            reference = timed("accumulator", self.accumulator.reference)
            batch = self._pseudo_dense_batch(scan, points_world, pose, reference)
        else:
            reference = timed("accumulator", self.accumulator.reference)
            if ok and len(reference) and n:
                propagation = timed("propagator", self.propagator.propagate, reference, points_world)
            clusters, batch, prepared = self._cluster_and_densify(points_world, propagation.residual, scan, pose,
                                                                  ok, reference, seconds)

        if not self.segmenter.uses_ground_truth and batch.labels is not None:
            batch.labels = None  # a network never sees ground truth at inference
        scores, fusion_plan = self._segment(n, propagation, batch, seconds)
        fused = timed("fuser", self.fuser.fuse, n, propagation, batch, scores, **_prepared(fusion_plan))

        if self.accumulator is not None and ok:
            if self.segmenter.uses_ground_truth and scan.labels is not None:
                ins_labels = scan.labels.astype(np.int64)
                ins_conf = (ins_labels >= 0).astype(np.float32)
            else:
                ins_labels, ins_conf = fused.labels, fused.confidences
            args = (points_world, ins_labels, ins_conf, scan.frame, pose, scan.intensity)
            timed("accumulator", self.accumulator.insert, *args, **_prepared(prepared))

        return FrameResult(
            scan=scan, pose=pose, odometry_ok=ok, odometry_message=message, points_world=points_world,
            propagation=propagation, clusters=clusters, batch=batch, scores=scores, fused=fused, seconds=seconds,
            odometry_health=health,
        )

    def _segment(self, n: int, propagation: Propagation, batch: PointSetBatch, seconds: Dict[str, float]):
        """``(scores, fusion_plan)``: the segmenter's scores of ``batch`` and, with ``overlap``, the
        fuser's score-free part (:meth:`Fuser.prepare_fuse`, None when it has none), computed in a thread
        while the segmenter runs (both only read the batch). The fuser is charged what is left to
        wait of it after the segmenter."""
        tick = time.perf_counter
        if not len(batch):
            return SegmentationScores(np.zeros((0, self.context.label_set.num_classes), np.float32)), None
        job = None
        if self.overlap and _overrides(self.fuser, Fuser, "prepare_fuse") and _thread_safe(self.fuser, self.segmenter):
            job = InThread(lambda: self.fuser.prepare_fuse(n, propagation, batch), name="labelprop-fuser")
        t0 = tick()
        try:
            scores = self.segmenter.segment(batch)
        finally:
            t1 = tick()
            plan = job.result() if job is not None else None
        seconds["segmenter"] = seconds.get("segmenter", 0.0) + t1 - t0
        seconds["fuser"] = seconds.get("fuser", 0.0) + tick() - t1
        return scores, plan

    def _cluster_and_densify(self, points_world: np.ndarray, residual: np.ndarray, scan: Scan, pose: np.ndarray,
                             ok: bool, reference: ReferenceCloud, seconds: Dict[str, float]):
        """``(clusters, batch, plan)``: the clusterer's and the densifier's outputs, and the
        accumulator's :meth:`Accumulator.prepare_insert` for this scan (None when there is nothing to
        prepare). With ``overlap``, a thread runs the clusterer and then the densifier while this one
        prepares the insert: all three only read the frame's arrays and the reference (the
        preparation writes arrays the reference does not view), and all are mostly array passes that
        leave the GIL (docs/performance.md). Torch keeps one thread meanwhile, as its parallel
        regions would wait for a core the other thread holds. The seconds give the accumulator its
        preparation, then the clusterer and the densifier what is left to wait of each."""
        tick = time.perf_counter
        acc = self.accumulator

        def chain(marks: list):
            clusters = self.clusterer.cluster(points_world, residual)
            marks.append(tick())
            batch = self.densifier.densify(points_world, scan, clusters, reference)
            marks.append(tick())
            return clusters, batch

        if not (self.overlap and ok and len(scan) and _overrides(acc, Accumulator, "prepare_insert")
                and _thread_safe(acc, self.clusterer, self.densifier)):
            marks = [tick()]
            clusters, batch = chain(marks)
            seconds["clusterer"] = seconds.get("clusterer", 0.0) + marks[1] - marks[0]
            seconds["densifier"] = seconds.get("densifier", 0.0) + marks[2] - marks[1]
            return clusters, batch, None
        with one_torch_thread():
            marks = [tick()]
            job = InThread(lambda: chain(marks), name="labelprop-clusterer")
            try:
                prepared = acc.prepare_insert(points_world, scan.frame, pose, scan.intensity)
            finally:
                t1 = tick()
                clusters, batch = job.result()
            t2 = tick()
        t0, t_c, _ = marks
        seconds["accumulator"] = seconds.get("accumulator", 0.0) + t1 - t0
        seconds["clusterer"] = seconds.get("clusterer", 0.0) + max(0.0, min(t_c, t2) - t1)
        seconds["densifier"] = seconds.get("densifier", 0.0) + t2 - max(t1, t_c)
        return clusters, batch, prepared

    def _pseudo_dense_batch(
        self, scan: Scan, points_world: np.ndarray, pose: np.ndarray, reference: ReferenceCloud
    ) -> PointSetBatch:
        """Reference + current scan as one set, in the current sensor frame."""
        n, m = len(scan), len(reference)
        ref_local = transform(reference.points, np.linalg.inv(pose)) if m else np.zeros((0, 3), np.float32)
        intensity = None
        if scan.intensity is not None and (reference.intensity is not None or m == 0):
            ref_int = reference.intensity if m else np.zeros(0, np.float32)
            intensity = np.concatenate([scan.intensity, ref_int]).astype(np.float32)
        labels = None
        if scan.labels is not None:
            labels = np.concatenate([scan.labels, reference.labels]).astype(np.int64)
        return PointSetBatch(
            points=np.concatenate([scan.points, ref_local]).astype(np.float32),
            lengths=np.array([n + m]),
            intensity=intensity,
            labels=labels,
            scan_index=np.concatenate([np.arange(n), np.full(m, -1)]).astype(np.int64),
            reference_index=np.concatenate([np.full(n, -1), np.arange(m)]).astype(np.int64),
            is_current=np.concatenate([np.ones(n, bool), np.zeros(m, bool)]),
        )
