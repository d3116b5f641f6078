"""``skelfuse batch``: a dataset folder's takes grouped by their names, each rig calibrated
once, every take fused (:func:`skelfuse.batch.run_batch`), and the tally."""

from __future__ import annotations

import argparse
import os
import sys
from collections import Counter

from ..errors import InputError
from .common import EXIT_BAD_INPUT, EXIT_OK

#: Ctrl-C, as the shell reports it.
EXIT_INTERRUPTED = 130


def _say(line: str) -> None:
    print(f"skelfuse batch: {line}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    from ..batch import batch_settings, discover, run_batch
    from ..batch.state import done_rows
    from ..fusion.warmup import warm_up
    from .compiling import CompileNote
    from .fuse import fusion_config

    if args.engine == "serial" and (args.scheduler or args.workers):
        flag = "--scheduler" if args.scheduler else "--workers"
        raise InputError(f"{flag} sets the Dask engine; --engine serial runs in this process")
    if args.sample < 0:
        raise InputError(f"--sample: must be 0 (all) or more seconds, got {args.sample:g}")
    if args.calibration is not None and not os.path.isfile(args.calibration):
        raise InputError("no such calibration file", args.calibration)
    out_dir = os.path.abspath(args.output)
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise InputError("is a file: -o names the output folder", args.output)
    config = fusion_config(args)
    plan = discover(args.input, args.scheme, args.pattern, exclude=out_dir)
    settings = batch_settings(config, output_format=args.format, calibration=args.calibration,
                              sample=args.sample,
                              max_range=args.max_range, out_of_range=args.out_of_range)
    print(_found(plan), file=sys.stderr)
    if args.dry_run:
        done = ({} if args.redo or not os.path.isdir(out_dir) else
                done_rows(plan, out_dir, settings))  # (a run reads them under its lock)
        if done:
            _say(f"{len(done):,} takes done before, {len(plan.takes) - len(done):,} to fuse")
        for take in plan.takes:
            state = "done" if take.key in done else "to fuse"
            print(f"{take.key}\t{' '.join(take.cameras)}\t{state}")
        for key, problem in plan.problems:
            print(f"{key}\t-\tcannot be fused: {problem}")
        return EXIT_OK
    if args.engine == "serial" or args.scheduler is None:
        warm_up(config, note=CompileNote("batch"))  # compiled once, here; workers load it
    dashboard = None if args.no_dashboard else args.dashboard
    try:
        result = run_batch(plan, out_dir, settings, engine=args.engine, workers=args.workers,
                           scheduler=args.scheduler, dashboard=dashboard, redo=args.redo,
                           report=_say)
    except KeyboardInterrupt:
        summary = os.path.join(args.output, "summary.csv")
        _say(f"interrupted: the takes done so far are kept ({summary} lists them); run the "
             "same command again to go on")
        return EXIT_INTERRUPTED
    if result.cleaned:
        _say(f"removed {result.cleaned} temporary file(s) of writes that never finished")
    total = len(plan.takes) + len(plan.problems)
    before = f" ({result.done_before:,} done before)" if result.done_before else ""
    summary = os.path.join(args.output, "summary.csv")
    line = (f"{total - result.failed:,} of {total:,} takes fused{before}, {result.failed:,} "
            f"failed, in {result.seconds:.1f} s: wrote {summary}")
    if result.failed:
        print(f"skelfuse batch: {line} (the failed takes' errors are in it)", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(line)
    return EXIT_OK


def _found(plan) -> str:
    """What the folder holds, in a few lines."""
    lines = [f"skelfuse batch: {_count(plan.files, 'file')} in "
             f"{_count(len(plan.takes), 'take')} of {_count(len(plan.rigs), 'rig')}, named as "
             f"{plan.scheme}"
             + (f"; {len(plan.ignored):,} other files left alone (such as "
                f"{plan.ignored[0]})" if plan.ignored else "")]
    for rig in plan.rigs.values():
        counts = Counter(len(take.cameras) for take in rig.takes)
        shape = ", ".join(f"{n:,} with {_count(c, 'camera')}"
                          for c, n in sorted(counts.items(), reverse=True))
        lines.append(f"  rig {rig.name}: {_count(len(rig.takes), 'take')} ({shape}); cameras "
                     f"{' '.join(rig.cameras)}")
    for key, problem in plan.problems[:5]:
        lines.append(f"  {key}: cannot be fused: {problem}")
    return "\n".join(lines)


def _count(n: int, what: str) -> str:
    return f"{n:,} {what}{'s' * (n != 1)}"
