"""``skelfuse info``."""

from __future__ import annotations

import argparse

from .common import EXIT_OK, read_options


def run(args: argparse.Namespace) -> int:
    import json

    from ..evaluation.summary import describe_recording, format_report
    from ..io import read_recording

    report = describe_recording(read_recording(args.files, **read_options(args)))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_report(report))
    return EXIT_OK

