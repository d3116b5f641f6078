"""A camera stream's channel layout: read from its description, written for a camera.

A MoCap stream (INTERFACES.md, "Camera stream") is a flat vector of ``float32`` channels per
sample. Each channel's ``type`` (``PositionX``/``Y``/``Z``, ``Confidence``, ``BodyId``),
``marker`` (the joint), ``object`` (the body slot) and ``unit`` say what it holds, in any
order, so a stream written by another program is read the same way. :func:`parse_layout`
turns a description into index arrays once; :func:`decode` then turns a block of samples
into tracking arrays with a few fancy-indexing operations, and :func:`encode` does the
opposite for a node. Positions come out in metres in skelfuse's camera convention (Kinect
v2: x to the sensor's left, y up, z forward) whatever units and convention the stream
declares.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..errors import InputError
from ..model.frames import CameraFrame
from ..model.skeletons import SkeletonDefinition, get_skeleton, skeleton_for_joint_names

__all__ = ["COORDINATES", "UNITS", "Description", "StreamLayout", "decode", "describe",
           "encode", "parse_layout"]

#: Metres per unit of a position channel.
UNITS = {"meters": 1.0, "metres": 1.0, "m": 1.0, "millimeters": 1e-3, "millimetres": 1e-3,
         "mm": 1e-3, "centimeters": 1e-2, "centimetres": 1e-2, "cm": 1e-2}
#: Sign of each axis that takes a declared camera convention to Kinect v2's.
COORDINATES = {"kinect2-camera": (1.0, 1.0, 1.0), "kinect1-camera": (1.0, 1.0, 1.0),
               "azure-camera": (-1.0, -1.0, 1.0), "world": (1.0, 1.0, 1.0)}
#: Stream skeleton names (``desc/acquisition/skeleton``) and the built-in skeletons.
SKELETON_NAMES = {"kinect1": "kinect_v1", "kinect2": "kinect_v2", "azure": "azure_kinect"}
_AXES = {"positionx": 0, "positiony": 1, "positionz": 2}
#: A confidence below the first is not tracked (0), below the second inferred (1).
CONFIDENCE_CUTS = (0.25, 0.75)


@dataclass(frozen=True, eq=False)
class StreamLayout:
    """Where each value of a camera's sample lives.

    Attributes
    ----------
    skeleton:
        The skeleton the stream's joints belong to (its joints not in the stream stay
        untracked).
    channels:
        Channels per sample, C.
    slots:
        Body slot names, in slot order (``("body0", "body1")``; ``("",)`` for a single body).
    position:
        ``(S, J, 3)`` int64 channel of each slot's joint coordinate, -1 where absent.
    scale:
        ``(S, J, 3)`` float64 metres per stream unit times the axis sign that takes the
        stream's convention to Kinect v2's.
    confidence:
        ``(S, J)`` int64 channel of each joint's confidence, -1 where absent (a joint whose
        position is finite is then tracked).
    body_id:
        ``(S,)`` int64 channel of each slot's body id, -1 where absent (the slot index
        is the id then).
    metadata:
        ``desc/acquisition`` as read (``manufacturer``, ``model``, ``coordinates``,
        ``compensated_lag``...).
    """

    skeleton: SkeletonDefinition
    channels: int
    slots: tuple[str, ...]
    position: np.ndarray
    scale: np.ndarray
    confidence: np.ndarray
    body_id: np.ndarray
    metadata: dict

    @property
    def n_slots(self) -> int:
        return len(self.slots)

    @cached_property
    def all_confidence(self) -> bool:
        """Every joint of every slot has a confidence channel (the fast path of decode)."""
        return bool((self.confidence >= 0).all())

    @cached_property
    def all_ids(self) -> bool:
        """Every slot has a body id channel."""
        return bool((self.body_id >= 0).all())

    @property
    def lag(self) -> float:
        """Seconds the node already took off its timestamps for the sensor's latency
        (0 when it does not say)."""
        try:
            value = float(self.metadata.get("compensated_lag", 0.0))
        except ValueError:
            return 0.0
        return value if math.isfinite(value) else 0.0


def parse_layout(xml: str, channels: int, *, stream: str) -> StreamLayout:
    """The layout a stream's full description (``StreamInfo.as_xml()``) declares.

    ``channels`` is the stream's channel count; ``stream`` names it in errors. Raises
    :class:`InputError` (one line, naming the stream) for a description skelfuse cannot
    read: no ``desc/channels``, a count that disagrees, an unknown channel type, joint or
    unit, or a joint without all three coordinates.
    """
    def fail(problem: str) -> InputError:
        return InputError(f"stream {stream!r}: {problem}")

    try:
        root = ElementTree.fromstring(xml)
    except ElementTree.ParseError as error:
        raise fail(f"its description is not XML ({error})") from None
    desc = root.find("desc")
    listed = [] if desc is None else desc.findall("channels/channel")
    if not listed:
        raise fail("no channel description (desc/channels/channel): not a described "
                   "MoCap stream")
    if len(listed) != channels:
        raise fail(f"describes {len(listed)} channels but carries {channels}")
    acquisition = {child.tag: (child.text or "").strip()
                   for child in (desc.find("acquisition") or [])}
    entries = [{tag: (ch.findtext(tag) or "").strip()
                for tag in ("type", "marker", "object", "unit", "label")} for ch in listed]
    skeleton = _skeleton(acquisition.get("skeleton", ""), entries, fail)
    signs = _signs(acquisition.get("coordinates", ""), fail)
    slots = tuple(dict.fromkeys(e["object"] for e in entries))
    slot_of = {name: k for k, name in enumerate(slots)}
    shape = (len(slots), skeleton.n_joints)
    position = np.full((*shape, 3), -1, np.int64)
    scale = np.zeros((*shape, 3))
    confidence = np.full(shape, -1, np.int64)
    body_id = np.full(len(slots), -1, np.int64)
    for c, entry in enumerate(entries):
        kind, s = entry["type"].lower(), slot_of[entry["object"]]
        if kind == "bodyid":
            body_id[s] = c
            continue
        if kind not in (*_AXES, "confidence"):
            raise fail(f"channel {c} has type {entry['type']!r} (expected PositionX, "
                       "PositionY, PositionZ, Confidence or BodyId)")
        marker = entry["marker"] or entry["label"]
        if not skeleton.has_joint(marker):
            raise fail(f"channel {c}: unknown joint {marker!r} (not a {skeleton.title} joint)")
        j = skeleton.index(marker)
        if kind == "confidence":
            confidence[s, j] = c
            continue
        unit = entry["unit"].lower() or "meters"
        if unit not in UNITS:
            raise fail(f"channel {c}: unknown unit {entry['unit']!r} (expected meters, "
                       "millimeters or centimeters)")
        axis = _AXES[kind]
        position[s, j, axis] = c
        scale[s, j, axis] = UNITS[unit] * signs[axis]
    partial = ((position >= 0).any(axis=2) & (position < 0).any(axis=2))
    if partial.any():
        s, j = np.argwhere(partial)[0]
        raise fail(f"joint {skeleton.joint_names[j]!r} of slot {slots[s] or 0} lacks a "
                   "coordinate channel")
    if not (position >= 0).any():
        raise fail("no position channels")
    return StreamLayout(skeleton, channels, slots, position, scale, confidence, body_id,
                        acquisition)


def _skeleton(declared: str, entries: list[dict], fail) -> SkeletonDefinition:
    if declared:
        try:
            return get_skeleton(SKELETON_NAMES.get(declared.lower(), declared))
        except InputError:
            raise fail(f"unknown skeleton {declared!r} (expected kinect1, kinect2 or "
                       "azure)") from None
    markers = sorted({e["marker"] or e["label"] for e in entries
                      if e["type"].lower() not in ("bodyid", "")})
    try:
        return skeleton_for_joint_names(markers)
    except InputError as error:
        raise fail(error.message) from None


def _signs(declared: str, fail) -> tuple[float, float, float]:
    if not declared:
        return COORDINATES["kinect2-camera"]
    try:
        return COORDINATES[declared.lower()]
    except KeyError:
        raise fail(f"unknown coordinates {declared!r} (expected "
                   f"{', '.join(COORDINATES)})") from None


def decode(layout: StreamLayout, samples: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Tracking arrays of a block of samples.

    ``samples`` is ``(n, C)`` (float32 or float64). Returns ``positions`` ``(n, S, J, 3)``
    float64 metres in the Kinect v2 camera convention (NaN where absent), ``states``
    ``(n, S, J)`` uint8, ``body_ids`` ``(n, S)`` int64 (-1 for an empty slot) and
    ``bad`` ``(n,)`` int64: how many of each sample's values were not finite where a
    number was due (infinities anywhere; NaN in one coordinate of an otherwise present
    joint, or in a confidence), each such joint left untracked.
    """
    values = np.asarray(samples, dtype=np.float64).reshape(-1, layout.channels)
    n = len(values)
    padded = np.empty((n, layout.channels + 1))  # the last column, NaN, is index -1
    padded[:, :-1] = values
    padded[:, -1] = np.nan
    positions = padded[:, layout.position]  # (n, S, J, 3)
    positions *= layout.scale
    missing = np.isnan(positions).sum(axis=3, dtype=np.int8)  # coordinates missing per joint
    present = missing == 0
    bad = np.zeros(n, np.int64)
    if missing.sum() != 3 * np.count_nonzero(missing):  # a joint lacks one or two: bad
        bad += (missing % 3 != 0).sum(axis=(1, 2))
    if np.isinf(values).any():  # rare: the slow path
        bad += np.isinf(values).sum(axis=1)
        present &= np.isfinite(positions).all(axis=3)
    confidence = padded[:, layout.confidence]  # (n, S, J), NaN where not a channel
    states = (confidence >= CONFIDENCE_CUTS[0]).view(np.uint8) \
        + (confidence >= CONFIDENCE_CUTS[1]).view(np.uint8)
    if not layout.all_confidence:
        states = np.where(layout.confidence >= 0, states, np.uint8(2))
    unknown = np.isnan(confidence) & present  # a present joint whose confidence is NaN
    if not layout.all_confidence:
        unknown &= layout.confidence >= 0
    if unknown.any():
        bad += unknown.sum(axis=(1, 2))
        present &= ~unknown
    ids = padded[:, layout.body_id]  # (n, S)
    if not layout.all_ids:
        ids = np.where(layout.body_id >= 0, ids, np.arange(layout.n_slots, dtype=np.float64) + 1)
    empty = ~present.any(axis=2) | ~(np.abs(ids) > 0) | np.isinf(ids)  # NaN or 0: empty
    if empty.any():
        present &= ~empty[:, :, None]
        ids = np.where(empty, -1.0, ids)
    states[~present] = 0
    positions[~present] = np.nan
    return positions, states, ids.astype(np.int64), bad


