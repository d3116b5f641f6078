"""The fused-skeleton CSV as a sink (INTERFACES.md's ``frame,time,body,joint,x,y,z``, world
frame, metres, then ``spread``, each joint's uncertainty): what ``skelfuse fuse`` writes, and
``skelfuse live --csv`` next."""

from __future__ import annotations

from os import PathLike, fspath

from ..io.fused_csv import FusedCsvWriter
from ..model.frames import FusedChunk, FusedFrame
from ..model.skeletons import SkeletonDefinition
from .base import BaseSink, chunk_of

__all__ = ["CsvSink"]


class CsvSink(BaseSink):
    """Fused people to the output CSV layout, through
    :class:`~skelfuse.io.fused_csv.FusedCsvWriter` (the same bytes, at its speed).

    ``path`` is a file (written beside it and renamed into place on a clean close, so an
    error or Ctrl-C leaves no file and an existing one untouched), ``-`` (standard output)
    or a FIFO or device, which are streamed to (what was sent before an error stays sent).
    ``frame`` counts the ticks written, from 0; a tick without any estimated joint has no
    rows but still counts.

    Attributes
    ----------
    ticks, frames_written, rows, people:
        :class:`~skelfuse.io.fused_csv.FusedCsvWriter`'s counts (0 before :meth:`open`).
    """

    def __init__(self, path: str | PathLike[str]) -> None:
        self.path = fspath(path)
        self._writer: FusedCsvWriter | None = None
        self._open = False

    def open(self, skeleton: SkeletonDefinition, *, rate: float | None = None) -> None:
        if self._writer is not None:
            raise RuntimeError(f"CsvSink({self.path!r}) was opened before: a sink opens once")
        writer = FusedCsvWriter(self.path, skeleton.joint_names)
        writer.open()
        self._writer, self._open = writer, True

    def write_chunk(self, chunk: FusedChunk) -> None:
        self._opened().write(chunk)

    def write(self, frame: FusedFrame) -> None:
        self._opened().write(chunk_of(frame))

    def close(self, error: BaseException | None = None) -> None:
        if self._open:
            self._open = False
            self._writer.close(error)

    def _opened(self) -> FusedCsvWriter:
        if not self._open:
            raise RuntimeError(f"CsvSink({self.path!r}) is not open: call open(skeleton) "
                               "first (a closed sink stays closed)")
        return self._writer

    @property
    def ticks(self) -> int:
        return 0 if self._writer is None else self._writer.ticks

    @property
    def frames_written(self) -> int:
        return 0 if self._writer is None else self._writer.frames_written

    @property
    def rows(self) -> int:
        return 0 if self._writer is None else self._writer.rows

    @property
    def people(self) -> int:
        return 0 if self._writer is None else self._writer.people
