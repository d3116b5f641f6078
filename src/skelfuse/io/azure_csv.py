"""Azure Kinect skeletons as ``;``-separated CSV, as common recorders write them.

Positions file (``positions_3d.csv``)::

    timestamp;body_idx;PELVIS (c);PELVIS (x);PELVIS (y);PELVIS (z);SPINE_NAVEL (c);...
    333511;1;2;-109.165062;164.500168;2101.104248;2;...

One row per body and frame: ``timestamp`` in microseconds, ``body_idx`` the Body Tracking
SDK's body id, then per joint its K4ABT confidence level ``(c)`` (0 none, 1 low, 2 medium,
3 high; optional) and position ``(x)``, ``(y)``, ``(z)`` in millimetres in the Azure Kinect
depth camera frame (x right, y down, z forward). Rows sharing a timestamp are the bodies of
one frame. Columns may come in any order; every one of the 32 joints must be there.

Orientations file (``orientations_3d.csv``): the same layout with ``(w)``, ``(x)``, ``(y)``,
``(z)`` quaternion columns per joint and no confidence. It reads as a stream without
positions (all NaN, states 0) whose ``orientations`` hold the quaternions as the source gave
them, in the Azure Kinect convention, and ``metadata["content"] == "orientations"``.

Positions are converted to metres in the Kinect v2 camera convention with
:func:`~skelfuse.io.azure_json.azure_to_camera`; confidence maps to tracking state with
:data:`~skelfuse.io.azure_json.CONFIDENCE_TO_STATE`. Parsing is vectorised: every numeric
field of the file goes through one NumPy conversion, and only when that fails is the bad
field searched for, to name its line and column.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from itertools import chain, pairwise
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.recording import (
    MAX_RANGE_M,
    STATE_TRACKED,
    CameraStream,
    assign_slots,
    beyond_range,
    range_error,
)
from ..model.skeletons import AZURE_KINECT
from ._text import first_unparsable, int64, int64_column
from .azure_json import CONFIDENCE_TO_STATE, azure_to_camera
from .source import StreamSource, checked_reader

__all__ = ["index", "read", "sniff"]

logger = logging.getLogger(__name__)

FORMAT = "azure-csv"

_N_JOINTS = AZURE_KINECT.n_joints
_COLUMN = re.compile(r"(.+?)\s*\(\s*([A-Za-z])\s*\)")
_BODY_COLUMNS = ("body_idx", "body_id", "body")


@dataclass(frozen=True)
class _Header:
    """What the header line says about the columns."""

    names: list[str]  # column names as written, one per field
    content: str  # "positions" or "orientations"
    columns: dict[str, np.ndarray]  # component letter -> (32,) column index per joint
    trailing_separator: bool  # the header (and so every row) ends with ";"


def sniff(head: bytes, path: str) -> bool:
    """True when the first line starts with ``timestamp;`` (any case). Never raises."""
    first = head.removeprefix(b"\xef\xbb\xbf").split(b"\n", 1)[0]
    return first.lstrip().lower().startswith(b"timestamp;")


def read(path: str, name: str | None = None) -> list[CameraStream]:
    """Read an Azure Kinect positions or orientations CSV file as one camera.

    Returns
    -------
    A list of one :class:`~skelfuse.model.recording.CameraStream` on the Azure Kinect skeleton:
    ``timestamps`` ``(T,)`` seconds (µs / 1e6), ``body_ids`` ``(T, B)`` the ``body_idx``
    values, and either ``positions`` ``(T, B, 32, 3)`` metres in the Kinect v2 camera frame
    (x left, y up, z forward) with ``states`` ``(T, B, 32)`` from the confidence levels
    (2 for every joint when the file has no ``(c)`` columns), or, for an orientations file,
    ``orientations`` ``(T, B, 32, 4)`` ``(w, x, y, z)`` in the Azure Kinect convention with
    NaN positions and states 0.

    Raises :class:`InputError` naming the file, the 1-based line and, for a bad field, its
    column. The file is parsed a block of frames at a time (:func:`index` reads the same
    blocks), so no more than a block's text is ever held as Python strings.
    """
    header, data_offset = _read_header(path)
    blocks: list[_Arrays] = []
    frames = 0
    for block in _frame_blocks(path, header, data_offset):
        arrays = _block_arrays(block, header, path,
                               blocks[-1].timestamps[-1] if blocks else None)
        arrays.first_frame = frames
        frames += arrays.timestamps.size
        blocks.append(arrays)
    if not blocks:
        raise InputError("no data rows after the header: the recording is empty", path, line=2)
    ids_per_frame = [ids for block in blocks for ids in block.ids_per_frame]
    try:
        body_ids, slots = assign_slots(ids_per_frame)
    except InputError as error:
        line = int(np.concatenate([b.frame_lines for b in blocks])[error.frame])
        raise InputError(error.message, path, line=line) from None
    frame_of_row = np.concatenate([b.frame_of_row + b.first_frame for b in blocks])
    slot_of_row = np.fromiter(chain.from_iterable(slots), dtype=np.intp,
                              count=frame_of_row.size)
    n_frames, n_slots = body_ids.shape
    positions = np.full((n_frames, n_slots, _N_JOINTS, 3), np.nan)
    states = np.zeros((n_frames, n_slots, _N_JOINTS), dtype=np.uint8)
    orientations = None
    metadata = _metadata(path, header)
    if header.content == "orientations":
        orientations = np.full((n_frames, n_slots, _N_JOINTS, 4), np.nan)
        orientations[frame_of_row, slot_of_row] = np.concatenate([b.rows for b in blocks])
    else:
        positions[frame_of_row, slot_of_row] = np.concatenate([b.rows for b in blocks])
        states[frame_of_row, slot_of_row] = np.concatenate([b.states for b in blocks])
    stream = CameraStream(
        name=Path(path).stem if name is None else name,
        skeleton=AZURE_KINECT,
        timestamps=np.concatenate([b.timestamps for b in blocks]),
        positions=positions,
        states=states,
        body_ids=body_ids,
        orientations=orientations,
        source_format=FORMAT,
        metadata=metadata,
    )
    logger.debug("%s: %d frames, %d body slots", path, n_frames, n_slots)
    return [stream.validate(path)]


def index(path: str, name: str | None = None, *, max_range: float = MAX_RANGE_M,
          out_of_range: str = "error") -> list[StreamSource]:
    """Scan the file once, checking every value as :func:`read` does (and the range, see
    :func:`~skelfuse.model.recording.limit_range`), and return one
    :class:`~skelfuse.io.source.StreamSource` that reads ranges of frames from it later.

    Only each frame's timestamp, body ids, byte offset and line number are kept: an hour of
    one camera is a few megabytes.
    """
    header, data_offset = _read_header(path)
    times, offsets, lines, ids_per_frame = [], [], [], []
    dropped = 0
    end = data_offset
    for block in _frame_blocks(path, header, data_offset):
        arrays = _block_arrays(block, header, path, times[-1][-1] if times else None)
        if header.content == "positions":
            dropped += _check_block_range(arrays, max_range, out_of_range, path,
                                          sum(len(t) for t in times))
        times.append(arrays.timestamps)
        offsets.append(block.offsets[arrays.frame_rows])
        lines.append(arrays.frame_lines)
        ids_per_frame.extend(arrays.ids_per_frame)
        end = int(block.offsets[-1])
    if not times:
        raise InputError("no data rows after the header: the recording is empty", path, line=2)
    frame_lines = np.concatenate(lines)
    try:
        body_ids, _ = assign_slots(ids_per_frame)
    except InputError as error:
        raise InputError(error.message, path, line=int(frame_lines[error.frame])) from None
    if dropped:
        logger.warning("%s: left out %d joint report(s) beyond %g m of the camera", path,
                       dropped, max_range)
    frame_offsets = np.append(np.concatenate(offsets), end)
    timestamps = np.concatenate(times)

    def read_frames(start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        n_slots = body_ids.shape[1]
        positions = np.full((stop - start, n_slots, _N_JOINTS, 3), np.nan)
        states = np.zeros((stop - start, n_slots, _N_JOINTS), dtype=np.uint8)
        if stop <= start or header.content != "positions":
            return positions, states
        block = _read_range(path, int(frame_offsets[start]), int(frame_offsets[stop]),
                            int(frame_lines[start]))
        arrays = _block_arrays(block, header, path)
        frame = arrays.frame_of_row
        ids = arrays.body
        slot = np.argmax(body_ids[start:stop][frame] == ids[:, None], axis=1)
        positions[frame, slot] = arrays.rows
        states[frame, slot] = arrays.states
        return positions, states

    stream_name = Path(path).stem if name is None else name
    reader = checked_reader(read_frames, stream_name, AZURE_KINECT, timestamps, body_ids,
                            max_range, out_of_range, path)
    return [StreamSource(stream_name, AZURE_KINECT, timestamps, body_ids, reader, FORMAT,
                         False, _metadata(path, header), header.content == "positions")]


def _metadata(path: str, header: _Header) -> dict:
    metadata: dict = {"path": path, "content": header.content}
    if header.content == "orientations":
        metadata["orientation_convention"] = "azure-kinect (w, x, y, z) as in the source"
    elif "c" in header.columns:
        metadata["confidence"] = "(c) columns"
    else:
        metadata["confidence"] = "none (present = tracked)"
    return metadata


# --------------------------------------------------------------------------------------
# Blocks of whole frames

#: Bytes read at a time; a block holds the whole frames among them.
_BLOCK_BYTES = 4 * 2**20


@dataclass
class _Block:
    """Data rows of whole frames: their text, the line number of the first, and the byte
    offset of each row in the file plus the offset after the last, ``(R + 1,)``."""

    rows: list[str]
    first_line: int
    offsets: np.ndarray


@dataclass
class _Arrays:
    """One block parsed: per row and per frame."""

    timestamps: np.ndarray  # (F,) seconds, one per frame
    frame_of_row: np.ndarray  # (R,) frame index within the block
    frame_rows: np.ndarray  # (F,) the first row of each frame
    frame_lines: np.ndarray  # (F,) 1-based line of each frame's first row
    ids_per_frame: list[list[int]]
    body: np.ndarray  # (R,) body_idx of each row
    rows: np.ndarray  # (R, 32, 3) metres, Kinect v2 camera frame, or (R, 32, 4) quaternions
    states: np.ndarray | None  # (R, 32) uint8, positions only
    first_frame: int = 0  # the block's first frame in the file (set by read)


def _read_header(path: str) -> tuple[_Header, int]:
    """The parsed header and the byte offset where the data rows start."""
    try:
        with open(path, "rb") as f:
            raw = f.readline(2**20)
    except IsADirectoryError:
        raise InputError("is a folder, not a recording", path) from None
    except OSError as error:
        raise InputError(f"cannot read: {error.strerror}", path) from None
    head = raw.removeprefix(b"\xef\xbb\xbf")
    first = head.splitlines()[0] if head.strip() else b""
    if not first.strip():
        raise InputError("empty file", path)
    try:
        text = first.decode("utf-8")
    except UnicodeDecodeError as error:
        raise InputError(f"not UTF-8 text: byte 0x{first[error.start]:02x} at offset "
                         f"{error.start + len(raw) - len(head)}", path, line=1) from None
    header = _parse_header(text, path)
    # the header line's own terminator: \r\n, \n or a lone \r
    offset = len(raw) - len(head) + len(first)
    rest = head[len(first):len(first) + 2]
    offset += 2 if rest.startswith(b"\r\n") else (1 if rest[:1] in (b"\n", b"\r") else 0)
    return header, offset


def _split_lines(data: bytes, offset: int) -> tuple[list[bytes], list[int]]:
    """Lines of ``data`` without their ends, and each line's byte offset (plus the end)."""
    pieces = data.splitlines(keepends=True)
    starts = [offset]
    for piece in pieces:
        starts.append(starts[-1] + len(piece))
    return [p.rstrip(b"\r\n") for p in pieces], starts


