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
    from ..evaluation.html_report import LONGEST_S, build_report, first_seconds, person_column
    from ..evaluation.report import read_estimate
    from ..fusion.observe import fused_skeleton
    from ..io import read_recording
    from ..io.atomic import atomic_write_text
    from ..io.source import RecordingSource, open_recording
    from ..pipeline.offline import fuse_files, resolve_calibration
    from ..sinks import MemorySink
    from .compiling import CompileNote
    from .fuse import fusion_config

    check_output(args.output, [*args.inputs, args.truth, args.fused, args.calibration],
                 ".html", "report writes one HTML page")
    if args.seconds is not None and args.seconds <= 0:
        raise InputError(f"--seconds must be more than 0, got {args.seconds:g}")
    source = open_recording(args.inputs, **read_options(args))  # read as far as reported
    truth = source.truth
    if args.truth is not None:
        truth = read_recording([args.truth], **read_options(args)).truth
        if truth is None:
            raise InputError("has no ground truth (a simulated recording carries one)",
                             args.truth)
    skeleton = fused_skeleton([s.skeleton for s in source.streams()])
    if args.joint is not None:
        skeleton.index(args.joint)  # an unknown joint is an error before any work
    config = fusion_config(args)
    note = Note("report")
    try:
        calibration, _ = resolve_calibration(source, args.calibration, notify=note)
    finally:
        note(None)
    seconds = LONGEST_S if args.seconds is None else args.seconds
    duration = source.duration()
    if duration > seconds and args.seconds is None:
        print(f"skelfuse report: the recording is {duration:.0f} s long; reporting its "
              f"first {seconds:.0f} s (--seconds to choose)", file=sys.stderr)
    recording = (first_seconds(source, calibration, seconds) if duration > seconds
                 else source.load())
    if args.fused is not None:
        fused = read_estimate(args.fused)
        if fused.skeleton.name != skeleton.name:
            raise InputError(f"holds {fused.skeleton.name} skeletons; these cameras fuse "
                             f"into {skeleton.name}", args.fused)
        end = min(s.timestamps[-1] + calibration.camera(s.name).time_offset
                  for s in recording.streams() if s.n_frames)
        keep = fused.timestamps <= end + 0.1
        fused = type(fused)(fused.timestamps[keep], fused.positions[keep], fused.person_ids,
                            fused.skeleton)
    else:
        if truth is not None:  # the particle figure: compiled with the rest, said once
            from ..fusion.warmup import warm_up

            warm_up(config, config.with_changes(filter={"kind": "particle"}),
                    note=CompileNote("report"))
        sink = MemorySink()
        fuse_files(RecordingSource.from_recording(recording), sink, calibration=calibration,
                   config=config, compile_note=CompileNote("report"))
        fused = sink.sequence()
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
