"""Recordings read on demand: what ``fuse`` and ``calibrate`` need from inputs of any length.

A :class:`StreamSource` is one camera whose timestamps and body slots are known (small
arrays) while its positions and states are read only when asked for, a range of frames at a
time. A :class:`RecordingSource` holds the sources of every input. Files that can be indexed
(the Azure Kinect CSV, uncompressed native recordings) are scanned once, every value checked
as a full read would, and then read back a range of frames at a time; other files, and small
ones, are read whole and served from memory. Either way a consumer sees the same frames, so
fusing an hour of two cameras takes the memory of a few minutes of them.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from os import PathLike
from typing import Any

import numpy as np

from ..errors import InputError
from ..model.recording import MAX_RANGE_M, CameraStream, Recording, limit_range
from ..model.skeletons import SkeletonDefinition

__all__ = ["STREAM_BYTES", "RecordingSource", "StreamSource", "open_recording"]

#: Files at least this large are indexed and read a range of frames at a time (where their
#: format allows); smaller ones are read whole.
STREAM_BYTES = 8 * 2**20

#: ``read(start, stop)`` -> positions ``(n, B, J, 3)`` metres and states ``(n, B, J)`` uint8
#: of frames ``start`` to ``stop`` (exclusive), in the source's body slots.
FrameReader = Callable[[int, int], tuple[np.ndarray, np.ndarray]]


@dataclass(eq=False)
class StreamSource:
    """One camera of a recording, its frames read on demand.

    Attributes
    ----------
    name, skeleton, source_format, timestamps_nominal, metadata:
        As in :class:`~skelfuse.model.recording.CameraStream`.
    timestamps:
        ``(T,)`` float64 seconds on the camera's clock, strictly increasing.
    body_ids:
        ``(T, B)`` int64 body ids per slot, -1 for an empty slot.
    read:
        The frame reader (see :data:`FrameReader`).
    """

    name: str
    skeleton: SkeletonDefinition
    timestamps: np.ndarray
    body_ids: np.ndarray
    read: FrameReader
    source_format: str = "unknown"
    timestamps_nominal: bool = False
    metadata: dict[str, Any] = field(default_factory=dict)
    has_positions: bool = True

    @classmethod
    def from_stream(cls, stream: CameraStream) -> StreamSource:
        """A source serving an in-memory stream (slices, no copies)."""
        return cls(stream.name, stream.skeleton, stream.timestamps, stream.body_ids,
                   lambda start, stop: (stream.positions[start:stop], stream.states[start:stop]),
                   stream.source_format, stream.timestamps_nominal, stream.metadata,
                   stream.has_positions)

    @property
    def n_frames(self) -> int:
        return int(self.timestamps.shape[0])

    @property
    def n_joints(self) -> int:
        return self.skeleton.n_joints

    def duration(self) -> float:
        """Seconds from the first frame to the last."""
        return float(self.timestamps[-1] - self.timestamps[0]) if self.n_frames else 0.0

    def frames(self, start: int, stop: int) -> CameraStream:
        """Frames ``start`` to ``stop`` (exclusive) as an in-memory stream."""
        start, stop = max(0, start), min(self.n_frames, stop)
        stop = max(start, stop)
        positions, states = self.read(start, stop)
        return CameraStream(self.name, self.skeleton, self.timestamps[start:stop], positions,
                            states, self.body_ids[start:stop], source_format=self.source_format,
                            timestamps_nominal=self.timestamps_nominal,
                            metadata=dict(self.metadata))

    def between(self, start: float, stop: float) -> CameraStream:
        """The frames whose timestamps lie in ``[start, stop]`` seconds (camera clock)."""
        lo = int(np.searchsorted(self.timestamps, start, side="left"))
        hi = int(np.searchsorted(self.timestamps, stop, side="right"))
        return self.frames(lo, hi)

    def load(self) -> CameraStream:
        """Every frame, in memory."""
        return self.frames(0, self.n_frames)


@dataclass(eq=False)
class RecordingSource:
    """Every camera of the inputs, read on demand, with what the inputs carry besides."""

    cameras: dict[str, StreamSource]
    calibration: Any = None
    truth: Any = None
    metadata: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_recording(cls, recording: Recording) -> RecordingSource:
        """A source serving an in-memory recording."""
        return cls({n: StreamSource.from_stream(s) for n, s in recording.cameras.items()},
                   recording.calibration, recording.truth, recording.metadata)

    @property
    def camera_names(self) -> list[str]:
        return list(self.cameras)

    def streams(self) -> list[StreamSource]:
        return list(self.cameras.values())

    def duration(self) -> float:
        """Seconds the longest camera covers."""
        return max((s.duration() for s in self.streams()), default=0.0)

    def load(self) -> Recording:
        """The whole recording in memory."""
        return Recording({n: s.load() for n, s in self.cameras.items()}, self.calibration,
                         self.truth, dict(self.metadata))

    def window(self, start: float, stop: float) -> Recording:
        """Each camera's frames from ``start`` to ``stop`` of its own time span (fractions
        0..1 of it: cameras recorded together cover the same moments)."""
        cameras = {}
        for name, stream in self.cameras.items():
            t0, span = float(stream.timestamps[0]), stream.duration()
            cameras[name] = stream.between(t0 + start * span, t0 + stop * span)
        return Recording(cameras, self.calibration, None, dict(self.metadata))


def open_recording(
    inputs: Sequence[str | PathLike[str]], *, max_range: float = MAX_RANGE_M,
    out_of_range: str = "error", stream_bytes: int = STREAM_BYTES,
) -> RecordingSource:
    """Open command-line inputs (``PATH`` or ``NAME=PATH``) as a :class:`RecordingSource`.

    Files of ``stream_bytes`` or more in a format that can be indexed are scanned (every
    value checked) and read later a range of frames at a time; the others are read whole
    (:func:`~skelfuse.io.read_file`). Names, order and errors are those of
    :func:`~skelfuse.io.read_recording`.
    """
    from . import detect_format, distinct_inputs, get_format, read_file

    if not inputs:
        raise InputError("no input files given")
    cameras: dict[str, StreamSource] = {}
    calibration = truth = None
    sources = []
    for name, path in distinct_inputs(inputs):
        fmt = detect_format(path)
        index = get_format(fmt).index
        if index is not None and os.path.getsize(path) >= stream_bytes:
            parts = index(path, name, max_range=max_range, out_of_range=out_of_range)
            part_calibration = part_truth = None
            if isinstance(parts, RecordingSource):
                part_calibration, part_truth = parts.calibration, parts.truth
                parts = parts.streams()
        else:
            recording = read_file(path, name, max_range=max_range, out_of_range=out_of_range)
            parts = [StreamSource.from_stream(s) for s in recording.streams()]
            part_calibration, part_truth = recording.calibration, recording.truth
        sources.append(path)
        for part in parts:
            if part.name in cameras:
                raise InputError(f"two cameras are both called {part.name!r}; name them as "
                                 "NAME=PATH", path)
            cameras[part.name] = part
        if part_calibration is not None:
            if calibration is not None:
                raise InputError("more than one input carries a calibration", path)
            calibration = part_calibration
        if part_truth is not None:
            if truth is not None:
                raise InputError("more than one input carries a truth", path)
            truth = part_truth
    return RecordingSource(cameras, calibration, truth, {"sources": sources})


def checked_reader(read: FrameReader, name: str, skeleton: SkeletonDefinition,
                   timestamps: np.ndarray, body_ids: np.ndarray, max_range: float,
                   policy: str, path: str) -> FrameReader:
    """``read`` with every range it returns held to :func:`limit_range` (dropping joints
    beyond it; an ``"error"`` policy was applied when the file was indexed)."""

    def limited(start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        positions, states = read(start, stop)
        if policy != "drop":
            return positions, states
        stream = CameraStream(name, skeleton, timestamps[start:stop], positions, states,
                              body_ids[start:stop])
        with _quiet():
            stream = limit_range(stream, max_range, "drop", path)
        return stream.positions, stream.states

    return limited


class _quiet:
    """Silence :func:`limit_range`'s warning for ranges read again (the index pass logged
    the file's count once)."""

    def __enter__(self):
        import logging

        self._logger = logging.getLogger("skelfuse.model.recording")
        self._level = self._logger.level
        self._logger.setLevel(logging.ERROR)

    def __exit__(self, *exc):
        self._logger.setLevel(self._level)
        return False

