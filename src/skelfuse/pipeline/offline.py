"""The offline pipeline for one recording: open the inputs, find their calibration, fuse,
write the fused people as they come (:func:`fuse_files`, what ``skelfuse fuse`` runs and what
``skelfuse batch`` runs for each take).

Inputs are opened as a :class:`~skelfuse.io.source.RecordingSource` (long files are indexed
and read back a range of frames at a time), fused a chunk of ticks at a time
(:meth:`~skelfuse.fusion.fuser.Fuser.chunks`) and written as they come, through the sink the
output names (:func:`~skelfuse.sinks.open_sink`: the fused CSV), so memory does not grow
with the recording.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from os import PathLike, fspath
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..fusion.config import FusionConfig
from ..io.calibration import read_calibration
from ..model.calibration import Calibration, CameraCalibration
from ..model.recording import MAX_RANGE_M

if TYPE_CHECKING:
    from ..io.source import RecordingSource
    from ..sinks import Sink

__all__ = ["FuseResult", "fuse_files", "resolve_calibration"]


@dataclass
class FuseResult:
    """What ``fuse_files`` did, for the CLI to report.

    Attributes
    ----------
    calibration:
        The calibration fused with.
    calibrated_here:
        It was computed from the inputs' skeletons (no file, none in the inputs).
    cameras:
        Camera names, in input order.
    ticks, frames_written, people:
        Output frames, those with at least one estimated joint (the ones in the file), and
        the distinct people written.
    seconds:
        Wall time of each stage: ``read`` (opening and checking the inputs), ``calibrate``,
        ``compile`` (compiling the fusion kernels, or loading them from numba's cache),
        ``fuse`` (fusing and writing, reading frames as needed) and ``total``.
    compiled:
        The kernels were compiled (not loaded from the cache).
    """

    calibration: Calibration
    calibrated_here: bool
    cameras: list[str]
    ticks: int
    frames_written: int
    people: int
    seconds: dict[str, float] = field(default_factory=dict)
    compiled: bool = False

    def timing(self) -> str:
        """``"70.3 s in all (reading 2.0, calibrating 4.1, compiling 58.0, fusing and
        writing 6.2 s; 1,290 frames/s)"``: frames per second of the whole run but the
        kernels' compiling (or loading), a fixed cost of the first run, not of the frames."""
        s = self.seconds
        parts = [f"reading {s['read']:.1f}"]
        if self.calibrated_here:
            parts.append(f"calibrating {s['calibrate']:.1f}")
        warm = s.get("compile", 0.0)
        if self.compiled:
            parts.append(f"compiling {warm:.1f}")
        elif warm >= 0.05:
            parts.append(f"loading the kernels {warm:.1f}")
        parts.append(f"fusing and writing {s['fuse']:.1f} s")
        work = s["total"] - warm
        rate = self.ticks / work if work > 0 else float("inf")
        return f"{s['total']:.1f} s in all ({', '.join(parts)}; {rate:,.0f} frames/s)"


def resolve_calibration(source, calibration: str | PathLike[str] | Calibration | None, *,
                        notify: Callable[[str | None], None] | None = None,
                        seconds: float = 120.0) -> tuple[Calibration, bool]:
    """The calibration for the cameras of ``source`` (a
    :class:`~skelfuse.io.source.RecordingSource`) and whether it was computed here: from
    the ``calibration`` file or object (every camera must be in it), else the inputs' own (a
    simulated recording carries one), else from the skeletons (on at most ``seconds`` of
    a longer recording; ``notify`` is told as it starts and ends), else, for one camera, its
    own frame as the world."""
    from ..calibrate.session import calibrate_source

    notify = notify if notify is not None else (lambda text: None)
    if isinstance(calibration, Calibration):
        for name in source.camera_names:
            calibration.camera(name)
        return calibration, False
    if calibration is not None:
        cal = read_calibration(calibration)
        path = fspath(calibration)
        for name in source.camera_names:
            cal.camera(name, path)
        return cal, False
    if source.calibration is not None:
        return source.calibration, False
    if len(source.cameras) > 1:
        notify(f"no calibration given: calibrating {len(source.cameras)} cameras from the "
               "skeletons first")
        cal = calibrate_source(source, seconds=seconds)
        notify(None)
        return cal, True
    name = source.camera_names[0]  # one camera: its frame is the world
    return Calibration({name: CameraCalibration(np.eye(4), 0.0, {"reference": True})},
                       extra={"method": "one camera: its frame is the world",
                              "reference": name}), False


