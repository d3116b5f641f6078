"""Framesets: each output tick's frame of every camera, as arrays a chunk of ticks at a time.

:func:`frames_for_ticks` is the offline sync stage: for the ticks of
:func:`~skelfuse.sync.grid.tick_grid`, each camera's frame picked by
:func:`~skelfuse.sync.match.match_frames` (nearest within the tolerance, ties to the earlier),
read from disk only where a tick needs it. :func:`frames_from_frameset` turns one live
frameset (what :class:`~skelfuse.sync.synchroniser.Synchroniser` emits) into the same arrays
for one tick, so the stages after sync see live and offline input in one form.

Shapes: ``K`` ticks; camera ``c`` has ``B_c`` body slots and ``J_c`` joints of its own
skeleton. Positions are metres in the camera's own frame; times seconds, world clock.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.calibration import Calibration
from ..model.frames import CameraFrame
from ..model.recording import Recording
from ..model.skeletons import SkeletonDefinition
from .grid import tick_grid
from .match import default_tolerance, match_frames

__all__ = ["RawFrames", "frames_for_ticks", "frames_from_frameset", "frames_from_recording"]


@dataclass
class RawFrames:
    """Framesets for ``K`` ticks, still in each camera's frame and skeleton.

    ``tick_times`` is ``(K,)`` seconds, world clock; ``positions[c]`` is
    ``(K, B_c, J_c, 3)`` metres in camera ``c``'s frame, ``states[c]`` ``(K, B_c, J_c)``
    uint8, ``body_ids[c]`` ``(K, B_c)`` int64; a camera with no frame at a tick has its
    slots empty there (NaN, 0, -1).
    """

    tick_times: np.ndarray
    cameras: list[str]
    skeletons: list[SkeletonDefinition]
    positions: list[np.ndarray]
    states: list[np.ndarray]
    body_ids: list[np.ndarray]


def frames_for_ticks(streams: Sequence, ticks: np.ndarray, offsets: Sequence[float],
                     tolerances: Sequence[float] | None = None) -> RawFrames:
    """The frameset of each tick in ``ticks`` (the sync stage), reading from each camera
    only the frames those ticks need.

    Parameters
    ----------
    streams:
        :class:`~skelfuse.io.source.StreamSource` objects.
    ticks:
        ``(K,)`` seconds, world clock (a chunk of :func:`~skelfuse.sync.grid.tick_grid`).
    offsets:
        Each camera's clock offset, seconds added to its timestamps (the calibration's
        ``time_offset``).
    tolerances:
        Each camera's matching tolerance, seconds; default half its median frame period
        over the whole stream (:func:`~skelfuse.sync.match.default_tolerance`).

    Each tick takes each camera's frame chosen by :func:`~skelfuse.sync.match.match_frames`;
    a camera with none contributes nothing at that tick. The same ticks give the same
    framesets however the recording is cut into calls.
    """
    if tolerances is None:
        tolerances = [default_tolerance(s.timestamps) for s in streams]
    positions, states, ids = [], [], []
    for stream, offset, tolerance in zip(streams, offsets, tolerances, strict=True):
        index = match_frames(stream.timestamps, ticks, offset, tolerance)
        have = index >= 0
        slots, joints = stream.body_ids.shape[1], stream.n_joints
        if not have.any():
            positions.append(np.full((ticks.size, slots, joints, 3), np.nan))
            states.append(np.zeros((ticks.size, slots, joints), np.uint8))
            ids.append(np.full((ticks.size, slots), -1, np.int64))
            continue
        first, last = int(index[have].min()), int(index[have].max()) + 1
        frames = stream.frames(first, last)
        take = np.where(have, index - first, 0)
        p = frames.positions[take]
        s = frames.states[take]
        b = frames.body_ids[take]
        p[~have] = np.nan
        s[~have] = 0
        b[~have] = -1
        positions.append(p)
        states.append(s)
        ids.append(b)
    return RawFrames(np.asarray(ticks, np.float64), [s.name for s in streams],
                     [s.skeleton for s in streams], positions, states, ids)


def frames_from_recording(
    recording: Recording, calibration: Calibration, rate: float = 0.0
) -> RawFrames:
    """Group a whole recording into one frameset per output tick (see
    :func:`frames_for_ticks` and :func:`~skelfuse.sync.grid.tick_grid`; ``rate`` in Hz, 0
    for the fastest camera's)."""
    from ..io.source import StreamSource

    streams = [StreamSource.from_stream(s) for s in recording.streams()]
    offsets = [calibration.camera(s.name).time_offset for s in streams]
    return frames_for_ticks(streams, tick_grid(streams, offsets, rate), offsets)


def frames_from_frameset(
    time: float, frameset: Mapping[str, CameraFrame | None], cameras: Sequence[str],
    skeletons: Sequence[SkeletonDefinition],
) -> RawFrames:
    """One live frameset (camera name -> its frame, or None) at ``time`` (seconds, world
    clock) as ``K = 1`` raw frames; a frame's positions must be ``(B, J_c, 3)``."""
    positions, states, ids = [], [], []
    for name, skeleton in zip(cameras, skeletons, strict=True):
        frame = frameset.get(name)
        if frame is None:
            positions.append(np.full((1, 0, skeleton.n_joints, 3), np.nan))
            states.append(np.zeros((1, 0, skeleton.n_joints), np.uint8))
            ids.append(np.full((1, 0), -1, np.int64))
            continue
        p = np.asarray(frame.positions, dtype=np.float64)
        if p.ndim != 3 or p.shape[1:] != (skeleton.n_joints, 3):
            raise InputError(f"camera {name!r}: expected positions (B, {skeleton.n_joints}, 3), "
                             f"got {p.shape}")
        positions.append(p[None])
        states.append(np.asarray(frame.states, dtype=np.uint8)[None])
        ids.append(np.asarray(frame.body_ids, dtype=np.int64)[None])
    return RawFrames(np.array([float(time)]), list(cameras), list(skeletons), positions,
                     states, ids)
