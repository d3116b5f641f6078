"""``skelfuse node``: cameras published as live MoCap streams.

A node publishes one stream per camera (INTERFACES.md, "Camera stream"): replayed
recordings at their own pace, a simulated rig, or an Azure Kinect through its SDK. Each
sample is stamped with the node's clock at the frame's capture, less the sensor's known
latency (which the description states as ``compensated_lag``).

Replayed cameras keep their recorded timing relative to one another: the first frame of
any camera goes out at the start, every later frame ``(t - t_first) / speed`` seconds
after it, stamped with that scheduled instant (its capture time on the node's clock), not
with the moment the push happened (which a busy machine delays).
"""

from __future__ import annotations

import heapq
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.frames import CameraFrame
from ..model.recording import CameraStream, Recording
from .layout import describe, encode, parse_layout
from .transport import Transport

__all__ = ["NodeCamera", "Publisher", "replay", "replay_cameras"]

#: Bodies per stream when the recording holds fewer (what a Kinect v2 tracks).
MIN_SLOTS = 1
#: Ids on the wire stay below this (float32 holds whole numbers exactly up to 2**24).
MAX_WIRE_ID = 2**24 - 1


@dataclass
class NodeCamera:
    """One camera a node publishes.

    Attributes
    ----------
    name, source_id:
        Stream name and the device's stable id.
    skeleton:
        Its skeleton name.
    slots:
        Body slots per sample.
    rate:
        Nominal frames per second.
    lag:
        Seconds of sensor latency taken off each stamp.
    manufacturer, model:
        For the description.
    coordinates:
        The convention the stream's positions are written in.
    """

    name: str
    source_id: str
    skeleton: str
    slots: int
    rate: float
    lag: float = 0.0
    manufacturer: str = "skelfuse"
    model: str = "replay"
    coordinates: str = "kinect2-camera"


class Publisher:
    """The outlet of one :class:`NodeCamera`: frames in, stamped samples out, body ids
    mapped to small whole numbers (1, 2, ... in order of first appearance) that float32
    carries exactly and that never read as the wire's "empty slot" 0."""

    def __init__(self, transport: Transport, camera: NodeCamera) -> None:
        self.camera = camera
        description = describe(camera.skeleton, camera.slots, manufacturer=camera.manufacturer,
                               model=camera.model, coordinates=camera.coordinates,
                               lag=camera.lag)
        self.layout = parse_layout(description.xml(camera.name), description.channel_count,
                                   stream=camera.name)
        self._outlet = transport.outlet(camera.name, camera.source_id, description,
                                        camera.rate)
        self._ids: dict[int, int] = {}
        self.pushed = 0

    def push(self, frame: CameraFrame, captured: float) -> None:
        """Publish ``frame`` (positions Kinect v2 convention, metres) captured at node clock
        ``captured`` (seconds)."""
        ids = np.array([self._wire_id(int(b)) for b in frame.body_ids], dtype=np.int64)
        sample = encode(self.layout, CameraFrame(frame.positions, frame.states, ids))
        self._outlet.push(sample, captured - self.camera.lag)
        self.pushed += 1

    def _wire_id(self, body: int) -> int:
        if body < 0:
            return -1
        if body not in self._ids:
            self._ids[body] = len(self._ids) % MAX_WIRE_ID + 1
        return self._ids[body]

    def close(self) -> None:
        self._outlet.close()


def replay_cameras(recording: Recording, *, lag: float = 0.0, model: str = "replay"
                   ) -> list[NodeCamera]:
    """A :class:`NodeCamera` per camera of ``recording``, with as many slots as its
    busiest frame and its own frame rate."""
    cameras = []
    for stream in recording.streams():
        if not stream.has_positions:
            raise InputError(f"camera {stream.name!r} holds joint orientations only, no "
                             "positions", stream.metadata.get("path"))
        rate = stream.rate() if stream.n_frames > 1 else 30.0
        cameras.append(NodeCamera(stream.name, f"skelfuse:{stream.name}", stream.skeleton.name,
                                  max(MIN_SLOTS, stream.n_bodies),
                                  rate if math.isfinite(rate) and rate > 0 else 30.0, lag,
                                  model=model))
    return cameras


def _schedule(streams: Sequence[CameraStream], loop: bool
              ) -> Iterator[tuple[float, int, int]]:
    """``(recorded time, camera, frame)`` of every frame of every camera in time order;
    with ``loop`` forever, each pass one frame period after the last."""
    start = min(float(s.timestamps[0]) for s in streams if s.n_frames)
    end = max(float(s.timestamps[-1]) for s in streams if s.n_frames)
    periods = [np.median(np.diff(s.timestamps)) if s.n_frames > 1 else 1 / 30 for s in streams]
    span = end - start + float(min(periods))
    def frames(c: int, shift: float) -> Iterator[tuple[float, int, int]]:
        return ((float(t) + shift, c, i) for i, t in enumerate(streams[c].timestamps))

    shift = 0.0
    while True:
        merged = heapq.merge(*[frames(c, shift) for c in range(len(streams))])
        yield from ((t - start, c, i) for t, c, i in merged)
        if not loop:
            return
        shift += span


def replay(transport: Transport, recording: Recording, *, speed: float = 1.0,
           loop: bool = False, duration: float | None = None, lag: float = 0.0,
           model: str = "replay", stop: Callable[[], bool] | None = None,
           announce: Callable[[str], None] | None = None) -> int:
    """Publish every camera of ``recording`` and replay its frames at ``speed`` times
    their pace (``loop``: again and again), for at most ``duration`` seconds or until
    ``stop()`` says so. Returns the frames pushed."""
    if not math.isfinite(speed) or speed <= 0:
        raise InputError(f"--speed must be a positive number, got {speed!r}")
    streams = [s for s in recording.streams()]
    if not any(s.n_frames for s in streams):
        raise InputError("nothing to replay: the recording has no frames")
    cameras = replay_cameras(recording, lag=lag, model=model)
    publishers = [Publisher(transport, camera) for camera in cameras]
    announce = announce or (lambda text: print(text, file=sys.stderr, flush=True))
    for camera in cameras:
        announce(f"skelfuse node: publishing {camera.name!r} ({camera.skeleton}, "
                 f"{camera.slots} bodies, {camera.rate:.0f} Hz, source id "
                 f"{camera.source_id})")
    origin = transport.clock() + 0.05
    announce(f"skelfuse node: origin {origin:.6f} (node clock of the recording's first frame)")
    stop = stop or (lambda: False)
    try:
        for offset, c, i in _schedule(streams, loop):
            due = origin + offset / speed
            if duration is not None and due - origin > duration:
                break
            wait = due - transport.clock()
            if wait > 0:
                time.sleep(wait)
            if stop():
                break
            s = streams[c]
            publishers[c].push(CameraFrame(s.positions[i], s.states[i], s.body_ids[i]), due)
    finally:
        for publisher in publishers:
            publisher.close()
    return sum(p.pushed for p in publishers)
