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

from collections.abc import Sequence
from os import PathLike, fspath
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..recording import STATE_TRACKED, CameraStream, assign_slots
from ..skeletons import skeleton_for_joint_names
from ._text import first_unparsable, int64, int64_column
from .atomic import atomic_open

__all__ = ["FusedCsvWriter", "read", "read_csv", "sniff", "write_camera_csv",
           "write_fused_csv"]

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
    try:
        text = Path(path).read_bytes().decode("utf-8-sig")
    except OSError as error:
        raise InputError(f"cannot read: {error.strerror}", path) from None
    except UnicodeDecodeError:
        raise InputError("not a UTF-8 text file", path) from None
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise InputError("empty file", path)
    columns = [c.strip().lower() for c in lines[0].split(",")]
    if tuple(columns[:7]) != REQUIRED:
        raise InputError(
            f"expected a header starting {','.join(REQUIRED)}, got {lines[0][:80]!r}", path, line=1
        )
    if len(set(columns)) != len(columns):
        raise InputError("the header names a column twice", path, line=1)
    n_columns = len(columns)
    camera_col = columns.index("camera") if "camera" in columns else None
    state_col = columns.index("state") if "state" in columns else None

    rows: list[list[str]] = []
    line_numbers: list[int] = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split(",")
        if len(fields) != n_columns:
            raise InputError(
                f"expected {n_columns} fields, got {len(fields)}", path, line=number
            )
        rows.append(fields)
        line_numbers.append(number)
    if not rows:
        raise InputError("no rows after the header: the recording is empty", path)
    lines_arr = np.array(line_numbers)
    cols = list(zip(*rows, strict=True))
    frames = _column(cols[0], np.int64, "frame", lines_arr, path)
    times = _column(cols[1], np.float64, "time", lines_arr, path)
    bodies = _column(cols[2], np.int64, "body", lines_arr, path)
    joints = np.array([j.strip() for j in cols[3]])
    xyz = np.stack([_column(cols[k], np.float64, c, lines_arr, path) for k, c in
                    ((4, "x"), (5, "y"), (6, "z"))], axis=-1)
    if state_col is not None:
        states = _column(cols[state_col], np.int64, "state", lines_arr, path)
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
    if camera_col is not None:
        cameras = np.array([c.strip() for c in cols[camera_col]])
        if (cameras == "").any():
            k = int(np.flatnonzero(cameras == "")[0])
            raise InputError("empty camera name", path, line=int(lines_arr[k]))
        _, first = np.unique(cameras, return_index=True)
        names = [str(cameras[k]) for k in sorted(first)]
    else:
        cameras = None
        names = [Path(path).stem]
    if name is not None and len(names) != 1:
        raise InputError(f"NAME=PATH names one camera, but the file holds {len(names)}", path)
    streams = []
    for camera in names:
        select = np.ones(len(rows), bool) if cameras is None else cameras == camera
        streams.append(
            _build_stream(
                name if name is not None else camera,
                frames[select], times[select], bodies[select], joints[select], xyz[select],
                states[select], lines_arr[select], path,
            )
        )
    return streams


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


def _build_stream(
    name: str,
    frames: np.ndarray,
    times: np.ndarray,
    bodies: np.ndarray,
    joints: np.ndarray,
    xyz: np.ndarray,
    states: np.ndarray,
    lines: np.ndarray,
    path: str,
) -> CameraStream:
    joint_names, joint_first = np.unique(joints, return_index=True)
    try:
        skeleton = skeleton_for_joint_names([str(j) for j in joint_names])
    except InputError as error:
        culprit = [k for k, j in enumerate(joint_names) if repr(str(j)) in error.message]
        line = int(lines[joint_first[culprit[0]]]) if culprit else None
        raise error.located(path, line=line) from None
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
        body_ids, slots = assign_slots(ids_per_frame)
    except InputError as error:
        k = int(np.flatnonzero(frame_row == error.frame)[0])
        raise InputError(f"camera {name!r}: {error.message}", path, line=int(lines[k])) \
            from None
    slot_lookup = [dict(zip(ids, s, strict=True)) for ids, s in zip(ids_per_frame, slots,
                                                                     strict=True)]
    body_slot = np.array([slot_lookup[f][int(b)] for f, b in zip(frame_row, bodies, strict=True)],
                         dtype=np.intp)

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
    return stream.validate(path)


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
    from ..fusion.offline import FusedChunk

    positions_world = np.asarray(positions_world, dtype=np.float64)
    ids = np.broadcast_to(np.asarray(person_ids, np.int64), positions_world.shape[:2])
    with FusedCsvWriter(path, joint_names) as writer:
        writer.write(FusedChunk(np.asarray(timestamps, np.float64), positions_world, ids))
    return writer.frames_written


class FusedCsvWriter:
    """Writes fused estimates to the output CSV layout as they come, a chunk at a time.

    Use as a context manager: the file appears, whole, when the block ends without an
    exception (:func:`~skelfuse.io.atomic.atomic_open`); standard output and FIFOs are
    streamed to. ``write`` takes :class:`~skelfuse.fusion.offline.FusedChunk` objects in
    tick order; frames are numbered from 0 and, within a frame, people follow their order of
    first appearance. Joints positioned to the micrometre, times to the microsecond.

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
        from ..fusion.offline import PersonOrder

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

    def __enter__(self) -> FusedCsvWriter:
        self._context = atomic_open(self.path, "w", encoding="utf-8", newline="\n")
        self._file = self._context.__enter__()
        self._file.write(",".join(REQUIRED) + "\n")
        return self

    def __exit__(self, *exc) -> bool:
        return bool(self._context.__exit__(*exc))

    def write(self, chunk) -> None:
        """Append the frames of ``chunk`` (positions ``(K, S, J, 3)`` metres, world frame;
        person ids ``(K, S)``, -1 for an empty slot)."""
        self.order.update(chunk.ids)
        rank = self.order.rank
        finite = np.isfinite(chunk.positions).all(axis=-1)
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
            stamp = "%d,%.6f," % (frame, chunk.times[k])  # noqa: UP031
            for s in slots:
                person = int(chunk.ids[k, s])
                self._written.add(person)
                base = f"{stamp}{person},"
                xyz = chunk.positions[k, s].tolist()
                for j in np.flatnonzero(finite[k, s]).tolist():
                    lines.append("%s%s%.6f,%.6f,%.6f\n" % (base, names[j], *xyz[j]))  # noqa: UP031
            self.frames_written += 1
        self.rows += len(lines)
        self.ticks += len(chunk)
        self._file.write("".join(lines))