def _decoded(lines: list[bytes], first_line: int, path: str) -> list[str]:
    try:
        return [line.decode("utf-8") for line in lines]
    except UnicodeDecodeError:
        for k, line in enumerate(lines):
            try:
                line.decode("utf-8")
            except UnicodeDecodeError as error:
                raise InputError(f"not UTF-8 text: byte 0x{line[error.start]:02x} at column "
                                 f"{error.start + 1}", path, line=first_line + k) from None
        raise


def _frame_blocks(path: str, header: _Header, data_offset: int):
    """Blocks (:class:`_Block`) of the data rows, each ending at a frame's end; trailing
    blank lines are dropped, blank lines among the rows kept (the parser refuses them)."""
    with open(path, "rb") as f:
        f.seek(data_offset)
        pending, pending_offset, line = b"", data_offset, 2
        while True:
            data = f.read(_BLOCK_BYTES)
            final = not data
            buffer = pending + data
            lines, starts = _split_lines(buffer, pending_offset)
            if not final:
                # the last line may go on in the next read; so may the rows of its frame
                keep = _last_frame_start(lines[:-1]) if len(lines) > 1 else 0
                if keep == 0:
                    pending = buffer
                    continue
                pending = buffer[starts[keep] - starts[0]:]
                pending_offset = starts[keep]
                lines, starts = lines[:keep], starts[:keep + 1]
            else:
                while lines and not lines[-1].strip():
                    lines.pop()
                    starts.pop()
            if lines:
                yield _Block(_decoded(lines, line, path), line, np.array(starts, np.int64))
                line += len(lines)
            if final:
                return