# ----- writing a description (the node's side) -----------------------------------------

@dataclass(frozen=True)
class Description:
    """What a node declares about its stream: the channels, in order, and the
    acquisition facts.

    Attributes
    ----------
    channels:
        One dict per channel: ``type``, ``marker``, ``object``, ``unit``, ``label``.
    acquisition:
        ``manufacturer``, ``model``, ``skeleton``, ``coordinates``, ``compensated_lag``.
    """

    channels: tuple[dict, ...]
    acquisition: dict

    @property
    def channel_count(self) -> int:
        return len(self.channels)

    def layout(self, name: str = "camera") -> StreamLayout:
        """The layout a reader makes of this description (what :func:`encode` needs)."""
        return parse_layout(self.xml(name), self.channel_count, stream=name)

    def xml(self, name: str = "camera", rate: float = 30.0, source_id: str = "") -> str:
        """The full stream description as liblsl shows it (for tests and other
        transports)."""
        root = ElementTree.Element("info")
        for tag, text in (("name", name), ("type", "MoCap"),
                          ("channel_count", str(self.channel_count)),
                          ("channel_format", "float32"), ("source_id", source_id),
                          ("nominal_srate", repr(float(rate)))):
            ElementTree.SubElement(root, tag).text = text
        desc = ElementTree.SubElement(root, "desc")
        channels = ElementTree.SubElement(desc, "channels")
        for entry in self.channels:
            channel = ElementTree.SubElement(channels, "channel")
            for tag, text in entry.items():
                ElementTree.SubElement(channel, tag).text = text
        acquisition = ElementTree.SubElement(desc, "acquisition")
        for tag, text in self.acquisition.items():
            ElementTree.SubElement(acquisition, tag).text = text
        return ElementTree.tostring(root, encoding="unicode")


