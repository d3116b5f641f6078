"""NTU RGB+D ``.skeleton`` text files (Kinect v2, 25 joints, 30 Hz, no timestamps).

Layout: line 1 is the frame count; each frame is a body count, then per body one line of 10
fields (``bodyID clippedEdges handLeftConfidence handLeftState handRightConfidence
handRightState isRestricted leanX leanY trackingState``), the joint count (25), and 25 joint
lines of 12 fields: ``x y z`` (camera space, metres, already the Kinect v2 convention),
``depthX depthY`` (512×424 depth image), ``colorX colorY`` (1920×1080 colour image), the
orientation quaternion ``w x y z`` and the tracking state. LF and CRLF line ends both occur.

The reader walks the structure line by line but converts all numbers of a file in one numpy
call, which keeps it well above 20 MB/s (see ``benchmarks/bench_readers.py``).
"""

from __future__ import annotations

import logging
from os import PathLike, fspath
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.recording import NOMINAL_RATE_HZ, CameraStream, assign_slots
from ..model.skeletons import KINECT_V2
from ._text import first_unparsable
from .atomic import atomic_open

__all__ = ["read", "read_ntu", "sniff", "write_ntu"]

log = logging.getLogger(__name__)

N_JOINTS = 25
FIELDS_PER_JOINT = 12
FIELDS_PER_BODY = 10
#: The Kinect v2 tracks at most six bodies; a larger count is a corrupt file.
MAX_BODIES = 6

# Pinhole projections fitted (least squares) to the depth and colour image coordinates of the
# NTU RGB+D files, used to fill those columns when writing: u = c + f·x/z (+ o/z for colour,
# whose camera sits beside the depth sensor).
_DEPTH_U = (258.11, 363.60, 0.0)
_DEPTH_V = (208.86, -367.46, 0.0)
_COLOR_U = (964.12, 1058.68, 38.98)
_COLOR_V = (582.13, -1047.85, -73.06)


def sniff(head: bytes, path: str) -> bool:
    """An integer alone on the first line, then an integer or nothing: the NTU layout."""
    try:
        lines = head.removeprefix(b"\xef\xbb\xbf").decode("ascii").splitlines()
    except UnicodeDecodeError:
        return False
    first = [line.strip() for line in lines[:3]]
    if not first or not first[0].isdigit():
        return False
    if len(first) == 1:
        return path.lower().endswith(".skeleton")
    return first[1].isdigit()


def _int(lines: list[str], i: int, what: str, path: str, frame: int | None) -> int:
    if i >= len(lines):
        raise InputError(f"truncated: the file ends where the {what} should be", path,
                         line=i + 1, frame=frame)
    text = lines[i].strip()
    try:
        return int(text)
    except ValueError:
        raise InputError(f"expected the {what} (an integer), got {text[:40]!r}", path,
                         line=i + 1, frame=frame) from None


