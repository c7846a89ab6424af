"""The pipeline's per-frame cache (:class:`FrameCache`): what one stage computes for a frame and a
later stage of the same frame reuses. A module of its own, below the stages and the geometry that
both use it, so that neither imports the other for it."""

from __future__ import annotations

from typing import Any, Dict


class FrameCache:
    """Results one stage computed for the current frame that a later stage of the same frame reuses.

    Owned by the pipeline: it gives its stages one (``RunContext.frame_cache``) and empties it at the
    start and the end of every frame, so no entry outlives its frame and no stage keeps state in
    another stage's objects. The writer names an entry; a reader checks that the entry was made for
    its own inputs (the built-in scan lookup, :meth:`labelprop.geometry.KeyTable.lookup`, keeps its
    table, the table's version and a copy of the points). Values are read-only once put. A stage run
    outside a pipeline sees None and computes everything itself.
    """

    def __init__(self) -> None:
        self._entries: Dict[str, Any] = {}

    def get(self, key: str) -> Any:
        """The entry ``key`` of this frame, or None."""
        return self._entries.get(key)

    def put(self, key: str, value: Any) -> Any:
        """Keep ``value`` as the entry ``key`` for the rest of the frame; returns it."""
        self._entries[key] = value
        return value

    def clear(self) -> None:
        self._entries = {}

    def __getstate__(self) -> Dict[str, Any]:
        return {"_entries": {}}  # a pickled stage (a data-loader copy) carries no frame's arrays