def describe(skeleton: SkeletonDefinition | str, slots: int, *, manufacturer: str = "skelfuse",
             model: str = "", coordinates: str = "kinect2-camera", lag: float = 0.0
             ) -> Description:
    """The channels of a camera tracking up to ``slots`` bodies of ``skeleton``: per slot
    ``BodyId``, then per joint X, Y, Z (metres) and its confidence. Positions are written in
    ``coordinates`` (the frames :func:`encode` is given are Kinect v2 convention)."""
    skeleton = get_skeleton(skeleton)
    if coordinates not in COORDINATES:
        raise InputError(f"unknown coordinates {coordinates!r}")
    reverse = {v: k for k, v in SKELETON_NAMES.items()}
    channels = []
    for s in range(slots):
        slot = f"body{s}"
        channels.append({"type": "BodyId", "object": slot, "label": f"{slot}_id"})
        for joint in skeleton.joint_names:
            for axis in "XYZ":
                channels.append({"type": f"Position{axis}", "marker": joint, "object": slot,
                                 "unit": "meters", "label": f"{slot}_{joint}_{axis}"})
            channels.append({"type": "Confidence", "marker": joint, "object": slot,
                             "unit": "normalized", "label": f"{slot}_{joint}_conf"})
    acquisition = {"manufacturer": manufacturer, "model": model,
                   "skeleton": reverse.get(skeleton.name, skeleton.name),
                   "coordinates": coordinates, "compensated_lag": repr(float(lag))}
    return Description(tuple(channels), acquisition)


