"""One run written to several sinks at once (a file and memory, say)."""

from __future__ import annotations

from ..model.frames import FusedChunk, FusedFrame
from ..model.skeletons import SkeletonDefinition
from .base import BaseSink, Sink

__all__ = ["TeeSink"]


class TeeSink(BaseSink):
    """Hands every tick to each of ``sinks`` in turn: opened, written and closed together.
    An error in one closes them all with that error (no partial file in any)."""

    def __init__(self, *sinks: Sink) -> None:
        self.sinks = sinks

    @property
    def path(self):
        """The first sink's file, if it writes one (for messages that name the output)."""
        return getattr(self.sinks[0], "path", None) if self.sinks else None

    def open(self, skeleton: SkeletonDefinition, *, rate: float | None = None) -> None:
        for sink in self.sinks:
            sink.open(skeleton, rate=rate)

    def write(self, frame: FusedFrame) -> None:
        for sink in self.sinks:
            sink.write(frame)

    def write_chunk(self, chunk: FusedChunk) -> None:
        for sink in self.sinks:
            sink.write_chunk(chunk)

    def close(self, error: BaseException | None = None) -> None:
        failure = None
        for sink in self.sinks:
            try:
                sink.close(error if failure is None else failure)
            except Exception as problem:  # close the others, then raise the first failure
                failure = failure or problem
        if failure is not None:
            raise failure
