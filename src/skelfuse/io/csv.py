"""The skelfuse CSV layout, per-camera observations and fused skeletons.

Per-camera observations (what ``skelfuse convert IN -o OUT.csv`` writes)::

    frame,time,body,joint,x,y,z,camera,state
    0,0.0,72057594037931101,SpineBase,0.2181153,0.1725972,3.785547,S001C001P001R001A001,2

one row per camera, frame, body and joint; positions in metres in that camera's frame,
``body`` the camera's own body id, ``state`` 0/1/2. Fused output (``skelfuse fuse``) has the
first seven columns only, positions in the world frame. Both read here: a file without a
``camera`` column is one camera named after the file; without ``state`` every joint counts
as tracked. Columns after these are allowed and ignored.

Per-camera observations are written at full precision (Python's shortest round-trip form), so
writing and reading back gives identical arrays; fused skeletons are written to the
micrometre and microsecond. A joint whose position is NaN is left out. A frame in
which a camera saw nobody has no rows.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike, fspath
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.recording import STATE_TRACKED, CameraStream, assign_slots
from ..model.skeletons import SkeletonDefinition, skeleton_for_joint_names
from ._text import first_unparsable, int64, int64_column
from .atomic import atomic_open

__all__ = ["CAMERA_COLUMNS", "REQUIRED", "index", "read", "read_csv", "sniff",
           "write_camera_csv"]

REQUIRED = ("frame", "time", "body", "joint", "x", "y", "z")
CAMERA_COLUMNS = (*REQUIRED, "camera", "state")


def sniff(head: bytes, path: str) -> bool:
    """The header starts with ``frame,time,body,joint``."""
    first = head.split(b"\n", 1)[0].lstrip(b"\xef\xbb\xbf").strip().lower().replace(b" ", b"")
    return first.startswith(b"frame,time,body,joint")


def read(path: str, name: str | None) -> list[CameraStream]:
    """Format protocol entry point: one stream per camera in the file."""
    return read_csv(path, name)


def read_csv(path: str | PathLike[str], name: str | None = None) -> list[CameraStream]:
    """Read a skelfuse CSV file into one :class:`CameraStream` per camera.

    Returns
    -------
    list of CameraStream
        In order of first appearance; positions ``(T, B, J, 3)`` metres as written, ``T`` the
        frames that have rows, the skeleton the one whose joint names the file uses.
    """
    path = fspath(path)
    rows = _read_rows(path)
    names = rows.camera_names(path)
    if name is not None and len(names) != 1:
        raise InputError(f"NAME=PATH names one camera, but the file holds {len(names)}", path)
    return [build_stream(name if name is not None else camera, rows.of(camera), path)
            for camera in names]


def read_fused_csv(path: str | PathLike[str]) -> tuple[CameraStream, np.ndarray | None]:
    """A fused CSV (no ``camera`` column) as one stream whose body ids are the person ids,
    and its ``spread`` column on the stream's grid: ``(T, B, J)`` metres, NaN where the
    field is empty or there is no row; None when the file has no such column."""
    path = fspath(path)
    rows = _read_rows(path)
    if rows.cameras is not None:
        raise InputError("per-camera observations (it has a camera column), not fused "
                         "skeletons: fuse them first (skelfuse fuse)", path)
    return _build(rows.camera_names(path)[0], rows, path, None)


def _read_rows(path: str) -> Rows:
    try:
        text = Path(path).read_bytes().decode("utf-8-sig")
    except OSError as error:
        raise InputError(f"cannot read: {error.strerror}", path) from None
    except UnicodeDecodeError:
        raise InputError("not a UTF-8 text file", path) from None
    lines = split_lines(text)
    if not lines or not lines[0].strip():
        raise InputError("empty file", path)
    header = parse_header(lines[0], path)
    rows = parse_rows(lines[1:], 2, header, path)
    if rows is None:
        raise InputError("no rows after the header: the recording is empty", path)
    return rows


def split_lines(text: str) -> list[str]:
    """Lines of ``text`` split at ``\\n``, ``\\r\\n`` or ``\\r`` only (as a file's bytes
    split: other characters that ``str.splitlines`` breaks at stay inside their field)."""
    if "\r" not in text:
        return text.split("\n")
    return _LINE_END.split(text)


_LINE_END = re.compile(r"\r\n|\r|\n")


@dataclass(frozen=True)
class Header:
    """The columns the header line names."""

    n_columns: int
    camera: int | None  # the camera column, if any
    state: int | None  # the state column, if any
    spread: int | None = None  # the spread column of a fused CSV, if any


def parse_header(line: str, path: str) -> Header:
    columns = [c.strip().lower() for c in line.split(",")]
    if tuple(columns[:7]) != REQUIRED:
        raise InputError(
            f"expected a header starting {','.join(REQUIRED)}, got {line[:80]!r}", path, line=1
        )
    if len(set(columns)) != len(columns):
        raise InputError("the header names a column twice", path, line=1)
    def where(name: str) -> int | None:
        return columns.index(name) if name in columns else None

    return Header(len(columns), where("camera"), where("state"), where("spread"))


@dataclass
class Rows:
    """Parsed data rows: one entry per row, in file order."""

    frames: np.ndarray  # (R,) int64
    times: np.ndarray  # (R,) float64 seconds
    bodies: np.ndarray  # (R,) int64
    joints: np.ndarray  # (R,) str, stripped
    xyz: np.ndarray  # (R, 3) float64 metres
    states: np.ndarray  # (R,) int64
    cameras: np.ndarray | None  # (R,) str, or None without a camera column
    lines: np.ndarray  # (R,) 1-based line numbers
    spreads: np.ndarray | None = None  # (R,) metres, NaN where empty; None without the column

    def camera_names(self, path: str) -> list[str]:
        """Camera names in order of first appearance (the file's stem without a column)."""
        if self.cameras is None:
            return [Path(path).stem]
        _, first = np.unique(self.cameras, return_index=True)
        return [str(self.cameras[k]) for k in sorted(first)]

    def of(self, camera: str | None = None, select: np.ndarray | None = None) -> Rows:
        """The rows of ``camera`` (all of them without a camera column), or ``select``."""
        if select is None:
            if self.cameras is None:
                return self
            select = self.cameras == camera
        return Rows(self.frames[select], self.times[select], self.bodies[select],
                    self.joints[select], self.xyz[select], self.states[select],
                    None if self.cameras is None else self.cameras[select], self.lines[select],
                    None if self.spreads is None else self.spreads[select])


def parse_rows(lines: Sequence[str], first_line: int, header: Header, path: str) -> Rows | None:
    """Parse data ``lines`` (the first is line ``first_line`` of the file); blank lines are
    skipped. None when there is no row. Every field is checked, errors name their line."""
    n_columns = header.n_columns
    rows: list[str] = []
    line_numbers: list[int] = []
    for number, line in enumerate(lines, start=first_line):
        if not line.strip():
            continue
        if line.count(",") != n_columns - 1:
            raise InputError(
                f"expected {n_columns} fields, got {line.count(',') + 1}", path, line=number
            )
        rows.append(line)
        line_numbers.append(number)
    if not rows:
        return None
    lines_arr = np.array(line_numbers)
    # one split of all rows, then every n-th field: a column (far faster than row by row)
    tokens = ",".join(rows).split(",")
    cols = [tokens[k::n_columns] for k in range(n_columns)]
    frames = _column(cols[0], np.int64, "frame", lines_arr, path)
    times = _column(cols[1], np.float64, "time", lines_arr, path)
    bodies = _column(cols[2], np.int64, "body", lines_arr, path)
    joints = np.array([j.strip() for j in cols[3]])
    xyz = np.stack([_column(cols[k], np.float64, c, lines_arr, path) for k, c in
                    ((4, "x"), (5, "y"), (6, "z"))], axis=-1)
    if header.state is not None:
        states = _column(cols[header.state], np.int64, "state", lines_arr, path)
        bad = (states < 0) | (states > 2)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise InputError(f"state {states[k]} is not 0, 1 or 2", path, line=int(lines_arr[k]))
    else:
        states = np.full(len(rows), STATE_TRACKED, dtype=np.int64)
    for values, what in ((frames, "frame"), (bodies, "body")):
        if (values < 0).any():
            k = int(np.flatnonzero(values < 0)[0])
            raise InputError(f"{what} {values[k]} is negative", path, line=int(lines_arr[k]))
    cameras = None
    if header.camera is not None:
        cameras = np.array([c.strip() for c in cols[header.camera]])
        if (cameras == "").any():
            k = int(np.flatnonzero(cameras == "")[0])
            raise InputError("empty camera name", path, line=int(lines_arr[k]))
    spreads = None
    if header.spread is not None:
        spreads = _spread_column(cols[header.spread], lines_arr, path)
    return Rows(frames, times, bodies, joints, xyz, states, cameras, lines_arr, spreads)


def _spread_column(values: Sequence[str], lines: np.ndarray, path: str) -> np.ndarray:
    """A fused CSV's ``spread`` column: metres, 0 or more; an empty field (no uncertainty
    known) is NaN."""
    stripped = [v.strip() for v in values]
    empty = np.array([not v for v in stripped], dtype=bool)
    out = np.full(len(stripped), np.nan)
    if (~empty).any():
        keep = np.flatnonzero(~empty)
        out[keep] = _column([stripped[k] for k in keep], np.float64, "spread", lines[keep],
                            path)
    if (out < 0).any():
        k = int(np.flatnonzero(out < 0)[0])
        raise InputError(f"spread {stripped[k]!r} is negative", path, line=int(lines[k]))
    return out


def _column(values: Sequence[str], dtype, what: str, lines: np.ndarray, path: str) -> np.ndarray:
    """Convert one text column in bulk; a bad entry raises an error naming its line."""
    try:
        out = np.array(values, dtype=dtype) if dtype is np.float64 else int64_column(values)
    except (ValueError, OverflowError):
        k = first_unparsable(values, float if dtype is np.float64 else int64)
        kind = "a number" if dtype is np.float64 else "an integer"
        raise InputError(f"{what} {values[k].strip()[:30]!r} is not {kind}", path,
                         line=int(lines[k])) from None
    if dtype is np.float64 and not np.isfinite(out).all():
        k = int(np.flatnonzero(~np.isfinite(out))[0])
        raise InputError(f"{what} {values[k].strip()!r} is not a finite number", path,
                         line=int(lines[k]))
    return out


def build_stream(name: str, rows: Rows, path: str,
                 skeleton: SkeletonDefinition | None = None) -> CameraStream:
    """One camera's rows as a checked :class:`CameraStream` (slots in order of first
    appearance); ``skeleton`` is the one its joint names fit, unless given."""
    return _build(name, rows, path, skeleton)[0]


def _build(name: str, rows: Rows, path: str, skeleton: SkeletonDefinition | None
           ) -> tuple[CameraStream, np.ndarray | None]:
    """:func:`build_stream`, and the rows' spreads on the stream's grid ``(T, B, J)``
    metres (NaN where none; None without a spread column)."""
    frames, times, bodies, joints = rows.frames, rows.times, rows.bodies, rows.joints
    xyz, states, lines = rows.xyz, rows.states, rows.lines
    joint_names, joint_first = np.unique(joints, return_index=True)
    if skeleton is None:
        skeleton = skeleton_of(joint_names, lines[joint_first], path)
    file_to_skeleton = skeleton.indices([str(j) for j in joint_names])
    joint_index = file_to_skeleton[np.searchsorted(joint_names, joints)]

    frame_numbers, frame_row = np.unique(frames, return_inverse=True)
    frame_time = np.full(frame_numbers.size, np.nan)
    frame_time[frame_row[::-1]] = times[::-1]  # the first row of each frame sets its time
    mismatch = frame_time[frame_row] != times
    if mismatch.any():
        k = int(np.flatnonzero(mismatch)[0])
        raise InputError(
            f"frame {frames[k]} of camera {name!r} has two different times", path,
            line=int(lines[k]),
        )
    with np.errstate(over="ignore", invalid="ignore"):
        steps = np.diff(frame_time)
    if (steps <= 0).any():
        f = int(np.flatnonzero(steps <= 0)[0]) + 1
        k = int(np.flatnonzero(frame_row == f)[0])
        kind = "duplicate" if steps[f - 1] == 0 else "non-monotonic"
        raise InputError(
            f"{kind} time {float(frame_time[f])!r} s at frame {frame_numbers[f]} of camera "
            f"{name!r} (frame {frame_numbers[f - 1]} is at {float(frame_time[f - 1])!r} s)",
            path, line=int(lines[k]),
        )

    # bodies of each frame, in order of first appearance
    order = np.lexsort((np.arange(frames.size), frame_row))
    seen: list[dict[int, None]] = [{} for _ in range(frame_numbers.size)]
    for k in order:
        seen[frame_row[k]].setdefault(int(bodies[k]))
    ids_per_frame = [list(ids) for ids in seen]
    try:
        body_ids, _ = assign_slots(ids_per_frame)
    except InputError as error:
        k = int(np.flatnonzero(frame_row == error.frame)[0])
        raise InputError(f"camera {name!r}: {error.message}", path, line=int(lines[k])) \
            from None
    # each row's slot: where its body id sits in its frame
    body_slot = np.argmax(body_ids[frame_row] == bodies[:, None], axis=1)

    n_frames, n_slots = body_ids.shape
    flat = (frame_row * n_slots + body_slot) * skeleton.n_joints + joint_index
    unique_flat, counts = np.unique(flat, return_counts=True)
    if (counts > 1).any():
        k = int(np.sort(np.flatnonzero(np.isin(flat, unique_flat[counts > 1])))[1])
        raise InputError(
            f"joint {joints[k]} of body {bodies[k]} appears twice in frame {frames[k]} "
            f"of camera {name!r}", path, line=int(lines[k]),
        )
    positions = np.full((n_frames, n_slots, skeleton.n_joints, 3), np.nan)
    state_array = np.zeros((n_frames, n_slots, skeleton.n_joints), dtype=np.uint8)
    positions.reshape(-1, 3)[flat] = xyz
    state_array.reshape(-1)[flat] = states
    spreads = None
    if rows.spreads is not None:
        spreads = np.full((n_frames, n_slots, skeleton.n_joints), np.nan)
        spreads.reshape(-1)[flat] = rows.spreads
    stream = CameraStream(
        name=name,
        skeleton=skeleton,
        timestamps=frame_time,
        positions=positions,
        states=state_array,
        body_ids=body_ids,
        source_format="csv",
        metadata={"path": path},
    )
    return stream.validate(path), spreads


def skeleton_of(joint_names: Sequence[str], first_lines: Sequence[int], path: str
                ) -> SkeletonDefinition:
    """The skeleton ``joint_names`` (distinct, sorted) belong to; an unknown name is an error
    naming the line where it first appears (``first_lines``, one per name)."""
    try:
        return skeleton_for_joint_names([str(j) for j in joint_names])
    except InputError as error:
        culprit = [k for k, j in enumerate(joint_names) if repr(str(j)) in error.message]
        line = int(first_lines[culprit[0]]) if culprit else None
        raise error.located(path, line=line) from None


# --------------------------------------------------------------------------------------
# Writing


def write_camera_csv(streams: Sequence[CameraStream], path: str | PathLike[str]) -> None:
    """Write camera streams in the per-camera CSV layout (atomically).

    Rows: every camera, frame, present body and joint with a finite position, in that order;
    ``frame`` is the stream's row index, positions in the camera frame, metres.
    """
    for stream in streams:
        if any(ch in stream.name for ch in ",\n\r"):
            raise InputError(f"camera name {stream.name!r} holds a comma or line break, which "
                             "the CSV layout cannot carry; name the camera as NAME=PATH", path)
    with atomic_open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(",".join(CAMERA_COLUMNS) + "\n")
        for stream in streams:
            names = stream.skeleton.joint_names
            times = stream.timestamps.tolist()
            finite = np.isfinite(stream.positions).all(axis=-1)
            for t in range(stream.n_frames):
                time = repr(times[t])
                for b in np.flatnonzero(stream.body_ids[t] >= 0):
                    body = int(stream.body_ids[t, b])
                    xyz = stream.positions[t, b].tolist()
                    states = stream.states[t, b].tolist()
                    f.write("".join(
                        f"{t},{time},{body},{names[j]},{xyz[j][0]!r},{xyz[j][1]!r},{xyz[j][2]!r},"
                        f"{stream.name},{states[j]}\n"
                        for j in np.flatnonzero(finite[t, b]).tolist()
                    ))


def index(path: str, name: str | None = None, **options) -> list:
    """Format protocol entry point for long files: sources that read ranges of frames
    (:func:`skelfuse.io.csv_index.index`)."""
    from .csv_index import index as scan

    return scan(path, name, **options)
