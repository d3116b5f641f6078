"""``skelfuse convert``."""

from __future__ import annotations

import argparse

from .common import EXIT_OK, read_options, report_stream


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..io import output_format, read_recording, write
    from ..io.atomic import refuse_inputs

    refuse_inputs(args.output, args.inputs)
    fmt = output_format(args.output, args.to)
    if args.compress and fmt != "skf":
        raise InputError(f"--compress deflates a .skf recording; the output is {fmt}",
                         args.output)
    recording = read_recording(args.inputs, **read_options(args))
    write(recording, args.output, fmt, compress=args.compress)
    frames = sum(s.n_frames for s in recording.streams())
    print(f"wrote {args.output}: {len(recording.cameras)} camera(s), {frames} frames",
          file=report_stream(args.output))
    return EXIT_OK

