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
from itertools import chain
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..recording import STATE_TRACKED, CameraStream, assign_slots
from ..skeletons import AZURE_KINECT
from ._text import first_unparsable, int64, int64_column, read_text
from .azure_json import CONFIDENCE_TO_STATE, azure_to_camera

__all__ = ["read", "sniff"]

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
    A list of one :class:`~skelfuse.recording.CameraStream` on the Azure Kinect skeleton:
    ``timestamps`` ``(T,)`` seconds (µs / 1e6), ``body_ids`` ``(T, B)`` the ``body_idx``
    values, and either ``positions`` ``(T, B, 32, 3)`` metres in the Kinect v2 camera frame
    (x left, y up, z forward) with ``states`` ``(T, B, 32)`` from the confidence levels
    (2 for every joint when the file has no ``(c)`` columns), or, for an orientations file,
    ``orientations`` ``(T, B, 32, 4)`` ``(w, x, y, z)`` in the Azure Kinect convention with
    NaN positions and states 0.

    Raises :class:`InputError` naming the file, the 1-based line and, for a bad field, its
    column.
    """
    text = read_text(path)
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    lines = text.split("\n")
    while lines and not lines[-1].strip():
        lines.pop()
    header = _parse_header(lines[0], path)
    rows = lines[1:]
    if not rows:
        raise InputError("no data rows after the header: the recording is empty", path, line=2)
    values = _parse_rows(rows, header, path)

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
            line=i + 2,
        )
    frame_of_row, new_frame = _frames(timestamps_us, body, path)

    starts = np.flatnonzero(new_frame).tolist()
    ids = body.tolist()
    ids_per_frame = [ids[a:b] for a, b in zip(starts, [*starts[1:], len(ids)], strict=True)]
    try:
        body_ids, slots = assign_slots(ids_per_frame)
    except InputError as error:
        raise InputError(error.message, path, line=starts[error.frame] + 2) from None
    slot_of_row = np.fromiter(chain.from_iterable(slots), dtype=np.intp, count=len(ids))
    n_frames, n_slots = body_ids.shape

    positions = np.full((n_frames, n_slots, _N_JOINTS, 3), np.nan)
    states = np.zeros((n_frames, n_slots, _N_JOINTS), dtype=np.uint8)
    orientations = None
    metadata: dict = {"path": path, "content": header.content}
    if header.content == "orientations":
        orientations = np.full((n_frames, n_slots, _N_JOINTS, 4), np.nan)
        quaternion_columns = np.stack([header.columns[c] for c in "wxyz"], axis=-1)
        orientations[frame_of_row, slot_of_row] = values[:, quaternion_columns]
        metadata["orientation_convention"] = "azure-kinect (w, x, y, z) as in the source"
    else:
        position_columns = np.stack([header.columns[c] for c in "xyz"], axis=-1)
        positions[frame_of_row, slot_of_row] = azure_to_camera(values[:, position_columns])
        if "c" in header.columns:
            states[frame_of_row, slot_of_row] = _states(values, rows, header, path)
            metadata["confidence"] = "(c) columns"
        else:
            states[frame_of_row, slot_of_row] = STATE_TRACKED
            metadata["confidence"] = "none (present = tracked)"

    stream = CameraStream(
        name=Path(path).stem if name is None else name,
        skeleton=AZURE_KINECT,
        timestamps=timestamps_us[new_frame] / 1e6,
        positions=positions,
        states=states,
        body_ids=body_ids,
        orientations=orientations,
        source_format=FORMAT,
        metadata=metadata,
    )
    logger.debug("%s: %d frames, %d body slots", path, n_frames, n_slots)
    return [stream.validate(path)]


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


def _parse_rows(rows: list[str], header: _Header, path: str) -> np.ndarray:
    """``(R, F)`` float64 of every field, checked for count, number and finiteness."""
    n_fields = len(header.names) + header.trailing_separator
    counts = [row.count(";") + 1 for row in rows]
    if any(count != n_fields for count in counts):
        i = next(i for i, count in enumerate(counts) if count != n_fields)
        if not rows[i].strip():
            raise InputError("empty line among the data rows", path, line=i + 2)
        hint = " (truncated file?)" if i == len(rows) - 1 and counts[i] < n_fields else ""
        raise InputError(
            f"expected {n_fields} ';'-separated fields as in the header, got {counts[i]}{hint}",
            path,
            line=i + 2,
        )
    if header.trailing_separator:
        if any(row.rstrip()[-1:] != ";" for row in rows):
            i = next(i for i, row in enumerate(rows) if row.rstrip()[-1:] != ";")
            raise InputError("the last field should be empty, as in the header", path, line=i + 2)
        rows = [row.rstrip()[:-1] for row in rows]
    tokens = ";".join(rows).split(";")
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        raise _locate_bad_field(rows, header, path) from None
    values = values.reshape(len(rows), len(header.names))
    finite = np.isfinite(values)
    if not finite.all():
        i, column = (int(v) for v in np.argwhere(~finite)[0])
        token = rows[i].split(";")[column].strip()
        raise InputError(
            f"column {header.names[column]!r}: {token!r} is not a finite number",
            path,
            line=i + 2,
        )
    return values


def _locate_bad_field(rows: list[str], header: _Header, path: str) -> InputError:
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
                    line=i + 2,
                )
    return InputError("a field is not a number", path)


def _frames(timestamps_us: np.ndarray, body: np.ndarray, path: str) -> tuple[np.ndarray, ...]:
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
            line=i + 2,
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
            f"(already on line {earlier + 2})",
            path,
            line=i + 2,
        )
    return frame_of_row, new_frame


def _states(values: np.ndarray, rows: list[str], header: _Header, path: str) -> np.ndarray:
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
            line=i + 2,
        )
    return CONFIDENCE_TO_STATE[confidence.astype(np.intp)]