def fuse_files(
    inputs: Sequence[str | PathLike[str]] | RecordingSource,
    output: str | PathLike[str] | Sink,
    *,
    calibration: str | PathLike[str] | Calibration | None = None,
    config: FusionConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
    notify: Callable[[str | None], None] | None = None,
    compile_note: AbstractContextManager | None = None,
    calibration_seconds: float = 120.0,
    max_range: float = MAX_RANGE_M,
    out_of_range: str = "error",
) -> FuseResult:
    """Fuse the cameras in ``inputs`` (``PATH`` or ``NAME=PATH``, or a
    :class:`~skelfuse.io.source.RecordingSource` already open) and write ``output``.

    The calibration comes from ``calibration`` (a JSON file, or one already read), else
    from the inputs (a simulated recording carries its own), else it is computed from the skeletons
    (:func:`~skelfuse.calibrate.session.calibrate_source`, on at most
    ``calibration_seconds`` of a longer recording), which ``calibrated_here`` reports.
    ``notify(text)`` is told of each long stage as it starts (calibrating),
    ``notify(None)`` as it ends; ``compile_note`` (a context manager) is entered while the
    fusion kernels compile, before any frame is fused (not when they only load from numba's
    cache). ``output`` is a target :func:`~skelfuse.sinks.open_sink` knows (or a sink); a
    ``.csv`` name or ``-`` is the fused-skeleton CSV (INTERFACES.md): world frame, metres. A
    run that would write no estimate at all raises :class:`InputError` and writes nothing.
    """
    from ..fusion.fuser import Fuser
    from ..fusion.warmup import warm_up
    from ..io.source import RecordingSource, open_recording
    from ..sinks import Sink, Tally, open_sink, resolve_sink

    if not isinstance(output, Sink):
        resolve_sink(output)  # a target no sink writes fails now, not after the fusing
    notify = notify if notify is not None else (lambda text: None)
    started = time.perf_counter()
    source = (inputs if isinstance(inputs, RecordingSource) else
              open_recording(inputs, max_range=max_range, out_of_range=out_of_range))
    for stream in source.streams():
        if not stream.has_positions:
            raise InputError(f"camera {stream.name!r} holds joint orientations only, no "
                             "positions: fuse the positions files", stream.metadata.get("path"))
    read = time.perf_counter()
    cal, calibrated_here = resolve_calibration(source, calibration, notify=notify,
                                               seconds=calibration_seconds)
    calibrated = time.perf_counter()
    fuser = Fuser(source.camera_names, [s.skeleton for s in source.streams()], cal, config)
    warm = warm_up(fuser.config, note=compile_note)  # compile time stays out of the fusing time
    warmed = time.perf_counter()
    tally = Tally()
    with open_sink(output, fuser.skeleton, calibration=cal) as sink:
        for chunk in fuser.chunks(source, progress=progress):
            tally.add_chunk(chunk)
            sink.write_chunk(chunk)
        if tally.frames == 0:
            seen = any((s.body_ids >= 0).any() for s in source.streams())
            raise InputError(
                "nothing to write: no joint of any frame got an estimate (check the "
                "calibration and the fusion settings)" if seen else
                "nothing to write: no camera saw anybody in any frame",
                getattr(output, "path", None) or fspath(output))
    done = time.perf_counter()
    return FuseResult(cal, calibrated_here, source.camera_names, tally.ticks, tally.frames,
                      tally.people,
                      {"read": read - started, "calibrate": calibrated - read,
                       "compile": warmed - calibrated, "fuse": done - warmed,
                       "total": done - started}, warm.compiled)
