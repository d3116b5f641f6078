"""A skelfuse CSV read a range of frames at a time: the index of a long per-camera CSV.

:func:`index` scans the file once a block at a time, with the parser and the checks of
:func:`~skelfuse.io.csv.read_csv` (each camera's complete frames of a block are built into a
stream and checked, as a whole read checks them, then let go), and keeps per camera and frame
only its number, time, body ids, line and the byte span of its rows. A range of frames is
then read back from those bytes.

Each camera's rows must come in order of frame (rows of other cameras may come between, and
the rows of one frame may be spread out); a file whose frames of a camera go back and forth,
which ``read_csv`` also reads, is read whole instead.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..model.recording import MAX_RANGE_M, assign_slots, beyond_range, limit_range
from .csv import Rows, build_stream, parse_header, parse_rows, read_csv, skeleton_of, split_lines
from .source import StreamSource, checked_reader

__all__ = ["index"]

logger = logging.getLogger(__name__)

#: Bytes read at a time in the scan.
_BLOCK_BYTES = 4 * 2**20


class _Unordered(Exception):
    """A camera's frames go back in the file: it cannot be read in ranges."""


@dataclass
class _Camera:
    """What the scan keeps of one camera."""

    numbers: list[int] = field(default_factory=list)  # frame numbers, increasing
    times: list[float] = field(default_factory=list)
    starts: list[int] = field(default_factory=list)  # byte offset of each frame's first row
    ends: list[int] = field(default_factory=list)  # byte offset after its last row
    lines: list[int] = field(default_factory=list)  # line of its first row
    ids: list[list[int]] = field(default_factory=list)  # body ids, in order of appearance
    names: dict[str, int] = field(default_factory=dict)  # joint name -> first line
    held: Rows | None = None  # the rows of its last frame, which may go on
    held_offsets: np.ndarray | None = None  # (R, 2) their byte spans
    dropped: int = 0


def index(path: str, name: str | None = None, *, max_range: float = MAX_RANGE_M,
          out_of_range: str = "error") -> list[StreamSource]:
    """Scan a skelfuse CSV, every value checked, and return one source per camera that
    reads ranges of frames from the file (see the module docstring)."""
    try:
        return _index(path, name, max_range, out_of_range)
    except _Unordered:
        from .source import StreamSource as Source

        return [Source.from_stream(limit_range(s, max_range, out_of_range, path))
                for s in read_csv(path, name)]


def _index(path: str, name: str | None, max_range: float, policy: str) -> list[StreamSource]:
    cameras: dict[str, _Camera] = {}
    header = None
    for lines, starts, first_line in _blocks(path):
        if header is None:
            if not lines or not lines[0].strip():
                raise InputError("empty file", path)
            header = parse_header(lines[0], path)
            lines, starts, first_line = lines[1:], starts[1:], first_line + 1
        rows = parse_rows(lines, first_line, header, path)
        if rows is None:
            continue
        line_index = rows.lines - first_line
        spans = np.stack([np.asarray(starts)[line_index],
                          np.asarray(starts)[line_index + 1]], axis=-1)
        for camera in rows.camera_names(path):
            select = np.ones(rows.frames.size, bool) if rows.cameras is None else (
                rows.cameras == camera)
            _take(cameras.setdefault(camera, _Camera()), camera, rows.of(select=select),
                  spans[select], path, max_range, policy, final=False)
    if header is None:
        raise InputError("empty file", path)
    for camera, state in cameras.items():
        if state.held is not None:
            _take(state, camera, None, None, path, max_range, policy, final=True)
    if not cameras:
        raise InputError("no rows after the header: the recording is empty", path)
    if name is not None and len(cameras) != 1:
        raise InputError(f"NAME=PATH names one camera, but the file holds {len(cameras)}", path)
    return [_source(camera if name is None else name, camera, state, path, header, max_range,
                    policy) for camera, state in cameras.items()]


def _blocks(path: str):
    """``(lines, starts, first_line)`` of the file a block at a time: its lines (split as
    :func:`~skelfuse.io.csv.split_lines` splits), the byte offset of each and of the end,
    and the number of the first line. A UTF-8 byte-order mark is skipped."""
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed at the end of the generator
    except OSError as error:
        raise InputError(f"cannot read: {error.strerror}", path) from None
    with f:
        pending, offset, line = b"", 0, 1
        first = True
        while True:
            data = f.read(_BLOCK_BYTES)
            final = not data
            buffer = pending + data
            if first:
                first = False
                if buffer.startswith(b"\xef\xbb\xbf"):
                    buffer, offset = buffer[3:], 3
            pieces = buffer.splitlines(keepends=True)
            if not final:
                if len(pieces) < 2:
                    pending = buffer
                    continue
                pending = pieces.pop()  # it may go on in the next read (a lone \r too)
            else:
                pending = b""
            starts = [offset]
            for piece in pieces:
                starts.append(starts[-1] + len(piece))
            try:
                text = b"".join(pieces).decode("utf-8")
            except UnicodeDecodeError:
                raise InputError("not a UTF-8 text file", path) from None
            lines = split_lines(text)
            if len(lines) == len(pieces) + 1 and lines[-1] == "":
                lines.pop()  # the text ended with a line end
            if len(lines) != len(pieces):
                raise _Unordered  # a line end the bytes do not show: let the whole read judge
            if lines:
                yield lines, starts, line
            offset, line = starts[-1], line + len(lines)
            if final:
                return