def encode(layout: StreamLayout, frame: CameraFrame) -> np.ndarray:
    """One sample (``(C,)`` float32) of ``frame`` (positions Kinect v2 convention, metres)
    under ``layout``: the inverse of :func:`decode` for the slots and joints it has. On the
    wire a body id of 0 means an empty slot, so the ids must be 1 or more (and below 2**24,
    which float32 holds exactly); an empty slot (id -1) is written 0."""
    sample = np.full(layout.channels + 1, np.nan)  # the last element absorbs index -1
    slots = min(layout.n_slots, len(frame.body_ids))
    positions = np.asarray(frame.positions, dtype=np.float64)[:slots]
    states = np.asarray(frame.states)[:slots]
    joints = min(positions.shape[1], layout.skeleton.n_joints)
    index = layout.position[:slots, :joints]
    with np.errstate(invalid="ignore", divide="ignore"):
        sample[index] = positions[:, :joints] / layout.scale[:slots, :joints]
    confidence = np.choose(np.minimum(states[:, :joints], 2), (0.0, 0.5, 1.0))
    sample[layout.confidence[:slots, :joints]] = confidence
    ids = np.asarray(frame.body_ids)[:slots]
    sample[layout.body_id[:slots]] = np.where(ids > 0, ids, 0)
    untracked = states[:, :joints] == 0
    sample[index[untracked]] = np.nan
    return sample[:-1].astype(np.float32)
