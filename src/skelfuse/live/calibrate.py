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

__all__ = ["calibrate_frames", "stream_of"]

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
                                  "reference": name})
    streams = [stream_of(name, skeletons[name], frames) for name, frames in usable.items()]
    source = RecordingSource.from_recording(Recording.from_streams(streams))
    return calibrate_source(source, seconds=0)