def _last_frame_start(lines: list[bytes]) -> int:
    """Index of the first of the trailing lines that share the last line's timestamp
    (compared as numbers; a line whose timestamp does not parse ends the search)."""
    def stamp(line: bytes):
        try:
            return float(line.split(b";", 1)[0])
        except ValueError:
            return None

    last = stamp(lines[-1])
    k = len(lines) - 1
    if last is None:
        return len(lines)
    while k > 0 and stamp(lines[k - 1]) == last:
        k -= 1
    return k


def _read_range(path: str, start: int, stop: int, first_line: int) -> _Block:
    with open(path, "rb") as f:
        f.seek(start)
        data = f.read(stop - start)
    lines, starts = _split_lines(data, start)
    while lines and not lines[-1].strip():
        lines.pop()
        starts.pop()
    return _Block(_decoded(lines, first_line, path), first_line, np.array(starts, np.int64))


def _block_arrays(block: _Block, header: _Header, path: str,
                  previous: float | None = None) -> _Arrays:
    """Parse and check one block. ``previous`` is the last timestamp (s) before it."""
    rows, first_line = block.rows, block.first_line
    values = _parse_rows(rows, header, path, first_line)
    timestamps_us = values[:, 0]
    body_texts = [row.split(";", 2)[1].strip() for row in rows]
    try:
        body = int64_column(body_texts)
        bad = np.flatnonzero(body < 0)
    except (ValueError, OverflowError):
        bad = np.array([first_unparsable(body_texts, int64)])
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{header.names[1]} is {body_texts[i]!r}, expected a whole number, 0 or more",
            path,
            line=first_line + i,
        )
    if previous is not None and timestamps_us[0] / 1e6 <= previous:
        raise InputError(
            f"non-monotonic timestamp: {timestamps_us[0]:.0f} µs after "
            f"{previous * 1e6:.0f} µs", path, line=first_line)
    frame_of_row, new_frame = _frames(timestamps_us, body, path, first_line)
    starts = np.flatnonzero(new_frame)
    ids = body.tolist()
    bounds = [*starts.tolist(), len(ids)]
    ids_per_frame = [ids[a:b] for a, b in pairwise(bounds)]
    if header.content == "orientations":
        columns = np.stack([header.columns[c] for c in "wxyz"], axis=-1)
        values_rows, states = values[:, columns], None
    else:
        columns = np.stack([header.columns[c] for c in "xyz"], axis=-1)
        values_rows = azure_to_camera(values[:, columns])
        if "c" in header.columns:
            states = _states(values, rows, header, path, first_line)
        else:
            states = np.full((len(rows), _N_JOINTS), STATE_TRACKED, dtype=np.uint8)
    return _Arrays(timestamps_us[new_frame] / 1e6, frame_of_row, starts,
                   first_line + starts, ids_per_frame, body, values_rows, states)


