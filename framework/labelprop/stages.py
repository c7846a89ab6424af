"""The seven abstract pipeline stages of 3DLabelProp.

One abstract base per stage; implementations register with
:func:`labelprop.register` and are built from config by the registry. A stage
instance owns its state (no module-level state): the pipeline creates one of
each per sequence run and calls :meth:`Stage.reset` between sequences.

Per frame the pipeline calls, in order::

    odometry.estimate(scan)                      -> OdometryResult
    accumulator.reference()                      -> ReferenceCloud
    propagator.propagate(reference, xyz_world)   -> Propagation
    clusterer.cluster(xyz_world, residual)       -> Clusters        (these two in a thread,
    densifier.densify(xyz_world, scan, clusters, reference) -> PointSetBatch   beside:)
    accumulator.prepare_insert(xyz_world, ...)   -> PreparedInsert or None
    segmenter.segment(batch)                     -> SegmentationScores   (beside, in a thread:)
    fuser.prepare_fuse(len(scan), propagation, batch) -> PreparedFusion or None
    fuser.fuse(len(scan), propagation, batch, scores, [prepared=plan]) -> FusedLabels
    accumulator.insert(xyz_world, labels, confidences, frame, ..., [prepared=plan])

The two optional hooks (``prepare_insert``, ``prepare_fuse``) run in a thread beside other stages
only when the stage overrides the hook and every stage involved says ``thread_safe = True``; the
pipeline owns those threads, torch's thread count while they run, and the timing of the overlap
(:class:`labelprop.pipeline.Pipeline`). Results are the same either way.
"""

from __future__ import annotations

import abc
import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Optional

import numpy as np

from labelprop.frame_cache import FrameCache
from labelprop.types import (
    Clusters,
    FusedLabels,
    OdometryResult,
    PointSetBatch,
    Propagation,
    ReferenceCloud,
    Scan,
    SegmentationScores,
)

if TYPE_CHECKING:  # pragma: no cover
    from labelprop.labelsets import LabelSet

STAGE_KINDS = ("odometry", "accumulator", "propagator", "clusterer", "densifier", "segmenter", "fuser")
"""The pipeline stages, in execution order. ``dataset`` is registered the same way."""


@dataclass
class RunContext:
    """What every stage may need besides its own config, given by the pipeline.

    Attributes:
        label_set: the label set of the run (class names, dynamic classes).
        seed: base seed; stages derive their own generators from it.
        device: torch device string for stages that use one (``"cpu"``, ``"cuda"``).
        frame_cache: the pipeline's :class:`FrameCache` (None outside a pipeline).
    """

    label_set: "LabelSet"
    seed: int = 0
    device: str = "cpu"
    frame_cache: Optional[FrameCache] = None


@dataclass
class PreparedInsert:
    """Base of the plans :meth:`Accumulator.prepare_insert` returns (the built-in's:
    :class:`labelprop.builtin.accumulator.InsertPlan`)."""


@dataclass
class PreparedFusion:
    """Base of the plans :meth:`Fuser.prepare_fuse` returns (the built-in's:
    :class:`labelprop.builtin.fusion.FusionPlan`)."""


class Stage(abc.ABC):
    """Base of every stage: holds the run context, resets its state.

    Attributes:
        thread_safe: True when the stage may run in a thread beside another stage of the same frame:
            it only reads its inputs (and the reference cloud), keeps its state to itself, and
            leaves torch's thread count alone. The pipeline overlaps stages only when all of them
            say so. False by default (a plugin runs in the pipeline's thread unless it opts in);
            the built-in stages are True.
    """

    kind: ClassVar[str] = ""
    thread_safe: ClassVar[bool] = False
    context: Optional[RunContext] = None

    def bind(self, context: RunContext) -> None:
        """Receive the run context before the first frame."""
        self.context = context

    def reset(self) -> None:
        """Forget per-sequence state (called before each sequence)."""

    @property
    def frame_cache(self) -> Optional[FrameCache]:
        """The pipeline's :class:`FrameCache` for the current frame (None outside a pipeline)."""
        return None if self.context is None else self.context.frame_cache

    def warn_once(self, logger: logging.Logger, key: str, message: str, *args: object) -> None:
        """``logger.warning(message, *args)`` the first time this stage instance meets ``key`` (e.g.
        a fallback to a slow path), a debug line after that."""
        given = self.__dict__.setdefault("_warnings_given", set())
        (logger.debug if key in given else logger.warning)(message, *args)
        given.add(key)


class Odometry(Stage):
    """Scan -> pose of the scan in the world frame (``world <- lidar``)."""

    kind = "odometry"

    @abc.abstractmethod
    def estimate(self, scan: Scan) -> OdometryResult:
        ...


