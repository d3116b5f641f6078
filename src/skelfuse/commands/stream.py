"""``skelfuse stream``: fused people replayed at their own pace to avatars over VMC, as
``skelfuse live --vmc`` sent them (:class:`~skelfuse.sinks.vmc.VmcSink`), from a fused CSV
(``live --csv``) or from a live recording (``live --record``, its ticks fused again as
``skelfuse fuse`` would): the same datagrams either way."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Iterator

import numpy as np

from ..errors import InputError
from .common import EXIT_OK, on_stop_signals


def _csv_frames(path: str):
    """``(skeleton, times (T,), frames())`` of a fused CSV (or a native one-stream
    estimate): each call of ``frames()`` yields its frames afresh."""
    from ..evaluation.report import read_estimate
    from ..model.frames import FusedFrame

    sequence = read_estimate(path)
    if not len(sequence.timestamps):
        raise InputError("no frames to stream", path)
    present = np.isfinite(sequence.positions).all(axis=-1).any(axis=-1)  # (T, P)

    def frames() -> Iterator[FusedFrame]:
        for k, time_ in enumerate(sequence.timestamps.tolist()):
            people = present[k]
            yield FusedFrame(time_, sequence.positions[k, people], sequence.person_ids[people])

    return sequence.skeleton, sequence.timestamps, frames


def _live_frames(path: str):
    """The same for a live recording: its ticks replayed through the hub's fuser, with the
    stored configuration and its recorded changes (compiled first, saying so)."""
    from ..fusion.warmup import warm_up
    from ..io.live_file import read_live
    from ..live.replay import replay, stored_config
    from .compiling import CompileNote

    data = read_live(path)
    if not data.tick_times.size:
        raise InputError("no ticks to stream: the hub never fused", path)
    warm_up(stored_config(data), note=CompileNote("stream"))
    return data.skeleton, data.tick_times, lambda: replay(data)


def _paced(frames: Callable[[], Iterator], times: np.ndarray, speed: float, loop: bool,
           stopped: list, write) -> None:
    """Hand ``write`` each frame at its time (``speed`` times faster), again and again with
    ``loop``, each pass's times shifted past the last, until ``stopped`` is not empty."""
    period = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    span = float(times[-1] - times[0]) + period
    start, first = time.monotonic(), float(times[0])
    passes = 0
    while not stopped:
        for frame in frames():
            due = start + (passes * span + frame.time - first) / speed
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            if stopped:
                return
            if passes:
                frame.time += passes * span
            write(frame)
        passes += 1
        if not loop:
            return


def run(args: argparse.Namespace) -> int:
    from ..sinks import open_sink
    from ..sinks.vmc import VmcSink
    from .compiling import warm_animation
    from .fuse import is_live_recording

    if not args.speed > 0:
        raise InputError(f"--speed must be positive, got {args.speed:g}")
    live = is_live_recording(args.input)
    skeleton, times, frames = (_live_frames if live else _csv_frames)(args.input)
    sink = VmcSink(args.vmc, people=args.vmc_people)
    warm_animation("stream")
    stopped: list = []
    on_stop_signals(lambda: stopped.append(True))
    what = "a live recording's ticks, fused again" if live else "frames"
    print(f"stream: {len(times):,} {what} ({times[-1] - times[0]:.1f} s) as VMC to "
          f"{sink.describe()} at {args.speed:g}x" + (", looped" if args.loop else ""),
          file=sys.stderr, flush=True)
    started = time.monotonic()
    with open_sink(sink, skeleton):
        _paced(frames, times, args.speed, args.loop, stopped, sink.write)
    print(f"stream: sent {sink.frames:,} VMC frames in {sink.bundles:,} datagrams "
          f"({sink.sent_bytes / 1e3:,.0f} kB) in {time.monotonic() - started:.1f} s"
          + (f"; {sink.failed:,} sends refused (is a receiver listening?)" if sink.failed
             else ""), file=sys.stderr)
    return EXIT_OK
