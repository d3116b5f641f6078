"""Azure Kinect Body Tracking SDK ``offline_processor`` JSON.

The SDK sample writes one JSON object::

    {"bone_list": [["SPINE_CHEST", "SPINE_NAVAL"], ...],
     "frames": [{"frame_id": 0, "num_bodies": 1, "timestamp_usec": 533333,
                 "bodies": [{"body_id": 1,
                             "joint_positions": [[x, y, z], ...],        # 32, mm
                             "joint_orientations": [[w, x, y, z], ...]}]  # 32
                }, ...],
     "joint_names": ["PELVIS", "SPINE_NAVAL", ...], ...}

``joint_names`` gives the order of the 32 joints (the sample spells ``SPINE_NAVAL``; the
skeleton knows the alias). Positions are millimetres in the Azure Kinect depth camera frame
(x right, y down, z forward); they are converted to metres in the Kinect v2 camera convention
(x to the sensor's left, y up, z forward) by :func:`azure_to_camera`. The SDK output carries no
confidence, so a joint present counts as tracked; a ``confidence_level`` list of 32 K4ABT
levels (0 NONE, 1 LOW, 2 MEDIUM, 3 HIGH), which some recorders add, maps through
:data:`CONFIDENCE_TO_STATE`.

Joint orientations are kept exactly as the source gave them, ``(w, x, y, z)`` in the Azure
Kinect camera convention: they are *not* rotated into the Kinect v2 frame.

"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..model.recording import STATE_TRACKED, CameraStream, assign_slots
from ..model.skeletons import AZURE_KINECT
from ._text import json_top_level_keys, load_json

__all__ = [
    "CONFIDENCE_TO_STATE",
    "azure_to_camera",
    "read",
    "sniff",
]

logger = logging.getLogger(__name__)

FORMAT = "azure-json"

#: K4ABT confidence level (0 NONE, 1 LOW, 2 MEDIUM, 3 HIGH) -> tracking state (0, 1, 2).
CONFIDENCE_TO_STATE = np.array([0, 1, 2, 2], dtype=np.uint8)

#: Azure Kinect (x right, y down, z forward, mm) -> Kinect v2 (x left, y up, z forward, m):
#: a half turn about z, so the frame stays right-handed.
_AZURE_TO_CAMERA = np.array([-1.0, -1.0, 1.0]) / 1000.0

_N_JOINTS = AZURE_KINECT.n_joints


def azure_to_camera(positions_mm: np.ndarray) -> np.ndarray:
    """Convert Azure Kinect camera positions to the Kinect v2 camera convention.

    Parameters
    ----------
    positions_mm:
        ``(..., 3)`` millimetres in the Azure Kinect depth camera frame (x right, y down,
        z forward).

    Returns
    -------
    ``(..., 3)`` float64 metres in the Kinect v2 camera frame (x to the sensor's left, y up,
    z forward): ``(-x / 1000, -y / 1000, z / 1000)``.
    """
    return np.asarray(positions_mm, dtype=np.float64) * _AZURE_TO_CAMERA


# --------------------------------------------------------------------------------------
# Structure checks


def _type_name(value: Any) -> str:
    return {dict: "an object", list: "a list", str: "text", bool: "true/false"}.get(
        type(value), "null" if value is None else "a number"
    )


def _is_number(value: Any) -> bool:
    return type(value) in (int, float)


def _float_or_inf(value: float) -> float:
    try:
        return float(value)
    except OverflowError:
        return float("inf")


def _number(value: Any, what: str, path: str, frame: int | None) -> float:
    """A finite JSON number as float, else :class:`InputError`."""
    if not _is_number(value):
        raise InputError(f"{what} is {_type_name(value)}, expected a number", path, frame=frame)
    number = _float_or_inf(value)
    if not np.isfinite(number):
        raise InputError(f"{what} is {value!r}, not a finite number", path, frame=frame)
    return number


def _integer(value: Any, what: str, path: str, frame: int | None) -> int:
    if type(value) is not int:
        raise InputError(f"{what} is {value!r}, expected a whole number", path, frame=frame)
    return value


def _vectors(
    value: Any,
    count: int,
    width: int,
    what: str,
    joint_names: list[str],
    path: str,
    frame: int,
) -> np.ndarray:
    """``(count, width)`` float64 from a JSON list of ``count`` lists of ``width`` numbers."""
    if not isinstance(value, list):
        raise InputError(f"{what} is {_type_name(value)}, expected a list", path, frame=frame)
    if len(value) != count:
        raise InputError(
            f"{what} has {len(value)} joints, expected {count} (one per joint name)",
            path,
            frame=frame,
        )
    for j, item in enumerate(value):
        if not (isinstance(item, list) and len(item) == width and all(map(_is_number, item))):
            shown = json.dumps(item)[:60]
            raise InputError(
                f"{what} of joint {joint_names[j]} is {shown}, expected {width} numbers",
                path,
                frame=frame,
            )
    try:
        array = np.array(value, dtype=np.float64)
    except OverflowError:  # an integer beyond float range
        array = np.array([[_float_or_inf(v) for v in item] for item in value])
    bad = ~np.isfinite(array)
    if bad.any():
        j = int(np.argwhere(bad)[0][0])
        raise InputError(
            f"{what} of joint {joint_names[j]} is {json.dumps(value[j])}: not finite numbers",
            path,
            frame=frame,
        )
    return array


def _joint_order(document: dict, path: str) -> tuple[np.ndarray, list[str]]:
    """Skeleton index of each joint in the file's order, and the file's joint names."""
    names = document.get("joint_names")
    if names is None:
        logger.info("%s: no joint_names, assuming the Body Tracking SDK joint order", path)
        return np.arange(_N_JOINTS), list(AZURE_KINECT.joint_names)
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise InputError("joint_names must be a list of joint names", path)
    if len(names) != _N_JOINTS:
        raise InputError(
            f"joint_names has {len(names)} names, expected the {_N_JOINTS} Azure Kinect joints",
            path,
        )
    try:
        order = AZURE_KINECT.indices(names)
    except InputError as error:
        raise error.located(path) from None
    if len(set(order.tolist())) != _N_JOINTS:
        twice = [n for i, n in enumerate(names) if order[i] in order[:i]]
        raise InputError(f"joint_names lists {twice[0]!r} twice", path)
    return order, names


# --------------------------------------------------------------------------------------
# The format protocol


def sniff(head: bytes, path: str) -> bool:
    """True when ``head`` (a file's first bytes) starts a JSON object with a ``frames`` key.

    A top-level ``skeletons`` key means Northwestern-UCLA instead. Never raises.
    """
    keys = json_top_level_keys(head)
    return keys is not None and "frames" in keys and "skeletons" not in keys


def read(path: str, name: str | None = None) -> list[CameraStream]:
    """Read an ``offline_processor`` JSON file as one camera.

    Returns
    -------
    A list of one :class:`~skelfuse.model.recording.CameraStream` on the Azure Kinect skeleton:
    ``positions`` ``(T, B, 32, 3)`` metres in the Kinect v2 camera frame (x left, y up,
    z forward), ``states`` ``(T, B, 32)`` (2 for every joint of a reported body unless a
    ``confidence_level`` says otherwise), ``orientations`` ``(T, B, 32, 4)`` ``(w, x, y, z)``
    as the source gave them (Azure Kinect convention), ``timestamps`` ``(T,)`` seconds
    (``timestamp_usec / 1e6``), ``body_ids`` ``(T, B)`` the SDK's ``body_id``.

    Raises :class:`InputError` naming the file and frame (or JSON line) of any problem.
    """
    document = load_json(path)
    if not isinstance(document, dict):
        raise InputError(
            f"expected a JSON object with a frames list, got {_type_name(document)}", path
        )
    frames = document.get("frames")
    if not isinstance(frames, list):
        problem = "no" if frames is None else f"{_type_name(frames)} as"
        raise InputError(f"{problem} frames: expected a list of frames", path)
    order, file_names = _joint_order(document, path)

    timestamps = np.empty(len(frames), dtype=np.float64)
    ids_per_frame: list[list[int]] = []
    bodies_seen: list[tuple[np.ndarray, np.ndarray | None, np.ndarray]] = []
    any_confidence = any_orientation = False
    for k, frame in enumerate(frames):
        if not isinstance(frame, dict):
            raise InputError(f"frame is {_type_name(frame)}, expected an object", path, frame=k)
        if "timestamp_usec" not in frame:
            raise InputError("frame has no timestamp_usec", path, frame=k)
        timestamps[k] = _number(frame["timestamp_usec"], "timestamp_usec", path, k) / 1e6
        if "frame_id" in frame:
            _integer(frame["frame_id"], "frame_id", path, k)
        bodies = frame.get("bodies", [])
        if not isinstance(bodies, list):
            raise InputError(f"bodies is {_type_name(bodies)}, expected a list", path, frame=k)
        if "num_bodies" in frame:
            count = _integer(frame["num_bodies"], "num_bodies", path, k)
            if count != len(bodies):
                raise InputError(
                    f"num_bodies is {count} but the frame lists {len(bodies)} bodies",
                    path,
                    frame=k,
                )
        ids: list[int] = []
        for body in bodies:
            body_id, body_mm, body_quat, body_states, has_confidence = _body(
                body, file_names, path, k
            )
            if body_id in ids:
                raise InputError(f"body_id {body_id} appears twice", path, frame=k)
            ids.append(body_id)
            bodies_seen.append((body_mm, body_quat, body_states))
            any_confidence = any_confidence or has_confidence
            any_orientation = any_orientation or body_quat is not None
        ids_per_frame.append(ids)

    try:
        body_ids, slots = assign_slots(ids_per_frame)
    except InputError as error:
        raise error.located(path) from None
    n_frames, n_slots = body_ids.shape
    positions = np.full((n_frames, n_slots, _N_JOINTS, 3), np.nan)
    orientations = np.full((n_frames, n_slots, _N_JOINTS, 4), np.nan)
    states = np.zeros((n_frames, n_slots, _N_JOINTS), dtype=np.uint8)
    parsed_bodies = iter(bodies_seen)
    for k, frame_slots in enumerate(slots):
        for slot in frame_slots:
            body_mm, body_quat, body_states = next(parsed_bodies)
            positions[k, slot, order] = azure_to_camera(body_mm)
            if body_quat is not None:
                orientations[k, slot, order] = body_quat
            states[k, slot, order] = body_states

    stream = CameraStream(
        name=Path(path).stem if name is None else name,
        skeleton=AZURE_KINECT,
        timestamps=timestamps,
        positions=positions,
        states=states,
        body_ids=body_ids,
        orientations=orientations if any_orientation else None,
        source_format=FORMAT,
        metadata={
            "path": path,
            "content": "positions",
            "confidence": "confidence_level" if any_confidence else "none (present = tracked)",
            "orientation_convention": "azure-kinect (w, x, y, z) as in the source",
        },
    )
    return [stream.validate(path)]


def _body(
    body: Any, joint_names: list[str], path: str, frame: int
) -> tuple[int, np.ndarray, np.ndarray | None, np.ndarray, bool]:
    """Check and convert one body of one frame, joints in the file's order.

    Returns ``(body_id, positions_mm (J, 3), orientations (J, 4) or None, states (J,) uint8,
    has_confidence)``; without a ``confidence_level`` every joint is tracked.
    """
    if not isinstance(body, dict):
        raise InputError(f"a body is {_type_name(body)}, expected an object", path, frame=frame)
    if "body_id" not in body:
        raise InputError("a body has no body_id", path, frame=frame)
    body_id = _integer(body["body_id"], "body_id", path, frame)
    if not 0 <= body_id < 2**63:
        raise InputError(f"body_id is {body_id}, expected 0 to 2^63 - 1", path, frame=frame)
    who = f"body {body_id}"
    if "joint_positions" not in body:
        raise InputError(f"{who} has no joint_positions", path, frame=frame)
    count = len(joint_names)
    positions_mm = _vectors(
        body["joint_positions"], count, 3, f"joint_positions of {who}", joint_names, path, frame
    )
    orientations = None
    if body.get("joint_orientations") is not None:
        orientations = _vectors(
            body["joint_orientations"],
            count,
            4,
            f"joint_orientations of {who}",
            joint_names,
            path,
            frame,
        )
    confidence = body.get("confidence_level")
    if confidence is None:
        states = np.full(count, STATE_TRACKED, dtype=np.uint8)
        return body_id, positions_mm, orientations, states, False
    if not isinstance(confidence, list) or len(confidence) != count:
        size = len(confidence) if isinstance(confidence, list) else _type_name(confidence)
        raise InputError(
            f"confidence_level of {who} has {size} entries, expected {count}", path, frame=frame
        )
    for j, level in enumerate(confidence):
        if type(level) is not int or not 0 <= level < len(CONFIDENCE_TO_STATE):
            raise InputError(
                f"confidence_level of {who}, joint {joint_names[j]}, is {level!r}: expected "
                "0 (none), 1 (low), 2 (medium) or 3 (high)",
                path,
                frame=frame,
            )
    return body_id, positions_mm, orientations, CONFIDENCE_TO_STATE[confidence], True
