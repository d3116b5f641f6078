"""Fused skeletons to the skelfuse CSV layout (``frame,time,body,joint,x,y,z,spread``, world
frame, metres; INTERFACES.md's seven columns, then each joint's uncertainty), streamed a
chunk at a time."""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike, fspath

import numpy as np

from .atomic import atomic_open
from .csv import REQUIRED

__all__ = ["FUSED_COLUMNS", "POSITION_FORMAT", "TIME_FORMAT", "FusedCsvWriter", "as_written",
           "write_fused_csv"]

#: How a time (s) and a coordinate (m) are written: to the microsecond and the micrometre.
TIME_FORMAT = "%.6f"
POSITION_FORMAT = "%.6f"
#: The header: INTERFACES.md's columns, then ``spread``, the joint's uncertainty (the RMS
#: per-axis standard deviation of its position, metres; empty where the source has none).
FUSED_COLUMNS = (*REQUIRED, "spread")
_STAMP = "%d," + TIME_FORMAT + ","
_ROW = "%s%s" + ",".join([POSITION_FORMAT] * 3) + ",%s\n"


def as_written(values: np.ndarray, text_format: str = POSITION_FORMAT) -> np.ndarray:
    """``values`` as a fused CSV writes them and a reader gets them back: what another
    output must send to be byte for byte what a replay of the CSV sends (NaN stays NaN)."""
    flat = np.asarray(values, np.float64).ravel().tolist()
    text = ((text_format + ",") * len(flat)) % tuple(flat)
    return np.array(text[:-1].split(","), dtype=np.float64).reshape(np.shape(values))


def write_fused_csv(
    path: str | PathLike[str],
    timestamps: np.ndarray,
    positions_world: np.ndarray,
    person_ids: np.ndarray,
    joint_names: Sequence[str],
) -> int:
    """Write fused skeletons in the output CSV layout (atomically); returns the frames
    written (frames with at least one joint).

    Parameters
    ----------
    timestamps:
        ``(T,)`` seconds on the world clock.
    positions_world:
        ``(T, P, J, 3)`` metres in the world frame; NaN joints are left out.
    person_ids:
        ``(P,)`` stable person ids.
    joint_names:
        ``J`` names.
    """
    from ..model.frames import FusedChunk

    positions_world = np.asarray(positions_world, dtype=np.float64)
    ids = np.broadcast_to(np.asarray(person_ids, np.int64), positions_world.shape[:2])
    with FusedCsvWriter(path, joint_names) as writer:
        writer.write(FusedChunk(np.asarray(timestamps, np.float64), positions_world, ids))
    return writer.frames_written


class FusedCsvWriter:
    """Writes fused estimates to the output CSV layout as they come, a chunk at a time.

    Use as a context manager, or call :meth:`open` and :meth:`close`: the file appears,
    whole, on a close without an error (:func:`~skelfuse.io.atomic.atomic_open`); a close
    with one leaves no file and an existing one untouched. Standard output (``-``) and FIFOs
    are streamed to. ``write`` takes :class:`~skelfuse.model.frames.FusedChunk` objects in
    tick order; frames are numbered from 0 and, within a frame, people follow their order of
    first appearance. Joints positioned to the micrometre, times to the microsecond.
    :class:`~skelfuse.sinks.CsvSink` is this writer as a sink.

    Attributes
    ----------
    ticks:
        Frames received.
    frames_written:
        Frames that had at least one joint to write.
    rows:
        Joint rows written.
    people:
        Distinct person ids written.
    """

    def __init__(self, path: str | PathLike[str], joint_names: Sequence[str]) -> None:
        from ..model.frames import PersonOrder

        self.path = fspath(path)
        self.joint_names = [f"{name}," for name in joint_names]
        self.order = PersonOrder()
        self.ticks = self.frames_written = self.rows = 0
        self._written: set[int] = set()
        self._context = None
        self._file = None

    @property
    def people(self) -> int:
        return len(self._written)

    def open(self) -> None:
        """Start the output (its header line)."""
        context = atomic_open(self.path, "w", encoding="utf-8", newline="\n")
        self._file = context.__enter__()
        self._context = context
        try:
            self._file.write(",".join(FUSED_COLUMNS) + "\n")
        except BaseException as error:
            self.close(error)
            raise

    def close(self, error: BaseException | None = None) -> None:
        """Finish the output: put the file in place, or, when ``error`` (what ended the
        writing) is given, remove what was written. A second close does nothing."""
        context, self._context, self._file = self._context, None, None
        if context is None:
            return
        if error is None:
            context.__exit__(None, None, None)
        else:
            context.__exit__(type(error), error, error.__traceback__)

    def __enter__(self) -> FusedCsvWriter:
        self.open()
        return self

    def __exit__(self, kind, error, trace) -> bool:
        self.close(error)
        return False

    def write(self, chunk) -> None:
        """Append the frames of ``chunk`` (positions ``(K, S, J, 3)`` metres, world frame;
        person ids ``(K, S)``, -1 for an empty slot; spreads ``(K, S, J)`` metres or None)."""
        self.order.update(chunk.ids)
        rank = self.order.rank
        finite = np.isfinite(chunk.positions).all(axis=-1)
        spreads = chunk.spreads
        names = self.joint_names
        lines = []
        for k in range(len(chunk)):
            slots = [s for s in np.flatnonzero(chunk.ids[k] >= 0).tolist()
                     if finite[k, s].any()]
            if not slots:
                continue
            slots.sort(key=lambda s: rank[int(chunk.ids[k, s])])
            frame = self.ticks + k
            # %-formatting: twice as fast as f-strings with format specs, the same digits
            stamp = _STAMP % (frame, chunk.times[k])
            for s in slots:
                person = int(chunk.ids[k, s])
                self._written.add(person)
                base = f"{stamp}{person},"
                xyz = chunk.positions[k, s].tolist()
                spread = None if spreads is None else spreads[k, s].tolist()
                for j in np.flatnonzero(finite[k, s]).tolist():
                    lines.append(_ROW % (base, names[j], *xyz[j], _spread_text(spread, j)))
            self.frames_written += 1
        self.rows += len(lines)
        self.ticks += len(chunk)
        self._file.write("".join(lines))


def _spread_text(spread: list | None, j: int) -> str:
    """Joint ``j``'s spread as the CSV writes it (metres, to the micrometre); an empty field
    where it is NaN or the source gives none."""
    if spread is None or spread[j] != spread[j]:
        return ""
    return POSITION_FORMAT % spread[j]

