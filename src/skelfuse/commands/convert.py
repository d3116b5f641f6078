"""``skelfuse convert``: read inputs of any format, write them in the one the output names."""

from __future__ import annotations

import argparse

from .common import EXIT_OK, read_options, report_stream


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..io import FORMATS, output_format, read_recording
    from ..io.atomic import refuse_inputs

    refuse_inputs(args.output, args.inputs)
    writer = FORMATS.writer(output_format(args.output, args.to))
    options = {}
    if args.compress:
        if "compress" not in writer.write_options:
            deflated = ", ".join(fmt.extensions[0] for fmt in FORMATS.writable()
                                 if "compress" in fmt.write_options)
            raise InputError(f"--compress deflates a {deflated} recording; the output is "
                             f"{writer.output_name}", args.output)
        options["compress"] = True
    recording = read_recording(args.inputs, **read_options(args))
    writer.write(recording, args.output, **options)
    frames = sum(s.n_frames for s in recording.streams())
    print(f"wrote {args.output}: {len(recording.cameras)} camera(s), {frames} frames",
          file=report_stream(args.output))
    return EXIT_OK
