"""Fused people gathered in memory, as one :class:`~skelfuse.model.recording.PoseSequence`:
what ``Fuser.run`` returns, as a sink (tests, notebooks, evaluation)."""

from __future__ import annotations

from ..model.frames import FusedChunk, PoseCollector
from ..model.recording import PoseSequence
from ..model.skeletons import SkeletonDefinition
from .base import BaseSink

__all__ = ["MemorySink"]


class MemorySink(BaseSink):
    """Gathers every tick written into one :class:`~skelfuse.model.recording.PoseSequence`
    (:meth:`sequence`): positions ``(T, P, J, 3)`` metres, world frame, one column per
    person in order of first appearance, NaN where a person or joint has no estimate.

    A close with an error drops what was gathered, as a file sink leaves no partial file.
    """

    def __init__(self) -> None:
        self._collector: PoseCollector | None = None
        self._open = self._failed = False

    def open(self, skeleton: SkeletonDefinition, *, rate: float | None = None) -> None:
        if self._collector is not None or self._failed:
            raise RuntimeError("this MemorySink was opened before: a sink opens once")
        self._collector, self._open = PoseCollector(skeleton), True

    def write_chunk(self, chunk: FusedChunk) -> None:
        if not self._open:
            raise RuntimeError("MemorySink is not open: call open(skeleton) first (a closed "
                               "sink stays closed)")
        self._collector.add(chunk)

    def close(self, error: BaseException | None = None) -> None:
        if self._open:
            self._open = False
            if error is not None:
                self._collector, self._failed = None, True

    def sequence(self) -> PoseSequence:
        """Everything written so far (the whole run, once closed)."""
        if self._collector is None:
            raise RuntimeError("MemorySink holds nothing: " + (
                "the writing failed, and what it gathered was dropped" if self._failed
                else "call open(skeleton) first"))
        return self._collector.sequence()
