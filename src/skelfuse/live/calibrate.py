"""Live calibration: the frames the hub collected while the user walked, calibrated with
``skelfuse calibrate``'s method (:func:`skelfuse.calibrate.session.calibrate_source`)."""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import InputError
from ..model.calibration import Calibration, CameraCalibration
from ..model.frames import CameraFrame
from ..model.recording import CameraStream, Recording
from ..model.skeletons import SkeletonDefinition

__all__ = ["LIVE_CLOCK", "Collection", "calibrate_frames", "on_live_clock", "stream_of"]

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


class Collection:
    """The frames the hub collects while the user walks, for ``seconds`` from ``start``
    (hub clock), with a trial calibration on what has come so far every ``trial_every``
    seconds, in a thread of its own (the hub only collects meanwhile), so the status can
    show the running verdict."""

    def __init__(self, start: float, seconds: float, trial_every: float = 10.0) -> None:
        self.start, self.seconds, self.trial_every = start, seconds, trial_every
        self.frames: dict[str, list[CameraFrame]] = {}
        self.verdict: str | None = None  # of the latest trial
        self.residuals: dict[str, float] = {}  # pair -> median residual, mm
        self._trial: threading.Thread | None = None
        self._next_trial = start + trial_every

    def add(self, camera: str, frames: Sequence[CameraFrame]) -> None:
        self.frames.setdefault(camera, []).extend(frames)

    def progress(self, now: float) -> float:
        """Share of the collection done, 0 to 1."""
        return min(1.0, (now - self.start) / self.seconds)

    def done(self, now: float) -> bool:
        return now - self.start >= self.seconds

    def maybe_try(self, now: float, skeletons: Mapping[str, SkeletonDefinition]) -> None:
        """Start a trial calibration when one is due and none runs."""
        if now < self._next_trial or (self._trial is not None and self._trial.is_alive()):
            return
        self._next_trial = now + self.trial_every
        snapshot = {name: list(frames) for name, frames in self.frames.items()}
        self._trial = threading.Thread(target=self._try, args=(snapshot, dict(skeletons)),
                                       name="skelfuse-calibration-trial", daemon=True)
        self._trial.start()

    def _try(self, frames, skeletons) -> None:
        try:
            quality = calibrate_frames(frames, skeletons).extra.get("quality", {})
        except InputError as error:
            self.verdict, self.residuals = f"not yet ({error.message})", {}
            return
        except Exception as error:  # a trial must never take the hub down
            self.verdict, self.residuals = f"not yet ({type(error).__name__})", {}
            return
        self.verdict = quality.get("verdict", "n/a")
        self.residuals = {pair: entry.get("median_mm") for pair, entry in
                          quality.get("pairs", {}).items()}

    def finish(self, skeletons: Mapping[str, SkeletonDefinition]) -> Calibration:
        """The calibration of everything collected (waits for a trial still running)."""
        if self._trial is not None:
            self._trial.join()
        return calibrate_frames(self.frames, skeletons)
