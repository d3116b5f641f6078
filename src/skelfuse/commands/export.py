"""``skelfuse export``: fused people as BVH animation, C3D or TRC markers, one file per
person (:class:`~skelfuse.sinks.animation.ExportSink`). A fused CSV is exported as it is;
camera recordings (native, live, or camera files) are fused first, as ``fuse`` would."""

from __future__ import annotations

import argparse
import os
import sys

from ..errors import InputError
from .common import EXIT_OK


def _estimate(path: str) -> bool:
    """``path`` holds fused people already: a CSV without a ``camera`` column, or a native
    recording with no cameras (its poses alone, such as a ground truth)."""
    from ..io import detect_format

    if not os.path.isfile(path):
        return False
    fmt = detect_format(path)
    if fmt == "csv":
        with open(path, "rb") as f:
            header = f.readline().decode("utf-8", "replace").lower()
        return "camera" not in [c.strip() for c in header.split(",")]
    if fmt == "native":
        from ..io.native import read_manifest

        return not read_manifest(path)["cameras"]
    return False


def run(args: argparse.Namespace) -> int:
    from ..io.atomic import refuse_inputs
    from ..sinks.animation import ExportSink
    from .compiling import warm_animation
    from .fuse import fusion_config, is_live_recording

    refuse_inputs(args.output, [*args.inputs, args.calibration, args.config])
    bvh = args.output.lower().endswith(".bvh")
    sink = ExportSink(args.output, person=args.person, units=args.units,
                      prepare=(lambda: warm_animation("export")) if bvh else None)
    if len(args.inputs) == 1 and _estimate(args.inputs[0]):
        from ..evaluation.report import read_estimate_spreads

        sequence, spreads = read_estimate_spreads(args.inputs[0])  # a C3D's residuals
        sink.write_sequence(sequence, spreads=spreads)
    elif len(args.inputs) == 1 and is_live_recording(args.inputs[0]):
        from ..io.live_file import read_live
        from ..live.replay import replay_to, stored_config

        data = read_live(args.inputs[0])
        stored = None if args.config else stored_config(data)
        config = fusion_config(args, stored)
        # the recorded retunes hold for the stored configuration, not for one given here
        replay_to(data, sink, config, retuned=stored is not None and config == stored)
    else:
        from ..pipeline.offline import fuse_files
        from .compiling import CompileNote

        if any(_estimate(path) for path in args.inputs):
            raise InputError("export takes one fused CSV, or camera recordings to fuse: "
                             "not fused skeletons among several inputs")
        print(f"skelfuse export: fusing {', '.join(args.inputs)} first", file=sys.stderr)
        result = fuse_files(args.inputs, sink, calibration=args.calibration,
                            config=fusion_config(args), calibration_seconds=args.sample,
                            compile_note=CompileNote("export"), max_range=args.max_range,
                            out_of_range=args.out_of_range)
        if result.calibrated_here:
            verdict = result.calibration.extra["quality"]["verdict"]
            print(f"skelfuse export: no calibration given: calibrated from the skeletons "
                  f"first (verdict {verdict}; save one with skelfuse calibrate)",
                  file=sys.stderr)
    for person, frames in sink.skipped.items():
        print(f"skelfuse export: left out person {person}, seen for {frames} frame(s) only "
              "(name them with --person to write them)", file=sys.stderr)
    for person, path in sink.written.items():
        print(f"export: wrote {path} (person {person})")
    return EXIT_OK
