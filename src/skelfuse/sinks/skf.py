"""Fused people as a skelfuse recording (``.skf``): no cameras, the fused poses and the
calibration they are in. ``skelfuse export``, ``info`` and ``view --fused`` read it as they
read a fused CSV, but it keeps full float64 precision and loads in a fraction of a second."""

from __future__ import annotations

from os import PathLike, fspath

from ..model.frames import FusedChunk
from ..model.skeletons import SkeletonDefinition
from .base import BaseSink
from .memory import MemorySink

__all__ = ["SkfSink"]


class SkfSink(BaseSink):
    """Gathers the run (as :class:`~skelfuse.sinks.MemorySink` does) and writes it on a
    clean close, atomically: a native recording with no cameras whose poses
    (``truth`` in the format, ``metadata["poses"] == "fused"``) are the fused people,
    ``(T, P, J, 3)`` metres, world frame, NaN where a person or joint has no estimate.
    ``calibration`` (optional) is stored with it. An error leaves no file."""

    def __init__(self, path: str | PathLike[str], calibration=None,
                 metadata: dict | None = None) -> None:
        self.path = fspath(path)
        self.calibration = calibration
        self.metadata = dict(metadata or {})
        self._memory = MemorySink()
        self._open = False

    def open(self, skeleton: SkeletonDefinition, *, rate: float | None = None) -> None:
        self._memory.open(skeleton, rate=rate)
        self._open = True

    def write_chunk(self, chunk: FusedChunk) -> None:
        self._memory.write_chunk(chunk)

    def close(self, error: BaseException | None = None) -> None:
        from ..io.native import write_native
        from ..model.recording import Recording

        was_open, self._open = self._open, False
        self._memory.close(error)
        if error is None and was_open:
            recording = Recording({}, self.calibration, self._memory.sequence(),
                                  {**self.metadata, "poses": "fused"})
            write_native(recording, self.path)
