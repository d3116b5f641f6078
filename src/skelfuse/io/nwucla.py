"""Northwestern-UCLA Multiview Action3D skeletons (the CTR-GCN preprocessed JSON release).

One JSON object per view of a performance::

    {"file_name": "a01_s01_e00_v01", "skeletons": [[[x, y, z], ...20 joints], ...T frames],
     "label": 1}

Joints are in the Kinect v1 ``NUI_SKELETON_POSITION_INDEX`` order (HipCenter … FootRight),
metres, already in the Kinect v2 camera convention (x to the sensor's left, y up, z out of
the lens): a person facing the camera has ``ShoulderLeft`` at smaller x than
``ShoulderRight``, as in the NTU RGB+D files. The release keeps one body per frame and no
tracking states or timestamps: every joint counts as tracked (state 2), the body has id 0,
and frame k is at k / 30 s (``timestamps_nominal``).

Zeros mark missing data: a frame whose 20 joints are all exactly ``(0, 0, 0)`` has no body,
and a single joint at exactly ``(0, 0, 0)`` — the sensor's own origin, where no joint can be —
is read as not tracked (state 0, NaN) so that it cannot pass for a measurement.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..model.recording import (
    NOMINAL_RATE_HZ,
    STATE_NOT_TRACKED,
    STATE_TRACKED,
    CameraStream,
    assign_slots,
)
from ..model.skeletons import KINECT_V1
from ._text import json_top_level_keys, load_json

__all__ = ["read", "sniff"]

logger = logging.getLogger(__name__)

FORMAT = "nw-ucla"

_N_JOINTS = KINECT_V1.n_joints
_BODY_ID = 0


def sniff(head: bytes, path: str) -> bool:
    """True when ``head`` (a file's first bytes) starts a JSON object with a ``skeletons`` key.

    Never raises.
    """
    keys = json_top_level_keys(head)
    return keys is not None and "skeletons" in keys


def read(path: str, name: str | None = None) -> list[CameraStream]:
    """Read one Northwestern-UCLA view as one camera.

    Returns
    -------
    A list of one :class:`~skelfuse.model.recording.CameraStream` on the Kinect v1 skeleton:
    ``positions`` ``(T, B, 20, 3)`` metres in the Kinect v2 camera frame (x left, y up,
    z forward), ``B`` 1 (0 if no frame holds a body), ``states`` ``(T, B, 20)`` 2 for every
    joint (0 for a joint at exactly the origin), ``body_ids`` 0 where the body is present and
    -1 in frames without one, ``timestamps`` ``k / 30`` s with ``timestamps_nominal=True``.
    ``metadata`` keeps ``file_name`` and ``label``.

    Raises :class:`InputError` naming the file and the 0-based frame (or JSON line).
    """
    document = load_json(path)
    if not isinstance(document, dict):
        raise InputError("expected a JSON object with a skeletons list", path)
    skeletons = document.get("skeletons")
    if not isinstance(skeletons, list):
        problem = "no skeletons" if skeletons is None else "skeletons is not a list"
        raise InputError(f"{problem}: expected [frames][20 joints][x, y, z]", path)
    for k, frame in enumerate(skeletons):
        _check_frame(frame, path, k)
    n_frames = len(skeletons)
    try:
        raw = np.array(skeletons, dtype=np.float64).reshape(n_frames, _N_JOINTS, 3)
    except OverflowError:  # an integer beyond float range
        raw = np.array([[[_float_or_inf(v) for v in joint] for joint in f] for f in skeletons])
        raw = raw.reshape(n_frames, _N_JOINTS, 3)
    bad = ~np.isfinite(raw)
    if bad.any():
        k, j, _ = (int(v) for v in np.argwhere(bad)[0])
        raise InputError(
            f"joint {KINECT_V1.joint_names[j]} is {json.dumps(skeletons[k][j])}: not finite "
            "numbers",
            path,
            frame=k,
        )

    zero_joint = (raw == 0).all(axis=-1)  # (T, 20)
    present = ~zero_joint.all(axis=-1)  # (T,)
    partly = zero_joint & present[:, None]
    if partly.any():
        logger.warning(
            "%s: %d joints at exactly (0, 0, 0) in %d frames read as not tracked",
            path,
            int(partly.sum()),
            int(partly.any(axis=1).sum()),
        )
    body_ids, _ = assign_slots([[_BODY_ID] if p else [] for p in present.tolist()])
    n_slots = body_ids.shape[1]
    positions = np.full((n_frames, n_slots, _N_JOINTS, 3), np.nan)
    states = np.zeros((n_frames, n_slots, _N_JOINTS), dtype=np.uint8)
    if n_slots:
        positions[present, 0] = np.where(zero_joint[present, :, None], np.nan, raw[present])
        states[present, 0] = np.where(zero_joint[present], STATE_NOT_TRACKED, STATE_TRACKED)

    metadata: dict[str, Any] = {"path": path}
    for key in ("file_name", "label"):
        if key in document:
            metadata[key] = document[key]
    stream = CameraStream(
        name=Path(path).stem if name is None else name,
        skeleton=KINECT_V1,
        timestamps=np.arange(n_frames) / NOMINAL_RATE_HZ,
        positions=positions,
        states=states,
        body_ids=body_ids,
        source_format=FORMAT,
        timestamps_nominal=True,
        metadata=metadata,
    )
    return [stream.validate(path)]


def _float_or_inf(value: float) -> float:
    try:
        return float(value)
    except OverflowError:
        return float("inf")


def _check_frame(frame: Any, path: str, k: int) -> None:
    """Raise :class:`InputError` unless ``frame`` is a list of 20 lists of 3 numbers."""
    if not isinstance(frame, list):
        raise InputError(
            f"frame is {json.dumps(frame)[:40]}, expected a list of {_N_JOINTS} joints",
            path,
            frame=k,
        )
    if len(frame) != _N_JOINTS:
        raise InputError(f"expected {_N_JOINTS} joints, got {len(frame)}", path, frame=k)
    for j, joint in enumerate(frame):
        if not (
            isinstance(joint, list)
            and len(joint) == 3
            and all(type(v) in (int, float) for v in joint)
        ):
            raise InputError(
                f"joint {KINECT_V1.joint_names[j]} is {json.dumps(joint)[:60]}, expected "
                "3 numbers (x, y, z)",
                path,
                frame=k,
            )
