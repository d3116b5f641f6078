"""The sink protocol: where fused people go, a tick or a chunk of ticks at a time.

:class:`Sink` is the role; :class:`BaseSink` gives an implementation the context manager
and whichever of ``write`` and ``write_chunk`` it does not write itself. :func:`chunk_of` and
:func:`frames_of` turn one form into the other (a chunk is the same data as its frames), and
:class:`Tally` counts what a run handed its sinks.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Protocol, runtime_checkable

import numpy as np

from ..model.frames import FusedChunk, FusedFrame
from ..model.skeletons import SkeletonDefinition

__all__ = ["BaseSink", "Sink", "Tally", "chunk_of", "frames_of"]


@runtime_checkable
class Sink(Protocol):
    """Where fused frames go: a file, memory and, next, the live hub's streams.

    The life of a sink: :meth:`open` once, with what it must know before the first frame;
    then, in tick order, :meth:`write` for one tick (live) or :meth:`write_chunk` for
    several (offline), mixed freely; then :meth:`close`. Used as a context manager it is
    closed at the end of the block, with the exception if one ended it. Writing the frames
    of a chunk one by one and writing the chunk give the same output (byte for byte, for a
    file). Positions are metres in the world frame (right-handed, y up).

    A sink may keep the arrays it is given (:class:`~skelfuse.sinks.MemorySink` does): the
    fuser hands over fresh ones and never changes them afterwards.

    **A slow sink** (a network peer, a disk on a busy machine) must not slow the tick that
    calls it. Wrap it, without any change to this protocol, in a
    :class:`~skelfuse.sinks.MailboxSink`, whose ``write`` puts the frame into a one-slot
    mailbox (the newest frame replaces one not yet taken) and returns at once, and whose own
    thread takes frames from the mailbox and calls the wrapped sink's ``write``; its
    ``open`` opens the wrapped sink and starts the thread, its ``close`` stops the thread
    (waiting a bounded time) and closes the wrapped sink with the same error. A failure of
    the wrapped sink's ``write`` is raised from the next ``write`` or ``close``. The caller
    only ever sees a :class:`Sink`.
    """

    def open(self, skeleton: SkeletonDefinition, *, rate: float | None = None) -> None:
        """Prepare for frames of ``skeleton``'s joints (its names and order), at ``rate``
        ticks per second where known (None: irregular or unknown)."""

    def write(self, frame: FusedFrame) -> None:
        """One tick: ``frame.positions`` ``(N, J, 3)`` metres, world frame, of the N people
        present (``frame.person_ids`` ``(N,)``, stable), NaN joints not estimated."""

    def write_chunk(self, chunk: FusedChunk) -> None:
        """Consecutive ticks: ``chunk.positions`` ``(K, S, J, 3)`` metres, world frame, in
        person slots (``chunk.ids`` ``(K, S)``, -1 for an empty slot)."""

    def close(self, error: BaseException | None = None) -> None:
        """Finish. ``error`` is what ended the writing, if anything did: a file sink then
        leaves no partial output (an existing file stays as it was). A second close does
        nothing."""

    def __enter__(self) -> Sink: ...

    def __exit__(self, kind, error, trace) -> bool | None: ...


class BaseSink:
    """What most sinks share: ``with`` support, and ``write`` and ``write_chunk`` in terms
    of each other, so a subclass writes whichever suits it (a file sink ``write_chunk``, a
    live stream ``write``) and gets the other. A subclass must override at least one.
    """

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if cls.write is BaseSink.write and cls.write_chunk is BaseSink.write_chunk:
            raise TypeError(f"{cls.__name__} must define write or write_chunk (or both)")

    def open(self, skeleton: SkeletonDefinition, *, rate: float | None = None) -> None:
        raise NotImplementedError

    def write(self, frame: FusedFrame) -> None:
        self.write_chunk(chunk_of(frame))

    def write_chunk(self, chunk: FusedChunk) -> None:
        for frame in frames_of(chunk):
            self.write(frame)

    def close(self, error: BaseException | None = None) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, kind, error, trace) -> bool:
        self.close(error)
        return False


def chunk_of(frame: FusedFrame) -> FusedChunk:
    """``frame`` as a chunk of one tick, its N people in slots 0 to N-1."""
    spreads = None if frame.spreads is None else np.asarray(frame.spreads)[np.newaxis]
    return FusedChunk(np.array([frame.time], np.float64),
                      np.asarray(frame.positions, np.float64)[np.newaxis],
                      np.asarray(frame.person_ids, np.int64)[np.newaxis], spreads)


def frames_of(chunk: FusedChunk) -> Iterator[FusedFrame]:
    """Each tick of ``chunk`` as a frame: the slots that hold a person, in slot order."""
    for k in range(len(chunk)):
        present = chunk.ids[k] >= 0
        spreads = None if chunk.spreads is None else chunk.spreads[k, present]
        yield FusedFrame(float(chunk.times[k]), chunk.positions[k, present],
                         chunk.ids[k, present], spreads)


class Tally:
    """What a run handed its sinks, counted as it goes.

    Attributes
    ----------
    ticks:
        Ticks (frames) seen.
    frames:
        Ticks with at least one estimated joint (the frames a fused CSV holds).
    people:
        Distinct person ids with at least one estimated joint.
    """

    def __init__(self) -> None:
        self.ticks = self.frames = 0
        self._people: set[int] = set()

    @property
    def people(self) -> int:
        return len(self._people)

    def add_chunk(self, chunk: FusedChunk) -> None:
        occupied = chunk.ids >= 0
        estimated = np.zeros(occupied.shape, bool)
        # only the occupied slots: most of the tick loop's slots are empty most of the time
        estimated[occupied] = np.isfinite(chunk.positions[occupied]).all(axis=-1).any(axis=-1)
        self.ticks += len(chunk)
        self.frames += int(estimated.any(axis=1).sum())
        self._people.update(chunk.ids[estimated].tolist())

    def add(self, frame: FusedFrame) -> None:
        self.add_chunk(chunk_of(frame))
