"""``skelfuse stream``: a fused CSV replayed at its own pace to avatars over VMC, as
``skelfuse live --vmc`` sent it (:class:`~skelfuse.sinks.vmc.VmcSink`)."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ..errors import InputError
from .common import EXIT_OK, on_stop_signals


def run(args: argparse.Namespace) -> int:
    from ..evaluation.report import read_estimate
    from ..model.frames import FusedFrame
    from ..sinks import open_sink
    from ..sinks.vmc import VmcSink
    from .compiling import warm_animation

    if not args.speed > 0:
        raise InputError(f"--speed must be positive, got {args.speed:g}")
    sequence = read_estimate(args.input)
    times = sequence.timestamps
    if not len(times):
        raise InputError("no frames to stream", args.input)
    present = np.isfinite(sequence.positions).all(axis=-1).any(axis=-1)  # (T, P)
    sink = VmcSink(args.vmc, people=args.vmc_people)
    warm_animation("stream")
    stopped = []
    on_stop_signals(lambda: stopped.append(True))
    period = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    span = times[-1] - times[0] + period
    print(f"stream: {len(times):,} frames ({span:.1f} s, {len(sequence.person_ids)} "
          f"person(s)) as VMC to {sink.describe()} at {args.speed:g}x"
          + (", looped" if args.loop else ""), file=sys.stderr, flush=True)
    started = time.monotonic()
    with open_sink(sink, sequence.skeleton):
        loop = 0
        while not stopped:
            for k in range(len(times)):
                due = started + (loop * span + times[k] - times[0]) / args.speed
                wait = due - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                if stopped:
                    break
                people = present[k]
                sink.write(FusedFrame(times[k] + loop * span, sequence.positions[k, people],
                                      sequence.person_ids[people]))
            loop += 1
            if not args.loop:
                break
    print(f"stream: sent {sink.frames:,} VMC frames in {sink.bundles:,} datagrams "
          f"({sink.sent_bytes / 1e3:,.0f} kB) in {time.monotonic() - started:.1f} s"
          + (f"; {sink.failed:,} sends refused (is a receiver listening?)" if sink.failed
             else ""), file=sys.stderr)
    return EXIT_OK