def _check_block_range(arrays: _Arrays, max_range: float, policy: str, path: str,
                       first_frame: int) -> int:
    """Joints of one block beyond ``max_range``: an error naming the file's frame, or (for
    ``drop``) their count."""
    beyond = beyond_range(arrays.rows, arrays.states, max_range)
    if not beyond.any():
        return 0
    if policy == "error":
        row, joint = (int(v) for v in np.argwhere(beyond)[0])
        raise range_error(AZURE_KINECT.joint_names[joint], f"body {arrays.body[row]}",
                          float(np.abs(arrays.rows[row, joint]).max()), max_range, path,
                          first_frame + int(arrays.frame_of_row[row]))
    return int(beyond.sum())


def _parse_header(line: str, path: str) -> _Header:
    names = [field.strip() for field in line.split(";")]
    trailing = len(names) > 2 and names[-1] == ""
    if trailing:
        names.pop()
    if names[0].lower() != "timestamp":
        raise InputError(f"first column is {names[0]!r}, expected 'timestamp'", path, line=1)
    if len(names) < 2 or names[1].lower() not in _BODY_COLUMNS:
        second = names[1] if len(names) > 1 else "missing"
        raise InputError(f"second column is {second!r}, expected 'body_idx'", path, line=1)

    found: dict[str, dict[int, int]] = {}
    for column, field in enumerate(names[2:], start=2):
        match = _COLUMN.fullmatch(field)
        if match is None:
            raise InputError(
                f"column {column + 1} is {field!r}, expected 'JOINT (c)', 'JOINT (x)', … "
                "or 'JOINT (w)'",
                path,
                line=1,
            )
        try:
            joint = AZURE_KINECT.index(match.group(1))
        except InputError as error:
            raise error.located(path, line=1) from None
        component = match.group(2).lower()
        if component not in "cwxyz":
            raise InputError(
                f"column {field!r}: unknown component ({match.group(2)}), expected c, x, y, z or w",
                path,
                line=1,
            )
        if joint in found.setdefault(component, {}):
            raise InputError(f"column {field!r} appears twice", path, line=1)
        found[component][joint] = column

    content = "orientations" if "w" in found else "positions"
    required = "wxyz" if content == "orientations" else "xyz"
    allowed = required if content == "orientations" else "cxyz"
    for component in found:
        if component not in allowed:
            raise InputError(
                f"a file of joint {content} has ({component}) columns: cannot mix "
                "positions and orientations",
                path,
                line=1,
            )
    for component in (*required, *(["c"] if "c" in found else [])):
        have = found.get(component, {})
        missing = [n for j, n in enumerate(AZURE_KINECT.joint_names) if j not in have]
        if missing:
            raise InputError(
                f"no '{missing[0]} ({component})' column: the header must hold every one of "
                f"the {_N_JOINTS} Azure Kinect joints ({len(missing)} missing)",
                path,
                line=1,
            )
    columns = {c: np.array([found[c][j] for j in range(_N_JOINTS)], dtype=np.intp) for c in found}
    return _Header(names, content, columns, trailing)


