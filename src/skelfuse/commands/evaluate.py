"""``skelfuse eval``."""

from __future__ import annotations

import argparse

from .common import EXIT_OK, read_options, report_stream


def run(args: argparse.Namespace) -> int:
    from ..evaluation.report import evaluate_files
    from ..io.atomic import refuse_inputs

    refuse_inputs(args.json, [args.estimate, args.truth])
    print(evaluate_files(args.estimate, args.truth, json_out=args.json,
                         **read_options(args)), file=report_stream(args.json))
    return EXIT_OK


