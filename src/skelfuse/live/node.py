"""``skelfuse node``: cameras published as live MoCap streams.

A node publishes one stream per camera (INTERFACES.md, "Camera stream"): replayed
recordings at their own pace, a simulated rig, or an Azure Kinect through its SDK. Each
sample is stamped with the node's clock at the frame's capture, less the sensor's known
latency (which the description states as ``compensated_lag``).

Replayed cameras keep their recorded timing: each frame goes out when it was captured (its
timestamp on the world clock of the recording's calibration, where it has one) at ``speed``
times the recorded pace, stamped with that scheduled instant on the node's clock (its
capture time), not with the moment the push happened (which a busy machine delays). Looped
replays are anchored to the node's clock, so separate node processes replaying cameras of
one recording stay in step (see :func:`replay`).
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
from .layout import describe, encode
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
        self.layout = description.layout(camera.name)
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


def _schedule(streams: Sequence[CameraStream], offsets: Sequence[float], loop: bool
              ) -> tuple[float, Iterator[tuple[float, int, int]]]:
    """When each frame was captured: the span of one pass (seconds: the recording's first
    capture to its last, plus one frame period) and ``(seconds since the first capture,
    camera, frame)`` of every frame of every camera in capture order; with ``loop``
    forever, pass after pass. A camera's capture times are its timestamps plus its clock
    offset (``offsets``, seconds: the recording's calibration), the world clock."""
    start = min(float(s.timestamps[0]) + o for s, o in zip(streams, offsets, strict=True)
                if s.n_frames)
    end = max(float(s.timestamps[-1]) + o for s, o in zip(streams, offsets, strict=True)
              if s.n_frames)
    periods = [np.median(np.diff(s.timestamps)) if s.n_frames > 1 else 1 / 30 for s in streams]
    span = end - start + float(min(periods))

    def frames(c: int, shift: float) -> Iterator[tuple[float, int, int]]:
        first = offsets[c] - start + shift
        return ((float(t) + first, c, i) for i, t in enumerate(streams[c].timestamps))

    def passes() -> Iterator[tuple[float, int, int]]:
        shift = 0.0
        while True:
            yield from heapq.merge(*[frames(c, shift) for c in range(len(streams))])
            if not loop:
                return
            shift += span

    return span, passes()


def replay(transport: Transport, recording: Recording, *, speed: float = 1.0,
           loop: bool = False, duration: float | None = None, lag: float = 0.0,
           model: str = "replay", cameras: Sequence[str] = (),
           stop: Callable[[], bool] | None = None,
           announce: Callable[[str], None] | None = None) -> int:
    """Publish the cameras of ``recording`` (those named in ``cameras``; default all) and
    replay their frames at ``speed`` times their pace, for at most ``duration`` seconds or
    until ``stop()`` says so. Returns the frames pushed.

    Frames go out when they were captured: at their timestamps put on the world clock by
    the recording's calibration (its clock offsets), where it has one. Each is stamped
    with the node's clock at that instant, as a live camera's would be, so the streams
    need no clock offsets of their own (the hub ignores a recorded calibration's).

    Without ``loop`` the replay starts at once. With ``loop`` it runs pass after pass,
    anchored to the node's clock: pass k starts at clock k × the pass's length, and a node
    starts within the pass under way. So several nodes on one machine, each replaying some
    cameras of one recording, stay in step, however late each one started."""
    if not math.isfinite(speed) or speed <= 0:
        raise InputError(f"--speed must be a positive number, got {speed!r}")
    streams = list(recording.streams())
    if not any(s.n_frames for s in streams):
        raise InputError("nothing to replay: the recording has no frames")
    unknown = [name for name in cameras if name not in recording.cameras]
    if unknown:
        raise InputError(f"--camera {unknown[0]!r}: the recording's cameras are "
                         f"{', '.join(recording.cameras)}")
    chosen = [c for c, s in enumerate(streams) if not cameras or s.name in cameras]
    publishers = {c: Publisher(transport, camera)
                  for c, camera in zip(range(len(streams)),
                                       replay_cameras(recording, lag=lag, model=model),
                                       strict=True) if c in chosen}
    announce = announce or (lambda text: print(text, file=sys.stderr, flush=True))
    for publisher in publishers.values():
        camera = publisher.camera
        announce(f"skelfuse node: publishing {camera.name!r} ({camera.skeleton}, "
                 f"{camera.slots} bodies, {camera.rate:.0f} Hz, source id "
                 f"{camera.source_id})")
    calibration = recording.calibration
    offsets = [calibration.cameras[s.name].time_offset
               if calibration is not None and s.name in calibration.cameras else 0.0
               for s in streams]
    span, schedule = _schedule(streams, offsets, loop)
    now = transport.clock()
    origin = math.floor(now / (span / speed)) * span / speed if loop else now + 0.05
    announce(f"skelfuse node: origin {origin:.6f} (node clock of the recording's first frame)")
    stop = stop or (lambda: False)
    end = math.inf if duration is None else now + duration
    try:
        for offset, c, i in schedule:
            due = origin + offset / speed
            if due > end:
                break
            if c not in publishers or due < now:  # not published, or before the start
                continue
            while (wait := due - transport.clock()) > 0 and not stop():
                time.sleep(min(wait, 0.1))  # a gap in the recording still hears a stop
            if stop():
                break
            s = streams[c]
            publishers[c].push(CameraFrame(s.positions[i], s.states[i], s.body_ids[i]), due)
    finally:
        for publisher in publishers.values():
            publisher.close()
    return sum(p.pushed for p in publishers.values())


def run_azure(transport: Transport, *, device: int = 0, orbbec: bool = False,
              latency: float = 0.0, duration: float | None = None,
              stop: Callable[[], bool] | None = None,
              announce: Callable[[str], None] | None = None) -> int:
    """Publish an Azure Kinect (or, ``orbbec``, an Orbbec Femto through its K4A wrapper)
    live: each body frame stamped with the node's clock when the SDK handed it over, less
    ``latency`` seconds (the Body Tracking SDK's lag, where the user measured it). Runs for
    ``duration`` seconds or until ``stop()``; returns the frames pushed."""
    from .azure import AzureCamera

    camera = AzureCamera(device, latency=latency, orbbec=orbbec)
    node_camera = NodeCamera(camera.name, camera.source_id, camera.skeleton, camera.slots,
                             camera.rate, camera.latency, camera.manufacturer, camera.model)
    publisher = Publisher(transport, node_camera)
    announce = announce or (lambda text: print(text, file=sys.stderr, flush=True))
    announce(f"skelfuse node: publishing {camera.name!r} ({camera.model}, serial "
             f"{camera.source_id}, {camera.rate:.0f} Hz)")
    stop = stop or (lambda: False)
    end = math.inf if duration is None else transport.clock() + duration
    frames = camera.frames()
    try:
        for _, frame in frames:
            now = transport.clock()
            publisher.push(frame, now)
            if stop() or now >= end:
                break
    finally:
        frames.close()
        publisher.close()
    return publisher.pushed