def _parse_rows(rows: list[str], header: _Header, path: str, first_line: int = 2) -> np.ndarray:
    """``(R, F)`` float64 of every field, checked for count, number and finiteness."""
    n_fields = len(header.names) + header.trailing_separator
    counts = [row.count(";") + 1 for row in rows]
    if any(count != n_fields for count in counts):
        i = next(i for i, count in enumerate(counts) if count != n_fields)
        if not rows[i].strip():
            raise InputError("empty line among the data rows", path, line=first_line + i)
        hint = " (truncated file?)" if i == len(rows) - 1 and counts[i] < n_fields else ""
        raise InputError(
            f"expected {n_fields} ';'-separated fields as in the header, got {counts[i]}{hint}",
            path,
            line=first_line + i,
        )
    if header.trailing_separator:
        if any(row.rstrip()[-1:] != ";" for row in rows):
            i = next(i for i, row in enumerate(rows) if row.rstrip()[-1:] != ";")
            raise InputError("the last field should be empty, as in the header", path,
                             line=first_line + i)
        rows = [row.rstrip()[:-1] for row in rows]
    tokens = ";".join(rows).split(";")
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        raise _locate_bad_field(rows, header, path, first_line) from None
    values = values.reshape(len(rows), len(header.names))
    finite = np.isfinite(values)
    if not finite.all():
        i, column = (int(v) for v in np.argwhere(~finite)[0])
        token = rows[i].split(";")[column].strip()
        raise InputError(
            f"column {header.names[column]!r}: {token!r} is not a finite number",
            path,
            line=first_line + i,
        )
    return values


