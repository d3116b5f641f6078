"""``skelfuse fuse``: open inputs, calibrate if needed, fuse, write the output CSV as it goes.

Inputs are opened as a :class:`~skelfuse.io.source.RecordingSource` (long files are indexed
and read back a range of frames at a time), fused a chunk of ticks at a time
(:meth:`~skelfuse.fusion.fuser.Fuser.chunks`) and written as they come, through the sink the
output names (:func:`~skelfuse.sinks.open_sink`: the fused CSV), so memory does not grow
with the recording.
"""

from __future__ import annotations

import argparse
import sys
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
from .common import EXIT_OK, Note, check_output, progress, read_options, report_stream

if TYPE_CHECKING:
    from ..sinks import Sink

__all__ = ["FuseResult", "fuse_files", "fusion_config", "is_live_recording",
           "resolve_calibration", "run"]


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


def resolve_calibration(source, calibration: str | PathLike[str] | None, *,
                        notify: Callable[[str | None], None] | None = None,
                        seconds: float = 120.0) -> tuple[Calibration, bool]:
    """The calibration for the cameras of ``source`` (a
    :class:`~skelfuse.io.source.RecordingSource`) and whether it was computed here: from
    the ``calibration`` file (every camera must be in it), else the inputs' own (a
    simulated recording carries one), else from the skeletons (on at most ``seconds`` of
    a longer recording; ``notify`` is told as it starts and ends), else, for one camera, its
    own frame as the world."""
    from ..calibrate.session import calibrate_source

    notify = notify if notify is not None else (lambda text: None)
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
    inputs: Sequence[str | PathLike[str]],
    output: str | PathLike[str] | Sink,
    *,
    calibration: str | PathLike[str] | None = None,
    config: FusionConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
    notify: Callable[[str | None], None] | None = None,
    compile_note: AbstractContextManager | None = None,
    calibration_seconds: float = 120.0,
    max_range: float = MAX_RANGE_M,
    out_of_range: str = "error",
) -> FuseResult:
    """Fuse the cameras in ``inputs`` (``PATH`` or ``NAME=PATH``) and write ``output``.

    The calibration comes from ``calibration`` (a JSON file), else from the inputs (a
    simulated recording carries its own), else it is computed from the skeletons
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
    from ..io.source import open_recording
    from ..sinks import Sink, Tally, open_sink, resolve_sink

    if not isinstance(output, Sink):
        resolve_sink(output)  # a target no sink writes fails now, not after the fusing
    notify = notify if notify is not None else (lambda text: None)
    started = time.perf_counter()
    source = open_recording(inputs, max_range=max_range, out_of_range=out_of_range)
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
    with open_sink(output, fuser.skeleton) as sink:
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


# ----- the command -------------------------------------------------------------------

PARTICLE_FLAGS = {"particles": "count", "resampler": "resampler", "estimator": "estimator",
                  "grid": "grid", "particle_gate": "outlier_gate", "threads": "threads",
                  "seed": "seed"}
#: Flags of the filters that estimate (Kalman, particle): the unfiltered kinds ignore them.
FILTER_FLAGS = ("motion_model", "process_noise", "no_outliers")
#: Configuration keys the flags set, to name the flag when a value is refused.
FLAG_KEYS = {"filter.process_noise": "--process-noise", "association.max_people": "--max-people",
             "filter.fixed_lag": "--fixed-lag",
             **{f"particles.{key}": f"--{dest.replace('_', '-')}"
                for dest, key in PARTICLE_FLAGS.items()}}


def fusion_config(args: argparse.Namespace, base: FusionConfig | None = None):
    """The configuration the flags give: ``--config`` (else ``base``, else the defaults)
    with the flags on top."""
    from ..errors import InputError
    from ..fusion.config_file import load_config

    if args.motion_alias is not None:
        if args.motion_model is not None and args.motion_model != args.motion_alias:
            raise InputError("--motion is the old name of --motion-model; give one of them")
        print("skelfuse fuse: --motion is deprecated; use --motion-model", file=sys.stderr)
        args.motion_model = args.motion_alias
    config = base if base is not None and args.config is None else load_config(args.config)
    given = [dest for dest in PARTICLE_FLAGS if getattr(args, dest) is not None]
    kind = args.filter or config.filter.kind
    if given and kind != "particle":
        raise InputError(f"--{given[0].replace('_', '-')} is a particle filter setting; add "
                         "--filter particle")
    if args.smooth and kind != "kalman":
        raise InputError(f"--smooth smooths the Kalman filter; it does not apply to "
                         f"--filter {kind}")
    if kind in ("none", "holt", "one-euro"):
        ignored = [dest for dest in FILTER_FLAGS if getattr(args, dest) not in (None, False)]
        if ignored:
            raise InputError(f"--{ignored[0].replace('_', '-')} sets the Kalman and particle "
                             f"filters; --filter {kind} does not use it")
    motion = {"cv": "constant-velocity", "zv": "zero-velocity"}.get(args.motion_model,
                                                                   args.motion_model)
    changes = {
        "filter": {k: v for k, v in (("kind", args.filter), ("motion", motion),
                                     ("smooth", args.smooth or None),
                                     ("process_noise", args.process_noise),
                                     ("fixed_lag", args.fixed_lag)) if v is not None},
        "rule": {"rule": args.rule} if args.rule else {},
        "constraints": {"enabled": False} if args.no_constraints else {},
        "outliers": {"enabled": False} if args.no_outliers else {},
        "labels": {"mirror": tuple(args.mirror)} if args.mirror else {},
        "particles": {PARTICLE_FLAGS[dest]: getattr(args, dest) for dest in given},
        "association": {} if args.max_people is None else {"max_people": args.max_people},
    }
    try:
        return config.with_changes(**changes)
    except InputError as error:
        key = error.message.split(" ", 1)[0]
        if key in FLAG_KEYS:
            raise InputError(f"{FLAG_KEYS[key]}: {error.message.split(' ', 1)[1]}") from None
        raise


def run(args: argparse.Namespace) -> int:
    from .compiling import CompileNote

    check_output(args.output, [*args.inputs, args.calibration, args.config], ".csv",
                  "fuse writes the fused-skeleton CSV")
    if len(args.inputs) == 1 and is_live_recording(args.inputs[0]):
        return _run_live(args)
    config = fusion_config(args)
    note = Note("fuse")
    try:
        result = fuse_files(args.inputs, args.output, calibration=args.calibration,
                            config=config, progress=progress("fusing"),
                            calibration_seconds=args.sample, notify=note,
                            compile_note=CompileNote("fuse"),
                            **read_options(args))
    finally:
        note(None)
    if result.calibrated_here:
        quality = result.calibration.extra["quality"]
        residuals = ", ".join(f"{pair} {entry['median_mm']} mm"
                              for pair, entry in quality["pairs"].items())
        window = result.calibration.extra.get("windows")
        sample = (f" on {window['seconds']:.0f} s of the {window['duration']:.0f} s"
                  if window else "")
        print(f"skelfuse fuse: no calibration given: calibrated from the skeletons first"
              f"{sample} (verdict {quality['verdict']}; pair residual medians {residuals}; "
              "save one with skelfuse calibrate)", file=sys.stderr)
    smoothed = ", smoothed" if config.filter.smooth and config.filter.kind == "kalman" else ""
    print(f"fused {len(result.cameras)} cameras into {result.people} person(s): "
          f"{result.frames_written:,} of {result.ticks:,} frames have an estimate "
          f"({config.rule.rule}, {config.filter.kind}{smoothed}); {result.timing()}: "
          f"wrote {args.output}", file=report_stream(args.output))
    return EXIT_OK


# ----- a live recording: the hub's ticks replayed ---------------------------------------

def is_live_recording(path: str) -> bool:
    """``path`` is a recording of ``skelfuse live --record`` (checked by its manifest)."""
    import os

    from ..io.live_file import is_live
    from ..io.native import read_manifest, sniff

    if not os.path.isfile(path):
        return False
    with open(path, "rb") as f:
        if not sniff(f.read(256), path):
            return False
    try:
        return is_live(read_manifest(path))
    except InputError:
        return False  # the ordinary path reports what is wrong


def _run_live(args: argparse.Namespace) -> int:
    """Replay the recorded ticks (no re-synchronising): the hub's output, with the stored
    configuration unless --config is given, the flags on top of either."""
    from ..fusion.warmup import warm_up
    from ..io.live_file import read_live
    from ..live.replay import replay_to, stored_config
    from .compiling import CompileNote

    path = args.inputs[0]
    started = time.perf_counter()
    data = read_live(path)
    stored = None if args.config else stored_config(data)
    config = fusion_config(args, stored)
    cal = read_calibration(args.calibration) if args.calibration else None
    source = f"{args.config} and the flags" if args.config else "its stored configuration"
    print(f"skelfuse fuse: {path} is a live recording: replaying the hub's "
          f"{data.tick_times.size:,} ticks with the frames it chose (not re-synchronised), "
          f"with {source} (flags override it)", file=sys.stderr)
    retuned = stored is not None and config == stored
    if data.retunes and not retuned:
        print(f"skelfuse fuse: the configuration was changed {len(data.retunes)} time(s) "
              "while the hub ran; with --config or flags the replay uses the one given "
              "throughout", file=sys.stderr)
    warm_up(config, note=CompileNote("fuse"))
    tally = replay_to(data, args.output, config, calibration=cal, retuned=retuned)
    print(f"fused {len(data.cameras)} cameras into {tally.people} person(s): "
          f"{tally.frames:,} of {tally.ticks:,} frames have an estimate ({config.rule.rule}, "
          f"{config.filter.kind}); {time.perf_counter() - started:.1f} s: wrote "
          f"{args.output}", file=report_stream(args.output))
    return EXIT_OK