def read_ntu(path: str | PathLike[str], name: str | None = None) -> CameraStream:
    """Read one NTU RGB+D ``.skeleton`` file.

    Returns
    -------
    CameraStream
        Kinect v2 skeleton; ``positions`` ``(T, B, 25, 3)`` metres in the camera frame,
        ``states`` ``(T, B, 25)``, ``orientations`` ``(T, B, 25, 4)`` (w, x, y, z), body ids as
        in the file, timestamps ``k / 30`` s (``timestamps_nominal`` is True).
    """
    path = fspath(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as error:
        raise InputError(f"cannot read: {error.strerror}", path) from None
    raw = raw.removeprefix(b"\xef\xbb\xbf")  # some editors add a UTF-8 byte-order mark
    try:
        lines = raw.decode("ascii").splitlines()
    except UnicodeDecodeError as error:
        line = raw[: error.start].count(b"\n") + 1
        raise InputError("not a text file (bytes that are not ASCII)", path, line=line) from None
    if not any(line.strip() for line in lines):
        raise InputError("empty file", path)

    n_frames = _int(lines, 0, "frame count", path, None)
    if n_frames <= 0:
        raise InputError(f"the frame count is {n_frames}: the recording is empty", path, line=1)
    i = 1
    ids_per_frame: list[list[int]] = []
    tokens: list[str] = []  # 12 fields per joint line, all joints of all bodies in file order
    first_line: list[int] = []  # line index of the first joint line of each body
    for t in range(n_frames):
        n_bodies = _int(lines, i, "body count", path, t)
        if not 0 <= n_bodies <= MAX_BODIES:
            raise InputError(f"body count {n_bodies} is out of range 0..{MAX_BODIES}", path,
                             line=i + 1, frame=t)
        i += 1
        ids = []
        for _ in range(n_bodies):
            if i >= len(lines):
                raise InputError("truncated: the file ends inside a frame", path, line=i + 1,
                                 frame=t)
            fields = lines[i].split()
            if len(fields) != FIELDS_PER_BODY:
                raise InputError(
                    f"expected a body line of {FIELDS_PER_BODY} fields, got {len(fields)} "
                    "(does the body count match the bodies that follow?)",
                    path, line=i + 1, frame=t,
                )
            try:
                body_id = int(fields[0])
            except ValueError:
                raise InputError(f"body id {fields[0][:30]!r} is not an integer", path,
                                 line=i + 1, frame=t) from None
            if not 0 <= body_id < 2**63:
                raise InputError(f"body id {body_id} is out of range", path, line=i + 1, frame=t)
            if body_id in ids:
                raise InputError(f"body id {body_id} appears twice in one frame", path,
                                 line=i + 1, frame=t)
            ids.append(body_id)
            n_joints = _int(lines, i + 1, "joint count", path, t)
            if n_joints != N_JOINTS:
                raise InputError(f"expected {N_JOINTS} joints, got {n_joints}", path,
                                 line=i + 2, frame=t)
            i += 2
            if i + N_JOINTS > len(lines):
                raise InputError("truncated: the file ends inside a body's joints", path,
                                 line=len(lines), frame=t)
            first_line.append(i)
            for k in range(i, i + N_JOINTS):
                fields = lines[k].split()
                if len(fields) != FIELDS_PER_JOINT:
                    raise InputError(
                        f"expected a joint line of {FIELDS_PER_JOINT} numbers, got {len(fields)}",
                        path, line=k + 1, frame=t,
                    )
                tokens.extend(fields)
            i += N_JOINTS
        ids_per_frame.append(ids)
    rest = next((k for k in range(i, len(lines)) if lines[k].strip()), None)
    if rest is not None:
        raise InputError(
            f"unexpected data after the last of the {n_frames} frames the file declares",
            path, line=rest + 1,
        )

    values = _to_numbers(tokens, first_line, lines, path, ids_per_frame)
    body_ids, slots = assign_slots(ids_per_frame)
    n_slots = body_ids.shape[1]
    positions = np.full((n_frames, n_slots, N_JOINTS, 3), np.nan)
    orientations = np.full((n_frames, n_slots, N_JOINTS, 4), np.nan)
    states = np.zeros((n_frames, n_slots, N_JOINTS), dtype=np.uint8)
    frame_of_body = np.repeat(np.arange(n_frames), [len(ids) for ids in ids_per_frame])
    slot_of_body = np.array([s for frame in slots for s in frame], dtype=np.intp)
    positions[frame_of_body, slot_of_body] = values[:, :, 0:3]
    orientations[frame_of_body, slot_of_body] = values[:, :, 7:11]
    states[frame_of_body, slot_of_body] = values[:, :, 11].astype(np.uint8)

    stream = CameraStream(
        name=name if name is not None else Path(path).stem,
        skeleton=KINECT_V2,
        timestamps=np.arange(n_frames) / NOMINAL_RATE_HZ,
        positions=positions,
        states=states,
        body_ids=body_ids,
        orientations=orientations,
        source_format="ntu",
        timestamps_nominal=True,
        metadata={"path": path},
    )
    return stream.validate(path)


def _to_numbers(
    tokens: list[str],
    first_line: list[int],
    lines: list[str],
    path: str,
    ids_per_frame: list[list[int]],
) -> np.ndarray:
    """All joint fields as ``(bodies, 25, 12)`` float64; a bad field names its line."""
    n = len(first_line)
    try:
        values = np.array(tokens, dtype=np.float64).reshape(n, N_JOINTS, FIELDS_PER_JOINT)
        bad = ~np.isfinite(values)
        state = values[:, :, 11]
        bad[:, :, 11] |= (state != np.round(state)) | (state < 0) | (state > 2)
        if not bad.any():
            return values
        body, joint, field = (int(v) for v in np.argwhere(bad)[0])
        problem = (
            f"tracking state {tokens[(body * N_JOINTS + joint) * FIELDS_PER_JOINT + 11]!r} "
            "is not 0, 1 or 2"
            if field == 11
            else f"field {field + 1} is not a finite number"
        )
    except ValueError:
        index = first_unparsable(tokens, float)
        body, rest = divmod(index, N_JOINTS * FIELDS_PER_JOINT)
        joint, field = divmod(rest, FIELDS_PER_JOINT)
        problem = f"field {field + 1} is {tokens[index][:30]!r}, not a number"
    frame = _frame_of_body(body, ids_per_frame)
    raise InputError(problem, path, line=first_line[body] + joint + 1, frame=frame)


def _frame_of_body(body: int, ids_per_frame: list[list[int]]) -> int:
    seen = 0
    for t, ids in enumerate(ids_per_frame):
        seen += len(ids)
        if body < seen:
            return t
    return len(ids_per_frame) - 1


def read(path: str, name: str | None) -> list[CameraStream]:
    """Format protocol entry point: one camera per file."""
    return [read_ntu(path, name)]


# --------------------------------------------------------------------------------------
# Writing


def _format_row(values: np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in values)


def write_ntu(stream: CameraStream, path: str | PathLike[str]) -> None:
    """Write a Kinect v2 camera stream as an NTU RGB+D ``.skeleton`` file (atomically).

    Positions are written at full precision so reading the file back gives the same numbers.
    The depth and colour image coordinates are projections with intrinsics fitted to the NTU
    files; orientations are written where the stream has them, else ``0 0 0 0`` as the Kinect
    SDK does for joints without one. Joints whose position is NaN are written as zeros with
    state 0 (not tracked), as the Kinect SDK reports them.
    """
    path = fspath(path)
    if stream.skeleton.name != KINECT_V2.name:
        raise InputError(
            f"an NTU .skeleton file holds Kinect v2 joints; camera {stream.name!r} has "
            f"{stream.skeleton.title} joints", path,
        )
    positions = np.nan_to_num(stream.positions, nan=0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(positions[..., 2] > 0, positions[..., 2], np.inf)
        x_over_z, y_over_z, inv_z = positions[..., 0] / z, positions[..., 1] / z, 1.0 / z
    depth_u = _DEPTH_U[0] + _DEPTH_U[1] * x_over_z
    depth_v = _DEPTH_V[0] + _DEPTH_V[1] * y_over_z
    color_u = _COLOR_U[0] + _COLOR_U[1] * x_over_z + _COLOR_U[2] * inv_z
    color_v = _COLOR_V[0] + _COLOR_V[1] * y_over_z + _COLOR_V[2] * inv_z
    if stream.orientations is not None:
        orientations = np.nan_to_num(stream.orientations, nan=0.0)
    else:
        orientations = np.zeros((*stream.states.shape, 4))
    states = np.where(np.isfinite(stream.positions).all(axis=-1), stream.states, 0)
    with atomic_open(path, "w", encoding="ascii", newline="\r\n") as f:
        f.write(f"{stream.n_frames}\n")
        for t in range(stream.n_frames):
            slots = np.flatnonzero(stream.body_ids[t] >= 0)
            f.write(f"{slots.size}\n")
            for b in slots:
                f.write(f"{stream.body_ids[t, b]} 0 0 0 0 0 0 0 0 2\n{N_JOINTS}\n")
                for j in range(N_JOINTS):
                    row = np.concatenate((
                        positions[t, b, j],
                        (depth_u[t, b, j], depth_v[t, b, j], color_u[t, b, j], color_v[t, b, j]),
                        orientations[t, b, j],
                    ))
                    f.write(f"{_format_row(row)} {int(states[t, b, j])}\n")
