"""``skelfuse report INPUT... [--truth T] [--fused F] -o report.html``: the HTML report.

Reads the cameras as ``fuse`` does, takes their calibration from ``--calibration``, the
inputs or the skeletons, fuses them (or reads ``--fused``, a fused CSV), and writes one
self-contained page of figures (:mod:`skelfuse.evaluation.html_report`), atomically.
"""

from __future__ import annotations

import argparse
import sys

from .common import EXIT_OK, Note, check_output, read_options


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..evaluation.html_report import build_report, person_column
    from ..evaluation.report import read_estimate
    from ..fusion.fuser import Fuser
    from ..io import read_recording
    from ..io.atomic import atomic_write_text
    from ..io.source import RecordingSource
    from ..pipeline.offline import resolve_calibration
    from .compiling import CompileNote
    from .fuse import fusion_config

    check_output(args.output, [*args.inputs, args.truth, args.fused, args.calibration],
                 ".html", "report writes one HTML page")
    from ..evaluation.html_report import LONGEST_S, first_seconds

    recording = read_recording(args.inputs, **read_options(args))
    truth = None
    if args.truth is not None:
        truth = read_recording([args.truth], **read_options(args)).truth
        if truth is None:
            raise InputError("has no ground truth (a simulated recording carries one)",
                             args.truth)
    elif recording.truth is not None:
        truth = recording.truth
    note = Note("report")
    try:
        calibration, _ = resolve_calibration(RecordingSource.from_recording(recording),
                                             args.calibration, notify=note)
    finally:
        note(None)
    if args.seconds is not None and args.seconds <= 0:
        raise InputError(f"--seconds must be more than 0, got {args.seconds:g}")
    seconds = LONGEST_S if args.seconds is None else args.seconds
    duration = max((s.duration() for s in recording.streams()), default=0.0)
    if duration > seconds:
        if args.seconds is None:
            print(f"skelfuse report: the recording is {duration:.0f} s long; reporting its "
                  f"first {seconds:.0f} s (--seconds to choose)", file=sys.stderr)
        recording = first_seconds(recording, calibration, seconds)
    config = fusion_config(args)
    fuser = Fuser(recording.camera_names, [s.skeleton for s in recording.streams()],
                  calibration, config)
    if args.joint is not None:
        fuser.skeleton.index(args.joint)  # an unknown joint is an error before any work
    if args.fused is not None:
        fused = read_estimate(args.fused)
        end = min(s.timestamps[-1] + calibration.camera(s.name).time_offset
                  for s in recording.streams() if s.n_frames)
        keep = fused.timestamps <= end + 0.1
        fused = type(fused)(fused.timestamps[keep], fused.positions[keep], fused.person_ids,
                            fused.skeleton)
        if fused.skeleton.name != fuser.skeleton.name:
            raise InputError(f"holds {fused.skeleton.name} skeletons; these cameras fuse "
                             f"into {fuser.skeleton.name}", args.fused)
    else:
        from ..fusion.warmup import warm_up

        kinds = [config] + ([config.with_changes(filter={"kind": "particle"})]
                            if truth is not None else [])  # (the particle figure needs truth)
        warm_up(*kinds, note=CompileNote("report"))
        fused = fuser.run(recording)
    if fused.person_ids.size == 0:
        raise InputError("no person was fused: nothing to report", args.inputs[0])
    person_column(fused, args.person)  # an unknown person is one line, before the figures
    page = build_report(recording, calibration, fused, truth=truth, config=config,
                        joint=args.joint, person=args.person, title=args.title,
                        progress=lambda text: print(f"skelfuse report: {text}",
                                                    file=sys.stderr, flush=True))
    atomic_write_text(args.output, page)
    print(f"skelfuse report: wrote {args.output} ({len(page) / 1e6:.1f} MB, "
          f"{'with' if truth is not None else 'without'} ground truth)")
    return EXIT_OK