class Accumulator(Stage):
    """Keeps the reference cloud: the previous ``N_s`` scans in the world frame."""

    kind = "accumulator"

    @abc.abstractmethod
    def reference(self) -> ReferenceCloud:
        """The current reference cloud (previous scans only)."""

    @abc.abstractmethod
    def insert(
        self,
        points: np.ndarray,
        labels: np.ndarray,
        confidences: np.ndarray,
        frame: int,
        pose: np.ndarray,
        intensity: Optional[np.ndarray] = None,
        prepared: Optional[PreparedInsert] = None,
    ) -> None:
        """Add a labelled scan (``points`` world frame ``(N, 3)`` float32) taken at ``pose``.

        ``prepared``: this scan's :meth:`prepare_insert` plan (the pipeline passes the keyword only
        when the accumulator overrides that hook; an accumulator that does not may leave it out)."""

    def prepare_insert(
        self, points: np.ndarray, frame: int, pose: np.ndarray, intensity: Optional[np.ndarray] = None
    ) -> Optional[PreparedInsert]:
        """Optional: the part of the next :meth:`insert` that needs no labels, computed without
        changing the reference cloud (the frame's densifier still reads it). The pipeline calls it
        while the clusterer and the densifier run in another thread (when all three are
        ``thread_safe``, else one after the other) and hands the result to ``insert(...,
        prepared=plan)``. The default prepares nothing (None)."""
        return None

    def index_hint(self, cell: float) -> None:
        """Optional: the propagator reads the reference's spatial index in cells of ``cell`` metres
        (:meth:`Propagator.index_cell`); an accumulator that keeps an index may build that table up
        front and order its rows by it. The pipeline calls this once, when it is built. The
        default ignores it."""

    def memory_bytes(self) -> int:
        """Bytes held by the reference cloud (for the memory benchmark)."""
        ref = self.reference()
        return sum(a.nbytes for a in (ref.points, ref.labels, ref.confidences, ref.frames))


class Propagator(Stage):
    """Reference cloud + current points -> propagated labels and confidences."""

    kind = "propagator"

    @abc.abstractmethod
    def propagate(self, reference: ReferenceCloud, points: np.ndarray) -> Propagation:
        """``points``: ``(N, 3)`` float32 current scan in the world frame."""

    def index_cell(self) -> Optional[float]:
        """The cell size in metres of the key table this propagator reads from ``ReferenceCloud.index``
        every frame (given to :meth:`Accumulator.index_hint`), or None (the default) when it reads none."""
        return None


class Clusterer(Stage):
    """Residual points -> cluster ids."""

    kind = "clusterer"

    @abc.abstractmethod
    def cluster(self, points: np.ndarray, residual: np.ndarray) -> Clusters:
        """``points``: ``(N, 3)`` world frame; ``residual``: ``(R,)`` int64 indices to cluster."""


class Densifier(Stage):
    """Clusters + reference cloud -> densified point sets with back-indices."""

    kind = "densifier"

    @abc.abstractmethod
    def densify(
        self, points: np.ndarray, scan: Scan, clusters: Clusters, reference: ReferenceCloud
    ) -> PointSetBatch:
        """One point set per cluster: its current points plus reference context."""


class Segmenter(Stage):
    """Point sets -> per-point class scores. Backbones implement this.

    Attributes:
        uses_ground_truth: True for the oracle, which reads ``batch.labels``; the
            pipeline then inserts ground truth (confidence 1) into the reference.
    """

    kind = "segmenter"
    uses_ground_truth: ClassVar[bool] = False

    @abc.abstractmethod
    def segment(self, batch: PointSetBatch) -> SegmentationScores:
        ...


class Fuser(Stage):
    """Propagated labels + network scores -> final labels of the current scan."""

    kind = "fuser"

    @abc.abstractmethod
    def fuse(
        self, num_points: int, propagation: Propagation, batch: PointSetBatch, scores: SegmentationScores,
        prepared: Optional[PreparedFusion] = None,
    ) -> FusedLabels:
        """The fused labels of the ``num_points`` current points. ``prepared``: this frame's
        :meth:`prepare_fuse` plan (the pipeline passes the keyword only when the fuser overrides that
        hook; a fuser that does not may leave it out)."""

    def prepare_fuse(self, num_points: int, propagation: Propagation, batch: PointSetBatch) -> Optional[PreparedFusion]:
        """Optional: the part of the next :meth:`fuse` that needs no scores (which current points
        the sets cover, in which rows), computed while the segmenter runs in another thread (when
        both are ``thread_safe``; it must only read ``propagation`` and ``batch``) and handed to
        ``fuse(..., prepared=plan)``. The default prepares nothing (None)."""
        return None


BASES = {cls.kind: cls for cls in (Odometry, Accumulator, Propagator, Clusterer, Densifier, Segmenter, Fuser)}