def _locate_bad_field(rows: list[str], header: _Header, path: str,
                      first_line: int) -> InputError:
    """The error for the first field that is not a number (the bulk conversion failed)."""
    for i, row in enumerate(rows):
        for column, token in enumerate(row.split(";")):
            try:
                float(token)
            except ValueError:
                what = "an empty field" if not token.strip() else f"{token.strip()!r}"
                return InputError(
                    f"column {header.names[column]!r}: {what} is not a number",
                    path,
                    line=first_line + i,
                )
    return InputError("a field is not a number", path)


def _frames(timestamps_us: np.ndarray, body: np.ndarray, path: str,
            first_line: int = 2) -> tuple[np.ndarray, ...]:
    """``frame_of_row`` ``(R,)`` and ``new_frame`` ``(R,)`` bool (row starts a frame).

    Rows of one frame are consecutive and share the timestamp; a timestamp going back, or a
    timestamp and body seen twice, is an error naming the line.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        step = np.diff(timestamps_us)
    back = np.flatnonzero(step < 0)
    if back.size:
        i = int(back[0]) + 1
        raise InputError(
            f"non-monotonic timestamp: {timestamps_us[i]:.0f} µs after "
            f"{timestamps_us[i - 1]:.0f} µs",
            path,
            line=first_line + i,
        )
    new_frame = np.concatenate([[True], step > 0])
    frame_of_row = np.cumsum(new_frame) - 1
    order = np.lexsort((np.arange(body.size), body, frame_of_row))
    same = (np.diff(frame_of_row[order]) == 0) & (np.diff(body[order]) == 0)
    if same.any():
        first = np.flatnonzero(same)
        # report the later of each pair, and of those the first in the file
        later = order[first + 1]
        k = int(np.argmin(later))
        i, earlier = int(later[k]), int(order[first[k]])
        raise InputError(
            f"duplicate timestamp {timestamps_us[i]:.0f} µs for body_idx {body[i]:.0f} "
            f"(already on line {first_line + earlier})",
            path,
            line=first_line + i,
        )
    return frame_of_row, new_frame


def _states(values: np.ndarray, rows: list[str], header: _Header, path: str,
            first_line: int = 2) -> np.ndarray:
    """``(R, 32)`` uint8 tracking states from the ``(c)`` confidence columns."""
    confidence = values[:, header.columns["c"]]
    valid = (confidence == np.floor(confidence)) & (confidence >= 0)
    valid &= confidence < len(CONFIDENCE_TO_STATE)
    if not valid.all():
        i, joint = (int(v) for v in np.argwhere(~valid)[0])
        column = int(header.columns["c"][joint])
        token = rows[i].split(";")[column].strip()
        raise InputError(
            f"column {header.names[column]!r}: confidence {token!r} is not 0 (none), 1 (low), "
            "2 (medium) or 3 (high)",
            path,
            line=first_line + i,
        )
    return CONFIDENCE_TO_STATE[confidence.astype(np.intp)]
