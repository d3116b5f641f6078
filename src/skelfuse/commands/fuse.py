"""``skelfuse fuse``: open inputs, calibrate if needed, fuse, write the output CSV as it goes
(the pipeline itself is :func:`skelfuse.pipeline.offline.fuse_files`; this module is its
flags and its report)."""

from __future__ import annotations

import argparse
import sys
import time

from ..errors import InputError
from ..fusion.config import FusionConfig
from ..io.calibration import read_calibration
from ..pipeline.offline import FuseResult, fuse_files, resolve_calibration
from .common import EXIT_OK, Note, check_output, progress, read_options, report_stream

__all__ = ["FuseResult", "fuse_files", "fusion_config", "is_live_recording",
           "resolve_calibration", "run"]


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
        "constraints": {k: v for k, v in (("enabled", False if args.no_constraints else None),
                                          ("lengths", getattr(args, "bones", None)))
                        if v is not None},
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

    check_output(args.output, [*args.inputs, args.calibration, args.config], (".csv", ".skf"),
                 "fuse writes the fused-skeleton CSV or a .skf recording of the fused people")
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
