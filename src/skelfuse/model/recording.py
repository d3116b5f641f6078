"""The data model: what one camera saw (:class:`CameraStream`) and a whole :class:`Recording`.

Array conventions (shared by every stage):

- ``timestamps``: ``(T,)`` float64 seconds on the camera's own clock, strictly increasing.
- ``positions``: ``(T, B, J, 3)`` float64 metres in the camera frame (Kinect v2 convention:
  +z out of the lens, +y up, +x to the sensor's left); NaN where a joint or body is absent.
- ``states``: ``(T, B, J)`` uint8 tracking states, 0 not tracked, 1 inferred, 2 tracked.
- ``body_ids``: ``(T, B)`` int64 body ids as the camera reported them, -1 for an empty slot.

``B`` is the number of body *slots*: the most bodies the camera reported in any frame. A body
keeps its slot from frame to frame while it is seen; a new body takes the lowest free slot
(:func:`assign_slots`).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from .skeletons import SkeletonDefinition, get_skeleton

__all__ = [
    "MAX_RANGE_M",
    "OUT_OF_RANGE",
    "STATE_INFERRED",
    "STATE_NOT_TRACKED",
    "STATE_TRACKED",
    "CameraStream",
    "PoseSequence",
    "Recording",
    "assign_slots",
    "beyond_range",
    "limit_range",
    "range_error",
]

logger = logging.getLogger(__name__)

STATE_NOT_TRACKED = 0
STATE_INFERRED = 1
STATE_TRACKED = 2

#: Frame rate assumed for formats that carry no timestamps (NTU RGB+D, Northwestern-UCLA).
NOMINAL_RATE_HZ = 30.0

#: No depth camera reports a joint this far away, metres (a Kinect v2 sees to 8 m, an Azure
#: Kinect to 5.5 m): a coordinate beyond it is a glitch or a unit mistake.
MAX_RANGE_M = 20.0
#: What to do with joints beyond the range: stop with an error naming the frame, or drop
#: them (as if the camera had not tracked them).
OUT_OF_RANGE = ("error", "drop")

#: Most bodies one camera may report at once. Trackers follow up to six people (Kinect v2,
#: Azure Kinect); the bound keeps a corrupt file from asking for a huge dense array.
MAX_BODY_SLOTS = 16


def assign_slots(
    ids_per_frame: Sequence[Sequence[int]], max_slots: int = MAX_BODY_SLOTS
) -> tuple[np.ndarray, list[list[int]]]:
    """Give every body a slot that it keeps while it is seen.

    Parameters
    ----------
    ids_per_frame:
        For each frame, the body ids in the order the source listed them (int64 range).
    max_slots:
        More bodies than this at once raises :class:`InputError` naming the frame.

    Returns
    -------
    body_ids:
        ``(T, B)`` int64, the id in each slot, -1 where a slot is empty.
    slots:
        For each frame, the slot of each listed body (same order as the input).
    """
    slot_of: dict[int, int] = {}
    slots: list[list[int]] = []
    n_slots = 0
    for t, ids in enumerate(ids_per_frame):
        if len(ids) > max_slots:
            raise InputError(
                f"{len(ids)} bodies at once; at most {max_slots} are expected "
                "(is the body column a body id?)", frame=t,
            )
        present = set(ids)
        # bodies that left free their slots
        slot_of = {b: s for b, s in slot_of.items() if b in present}
        used = set(slot_of.values())
        frame_slots = []
        for body in ids:
            if body not in slot_of:
                free = 0
                while free in used:
                    free += 1
                slot_of[body] = free
                used.add(free)
            frame_slots.append(slot_of[body])
        n_slots = max(n_slots, len(used) and max(used) + 1)
        slots.append(frame_slots)
    body_ids = np.full((len(slots), n_slots), -1, dtype=np.int64)
    for t, (ids, frame_slots) in enumerate(zip(ids_per_frame, slots, strict=True)):
        body_ids[t, frame_slots] = ids
    return body_ids, slots


@dataclass(eq=False)
class CameraStream:
    """Everything one camera reported, frame by frame.

    Attributes
    ----------
    name:
        Camera name (the input file's stem unless given as ``NAME=PATH``).
    skeleton:
        The skeleton definition its joints follow.
    timestamps:
        ``(T,)`` float64 seconds, strictly increasing, on the camera's own clock.
    positions:
        ``(T, B, J, 3)`` float64 metres in the camera frame; NaN where absent.
    states:
        ``(T, B, J)`` uint8 tracking states (0 not tracked, 1 inferred, 2 tracked).
    body_ids:
        ``(T, B)`` int64 camera body ids, -1 for an empty slot.
    orientations:
        Optional ``(T, B, J, 4)`` float64 joint orientation quaternions ``(w, x, y, z)`` as the
        source reported them; NaN where absent.
    source_format:
        Name of the format it was read from (``"ntu"``, ``"azure-json"``, …).
    timestamps_nominal:
        True when the source has no timestamps and ``timestamps`` are frame index / 30 Hz.
    metadata:
        Free-form JSON-serialisable extras (source path, label, per-body flags, …).
    """

    name: str
    skeleton: SkeletonDefinition
    timestamps: np.ndarray
    positions: np.ndarray
    states: np.ndarray
    body_ids: np.ndarray
    orientations: np.ndarray | None = None
    source_format: str = "unknown"
    timestamps_nominal: bool = False
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.skeleton = get_skeleton(self.skeleton)
        self.timestamps = np.ascontiguousarray(self.timestamps, dtype=np.float64)
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64)
        self.states = np.ascontiguousarray(self.states, dtype=np.uint8)
        self.body_ids = np.ascontiguousarray(self.body_ids, dtype=np.int64)
        if self.orientations is not None:
            self.orientations = np.ascontiguousarray(self.orientations, dtype=np.float64)
        self._check_shapes()

    def _check_shapes(self) -> None:
        n_frames = self.timestamps.shape[0] if self.timestamps.ndim == 1 else -1
        n_joints = self.skeleton.n_joints
        if self.timestamps.ndim != 1:
            raise ValueError(f"timestamps: expected (T,), got {self.timestamps.shape}")
        if self.body_ids.ndim != 2 or self.body_ids.shape[0] != n_frames:
            raise ValueError(f"body_ids: expected ({n_frames}, B), got {self.body_ids.shape}")
        n_bodies = self.body_ids.shape[1]
        expected = (n_frames, n_bodies, n_joints, 3)
        if self.positions.shape != expected:
            raise ValueError(f"positions: expected {expected}, got {self.positions.shape}")
        if self.states.shape != expected[:3]:
            raise ValueError(f"states: expected {expected[:3]}, got {self.states.shape}")
        if self.orientations is not None and self.orientations.shape != (*expected[:3], 4):
            raise ValueError(
                f"orientations: expected {(*expected[:3], 4)}, got {self.orientations.shape}"
            )

    # ----- shape helpers ----------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return int(self.timestamps.shape[0])

    @property
    def n_bodies(self) -> int:
        """Number of body slots ``B``."""
        return int(self.body_ids.shape[1])

    @property
    def n_joints(self) -> int:
        return self.skeleton.n_joints

    @property
    def present(self) -> np.ndarray:
        """``(T, B)`` bool: slot holds a body in that frame."""
        return self.body_ids >= 0

    @property
    def has_positions(self) -> bool:
        """False for a stream that carries only orientations (a camera that saw nobody
        still has positions, none of them known)."""
        return (self.orientations is None or bool(np.isfinite(self.positions).any())
                or self.n_frames == 0)

    # ----- checks -----------------------------------------------------------------------
    def validate(self, path: str | None = None) -> CameraStream:
        """Check the contents a reader produced; raise :class:`InputError` naming ``path``.

        Timestamps must be finite and strictly increasing, states in {0, 1, 2}, positions of
        a present body finite wherever its joint is tracked or inferred, empty slots empty.
        Returns ``self`` so a reader can ``return stream.validate(path)``.
        """
        where = path if path is not None else self.metadata.get("path", self.name)
        if self.n_frames == 0:
            raise InputError("no frames: the recording is empty", where)
        bad_time = np.flatnonzero(~np.isfinite(self.timestamps))
        if bad_time.size:
            raise InputError("timestamp is not a finite number", where, frame=int(bad_time[0]))
        with np.errstate(over="ignore", invalid="ignore"):
            steps = np.diff(self.timestamps)
        if steps.size and (steps <= 0).any():
            k = int(np.flatnonzero(steps <= 0)[0]) + 1
            kind = "duplicate" if steps[k - 1] == 0 else "non-monotonic"
            raise InputError(
                f"{kind} timestamp {float(self.timestamps[k])!r} s after "
                f"{float(self.timestamps[k - 1])!r} s",
                where,
                frame=k,
            )
        if (self.states > STATE_TRACKED).any():
            t = int(np.argwhere(self.states > STATE_TRACKED)[0][0])
            raise InputError("tracking state outside 0, 1, 2", where, frame=t)
        seen = self.states > STATE_NOT_TRACKED
        p = self.positions
        # one pass instead of isfinite(...).all(axis=-1): x * 0 is NaN exactly when x is
        # NaN or infinite, and a NaN in any axis survives the sum
        with np.errstate(invalid="ignore"):
            finite = ~np.isnan(p[..., 0] * 0.0 + p[..., 1] * 0.0 + p[..., 2] * 0.0)
        if self.has_positions and (seen & ~finite).any():
            t, b, j = (int(v) for v in np.argwhere(seen & ~finite)[0])
            raise InputError(
                f"joint {self.skeleton.joint_names[j]} of body slot {b} is tracked or inferred "
                "but its position is not a finite number",
                where,
                frame=t,
            )
        empty = ~self.present
        if (seen & empty[..., None]).any():
            t = int(np.argwhere(seen & empty[..., None])[0][0])
            raise InputError("an empty body slot has tracked joints", where, frame=t)
        return self

    # ----- summaries --------------------------------------------------------------------
    def bodies_per_frame(self) -> np.ndarray:
        """``(T,)`` int: how many bodies the camera reported in each frame."""
        return self.present.sum(axis=1)

    def state_shares(self) -> dict[str, float]:
        """Share of tracked / inferred / not-tracked joints over all present bodies."""
        states = self.states[self.present]
        total = states.size
        if total == 0:
            return {"tracked": 0.0, "inferred": 0.0, "not_tracked": 0.0}
        return {
            "tracked": float((states == STATE_TRACKED).sum() / total),
            "inferred": float((states == STATE_INFERRED).sum() / total),
            "not_tracked": float((states == STATE_NOT_TRACKED).sum() / total),
        }

    def duration(self) -> float:
        """Seconds from the first to the last frame plus one median frame period."""
        if self.n_frames < 2:
            return 0.0
        return float(self.timestamps[-1] - self.timestamps[0] + np.median(np.diff(self.timestamps)))

    def rate(self) -> float:
        """Frames per second from the median frame period (NaN for one frame)."""
        if self.n_frames < 2:
            return float("nan")
        return float(1.0 / np.median(np.diff(self.timestamps)))

    def renamed(self, name: str) -> CameraStream:
        """The same stream under another camera name (arrays shared, not copied)."""
        return CameraStream(
            name=name,
            skeleton=self.skeleton,
            timestamps=self.timestamps,
            positions=self.positions,
            states=self.states,
            body_ids=self.body_ids,
            orientations=self.orientations,
            source_format=self.source_format,
            timestamps_nominal=self.timestamps_nominal,
            metadata=dict(self.metadata),
        )

    def equals(self, other: CameraStream, *, orientations: bool = True) -> bool:
        """True when every array and field is identical (NaN equal to NaN).

        ``orientations=False`` leaves orientations out (formats such as CSV do not carry them).
        """
        same_orientations = not orientations or (
            self.orientations is None and other.orientations is None
        ) or (
            self.orientations is not None
            and other.orientations is not None
            and np.array_equal(self.orientations, other.orientations, equal_nan=True)
        )
        return (
            self.name == other.name
            and self.skeleton.name == other.skeleton.name
            and np.array_equal(self.timestamps, other.timestamps)
            and np.array_equal(self.positions, other.positions, equal_nan=True)
            and np.array_equal(self.states, other.states)
            and np.array_equal(self.body_ids, other.body_ids)
            and same_orientations
        )


@dataclass(eq=False)
class PoseSequence:
    """Skeletons of people over time in the world frame: ground truth, or a fused estimate.

    Attributes
    ----------
    timestamps:
        ``(T,)`` float64 seconds on the world clock.
    positions:
        ``(T, P, J, 3)`` float64 metres, world frame; NaN where a person is absent.
    person_ids:
        ``(P,)`` int64 person ids, stable over the recording.
    skeleton:
        The skeleton definition of the joints.
    """

    timestamps: np.ndarray
    positions: np.ndarray
    person_ids: np.ndarray
    skeleton: SkeletonDefinition

    def __post_init__(self) -> None:
        self.skeleton = get_skeleton(self.skeleton)
        self.timestamps = np.ascontiguousarray(self.timestamps, dtype=np.float64)
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64)
        self.person_ids = np.ascontiguousarray(self.person_ids, dtype=np.int64)
        expected = (self.timestamps.shape[0], self.person_ids.shape[0], self.skeleton.n_joints, 3)
        if self.positions.shape != expected:
            raise ValueError(f"pose positions: expected {expected}, got {self.positions.shape}")


@dataclass(eq=False)
class Recording:
    """Cameras, the skeleton they are fused into, and optionally calibration and ground truth.

    Attributes
    ----------
    cameras:
        Camera streams by name, in input order.
    calibration:
        Optional :class:`~skelfuse.model.calibration.Calibration`.
    truth:
        Optional ground truth as a :class:`PoseSequence` (simulated recordings carry it).
    metadata:
        Free-form JSON-serialisable extras.
    """

    cameras: dict[str, CameraStream]
    calibration: Any = None
    truth: PoseSequence | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_streams(cls, streams: Iterable[CameraStream], **kwargs: Any) -> Recording:
        """Build a recording from streams; camera names must be unique."""
        cameras: dict[str, CameraStream] = {}
        for stream in streams:
            if stream.name in cameras:
                where = stream.metadata.get("path")
                raise InputError(
                    f"two cameras are both called {stream.name!r}; name them as NAME=PATH",
                    where,
                )
            cameras[stream.name] = stream
        return cls(cameras=cameras, **kwargs)

    @property
    def camera_names(self) -> list[str]:
        return list(self.cameras)

    def streams(self) -> list[CameraStream]:
        return list(self.cameras.values())

    def equals(self, other: Recording, *, orientations: bool = True) -> bool:
        """True when both hold identical cameras (names, order and arrays)."""
        return list(self.cameras) == list(other.cameras) and all(
            a.equals(b, orientations=orientations)
            for a, b in zip(self.streams(), other.streams(), strict=True)
        )



def beyond_range(positions: np.ndarray, states: np.ndarray, max_range: float) -> np.ndarray:
    """``(...)`` bool: tracked or inferred joints (``states`` ``(...)``) whose position
    ``(..., 3)`` lies beyond ``max_range`` metres of the camera on some axis."""
    with np.errstate(invalid="ignore"):
        beyond = (np.abs(positions) > max_range).any(axis=-1)
    return beyond & (states > STATE_NOT_TRACKED)


def range_error(joint: str, body: str, value: float, max_range: float, path: str | None,
                frame: int) -> InputError:
    """The error for a joint beyond the range (see :func:`limit_range`)."""
    return InputError(
        f"joint {joint} of {body} is {value:.4g} m from the camera, beyond the {max_range:g} m "
        "any depth camera sees (a glitch or a unit mistake); fix the file, or leave such "
        "joints out with --out-of-range drop", path, frame=frame)


def limit_range(stream: CameraStream, max_range: float = MAX_RANGE_M, policy: str = "error",
                path: str | None = None) -> CameraStream:
    """Check that every joint ``stream`` tracks or infers lies within ``max_range`` metres
    of the camera on each axis.

    ``policy`` ``"error"`` raises :class:`InputError` naming ``path``, the frame, the joint
    and its value; ``"drop"`` returns the stream with those joints not tracked (NaN), its
    other joints untouched, and logs how many went. Either way nothing beyond the range
    reaches a later stage, where one joint at 1e308 m would empty frames or start a person
    where nobody is.
    """
    if policy not in OUT_OF_RANGE:
        raise InputError(f"--out-of-range must be {' or '.join(OUT_OF_RANGE)}, got {policy!r}")
    beyond = beyond_range(stream.positions, stream.states, max_range)
    if not beyond.any():
        return stream
    t, b, j = (int(v) for v in np.argwhere(beyond)[0])
    where = path if path is not None else stream.metadata.get("path", stream.name)
    if policy == "error":
        raise range_error(stream.skeleton.joint_names[j], f"body {int(stream.body_ids[t, b])}",
                          float(np.abs(stream.positions[t, b, j]).max()), max_range, where, t)
    positions = stream.positions.copy()
    states = stream.states.copy()
    positions[beyond] = np.nan
    states[beyond] = STATE_NOT_TRACKED
    logger.warning("%s: left out %d joint report(s) beyond %g m of the camera (the first in "
                   "frame %d)", where, int(beyond.sum()), max_range, t)
    return CameraStream(
        name=stream.name, skeleton=stream.skeleton, timestamps=stream.timestamps,
        positions=positions, states=states, body_ids=stream.body_ids,
        orientations=stream.orientations, source_format=stream.source_format,
        timestamps_nominal=stream.timestamps_nominal, metadata=dict(stream.metadata))
