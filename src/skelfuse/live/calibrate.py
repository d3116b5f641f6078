"""Live calibration: the frames the hub collected while the user walked, calibrated with
``skelfuse calibrate``'s method (:func:`skelfuse.calibrate.session.calibrate_source`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import InputError
from ..model.calibration import Calibration, CameraCalibration
from ..model.frames import CameraFrame
from ..model.recording import CameraStream, Recording
from ..model.skeletons import SkeletonDefinition

__all__ = ["LIVE_CLOCK", "calibrate_frames", "on_live_clock", "stream_of"]

#: ``Calibration.extra["clock"]`` of a calibration made live: its clock offsets are on the
#: hub's clock (latency differences between the cameras), so the hub applies them.
LIVE_CLOCK = "live"

#: Fewer frames than this from a camera cannot calibrate it.
MIN_FRAMES = 30


def stream_of(name: str, skeleton: SkeletonDefinition, frames: Sequence[CameraFrame]
              ) -> CameraStream:
    """One camera's frames (``frame.time`` seconds, hub clock) as a :class:`CameraStream`,
    in time order, a frame stamped like an earlier one left out."""
    order = sorted(range(len(frames)), key=lambda i: frames[i].time)
    kept, last = [], -np.inf
    for i in order:
        if frames[i].time > last:
            kept.append(frames[i])
            last = frames[i].time
    return CameraStream(name, skeleton, np.array([f.time for f in kept]),
                        np.stack([f.positions for f in kept]),
                        np.stack([f.states for f in kept]),
                        np.stack([f.body_ids for f in kept]), source_format="live")


def calibrate_frames(collected: Mapping[str, Sequence[CameraFrame]],
                     skeletons: Mapping[str, SkeletonDefinition]) -> Calibration:
    """Calibrate the cameras whose frames ``collected`` holds (camera -> frames on the
    hub's clock). One camera: its frame is the world. Raises :class:`InputError` when no
    camera delivered enough frames, or the method fails."""
    from ..calibrate.session import calibrate_source
    from ..io.source import RecordingSource

    usable = {name: frames for name, frames in collected.items() if len(frames) >= MIN_FRAMES}
    if not usable:
        raise InputError(f"no camera delivered {MIN_FRAMES} frames while calibrating")
    if len(usable) == 1:
        name = next(iter(usable))
        return Calibration({name: CameraCalibration(np.eye(4), 0.0, {"reference": True})},
                           extra={"method": "one camera: its frame is the world",
                                  "reference": name, "clock": LIVE_CLOCK})
    streams = [stream_of(name, skeletons[name], frames) for name, frames in usable.items()]
    source = RecordingSource.from_recording(Recording.from_streams(streams))
    calibration = calibrate_source(source, seconds=0)
    calibration.extra["clock"] = LIVE_CLOCK
    return calibration


def on_live_clock(calibration: Calibration) -> tuple[Calibration, bool]:
    """``calibration`` as the hub uses it, and whether that changed it: the clock offsets of
    a calibration made from recordings describe those files' clocks, not live streams, whose
    clocks LSL maps onto the hub's, so they are set to 0 (a live calibration's, marked
    :data:`LIVE_CLOCK`, are kept)."""
    if calibration.extra.get("clock") == LIVE_CLOCK or all(
            c.time_offset == 0.0 for c in calibration.cameras.values()):
        return calibration, False
    cameras = {name: CameraCalibration(c.world_from_camera, 0.0, dict(c.extra))
               for name, c in calibration.cameras.items()}
    return Calibration(cameras, calibration.floor_normal, calibration.floor_d,
                       {**calibration.extra, "clock": LIVE_CLOCK,
                        "recorded_time_offsets": {n: c.time_offset for n, c in
                                                  calibration.cameras.items()}}), True