def _take(state: _Camera, camera: str, rows: Rows | None, spans, path: str, max_range: float,
          policy: str, final: bool) -> None:
    """One block's rows of a camera: the frames now complete are checked and kept; the last
    frame is held back unless ``final``, since its rows may go on in the next block."""
    if state.held is not None:
        rows = state.held if rows is None else _concat(state.held, rows)
        spans = state.held_offsets if spans is None else np.concatenate([state.held_offsets,
                                                                        spans])
        state.held = state.held_offsets = None
    if rows is None or rows.frames.size == 0:
        return
    frames = rows.frames
    if (np.diff(frames) < 0).any() or (state.numbers and frames[0] <= state.numbers[-1]):
        raise _Unordered
    keep = np.ones(frames.size, bool) if final else frames < frames[-1]
    if not final:
        state.held = rows.of(select=~keep)
        state.held_offsets = spans[~keep]
    if not keep.any():
        return
    done, spans = rows.of(select=keep), spans[keep]
    stream = build_stream(camera, done, path)
    numbers, first = np.unique(done.frames, return_index=True)
    if state.times and stream.timestamps[0] <= state.times[-1]:
        k = int(first[0])
        kind = "duplicate" if stream.timestamps[0] == state.times[-1] else "non-monotonic"
        raise InputError(
            f"{kind} time {float(stream.timestamps[0])!r} s at frame {numbers[0]} of camera "
            f"{camera!r} (frame {state.numbers[-1]} is at {state.times[-1]!r} s)", path,
            line=int(done.lines[k]))
    beyond = beyond_range(stream.positions, stream.states, max_range)
    if beyond.any():
        if policy == "error":
            try:
                limit_range(stream, max_range, "error", path)
            except InputError as error:  # its frame is this block's
                raise InputError(error.message, path,
                                 frame=error.frame + len(state.numbers)) from None
        state.dropped += int(beyond.sum())
    row_frame = np.searchsorted(numbers, done.frames)
    order = np.lexsort((np.arange(done.frames.size), row_frame))
    appearance: list[dict[int, None]] = [{} for _ in range(numbers.size)]
    for k in order:
        appearance[row_frame[k]].setdefault(int(done.bodies[k]))
    ends = np.zeros(numbers.size, np.int64)
    np.maximum.at(ends, row_frame, spans[:, 1])
    state.numbers.extend(numbers.tolist())
    state.times.extend(stream.timestamps.tolist())
    state.starts.extend(spans[first, 0].tolist())
    state.ends.extend(ends.tolist())
    state.lines.extend(done.lines[first].tolist())
    state.ids.extend(list(ids) for ids in appearance)
    names, name_first = np.unique(done.joints, return_index=True)
    for joint, k in zip(names.tolist(), name_first.tolist(), strict=True):
        state.names.setdefault(joint, int(done.lines[k]))


def _concat(a: Rows, b: Rows) -> Rows:
    return Rows(*(None if x is None else np.concatenate([x, y]) for x, y in
                  zip((a.frames, a.times, a.bodies, a.joints, a.xyz, a.states, a.cameras,
                       a.lines, a.spreads),
                      (b.frames, b.times, b.bodies, b.joints, b.xyz, b.states, b.cameras,
                       b.lines, b.spreads), strict=True)))


def _source(name: str, file_camera: str, state: _Camera, path: str, header,
            max_range: float, policy: str) -> StreamSource:
    """Camera ``file_camera`` of the file, called ``name``: its frames read back from their
    byte spans."""
    names = sorted(state.names)
    skeleton = skeleton_of(np.array(names), [state.names[n] for n in names], path)
    try:
        body_ids, _ = assign_slots(state.ids)
    except InputError as error:
        raise InputError(f"camera {name!r}: {error.message}", path,
                         line=state.lines[error.frame]) from None
    if state.dropped and policy == "drop":
        logger.warning("%s: camera %s: left out %d joint report(s) beyond %g m of the camera",
                       path, name, state.dropped, max_range)
    numbers = np.array(state.numbers, np.int64)
    starts, ends = np.array(state.starts, np.int64), np.array(state.ends, np.int64)
    lines = np.array(state.lines, np.int64)
    timestamps = np.array(state.times, np.float64)

    def read(start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        count, slots, joints = stop - start, body_ids.shape[1], skeleton.n_joints
        positions = np.full((count, slots, joints, 3), np.nan)
        states = np.zeros((count, slots, joints), np.uint8)
        if count <= 0:
            return positions, states
        first, last = int(starts[start]), int(ends[start:stop].max())
        with open(path, "rb") as f:
            f.seek(first)
            text = f.read(last - first).decode("utf-8")
        rows = parse_rows(split_lines(text), int(lines[start]), header, path)
        keep = (rows.frames >= numbers[start]) & (rows.frames <= numbers[stop - 1])
        if header.camera is not None:
            keep &= rows.cameras == file_camera
        part = build_stream(name, rows.of(select=keep), path, skeleton)
        # the range's own slots -> the file's (where each body sits over the whole file)
        ids = part.body_ids  # (count, local slots)
        match = (ids[:, :, None] == body_ids[start:stop, None, :]) & (ids[:, :, None] >= 0)
        frame, local = np.nonzero(match.any(axis=-1))
        target = np.argmax(match[frame, local], axis=-1)
        positions[frame, target] = part.positions[frame, local]
        states[frame, target] = part.states[frame, local]
        return positions, states

    reader = checked_reader(read, name, skeleton, timestamps, body_ids, max_range, policy, path)
    return StreamSource(name, skeleton, timestamps, body_ids, reader, "csv", False,
                        {"path": path})
