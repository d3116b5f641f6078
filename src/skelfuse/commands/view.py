"""``skelfuse view``: a recording in the browser viewer, fused as it plays, until
interrupted."""

from __future__ import annotations

import argparse
import sys
import threading

from ..errors import InputError
from .common import EXIT_OK, Note, on_stop_signals, read_options


def serve_until_stopped(viewer, stopped: threading.Event, duration: float | None) -> None:
    """Print the viewer's address (INTERFACES.md: ``viewer: URL`` on stdout), then wait for
    SIGINT, SIGTERM or ``duration`` seconds."""
    print(f"viewer: {viewer.url}", flush=True)
    on_stop_signals(stopped.set)
    try:
        stopped.wait(duration)
    finally:
        viewer.stop()


def check_screenshots(folder: str) -> None:
    """The screenshot folder must exist (a clear error now, not at the first click)."""
    import os

    if not os.path.isdir(folder):
        raise InputError("--screenshots: no such folder", folder)


def open_server(port: int, flag: str = "--port"):
    """The viewer's server on 127.0.0.1:``port``, or a clear error naming ``flag``."""
    from ..viewer.app import start_server

    try:
        return start_server(port)
    except OSError as error:
        raise InputError(f"{flag} {port}: cannot serve there ({error.strerror or error})"
                         ) from None


def run(args: argparse.Namespace) -> int:
    from ..evaluation.report import read_estimate
    from ..fusion.warmup import warm_up
    from ..io.source import open_recording
    from ..pipeline.offline import resolve_calibration
    from ..viewer.app import PlaybackViewer
    from ..viewer.playback import Player
    from .compiling import CompileNote
    from .fuse import fusion_config

    check_screenshots(args.screenshots)
    config = fusion_config(args)
    source = open_recording(args.inputs, **read_options(args))
    if not any(s.n_frames for s in source.streams()):
        raise InputError("the recording holds no frames: nothing to show", args.inputs[0])
    note = Note("view")
    try:
        calibration, calibrated = resolve_calibration(source, args.calibration, notify=note,
                                                      seconds=args.sample)
    finally:
        note(None)
    if calibrated:
        verdict = calibration.extra.get("quality", {}).get("verdict", "n/a")
        print(f"skelfuse view: no calibration given: calibrated from the skeletons "
              f"(verdict {verdict})", file=sys.stderr)
    fused = read_estimate(args.fused) if args.fused else None
    truth = source.truth
    if fused is None:
        warm_up(config, note=CompileNote("view"))
    player = Player(source, calibration, config, truth=truth, fused=fused)
    viewer = PlaybackViewer(open_server(args.port), player, screenshots=args.screenshots)
    viewer.on_screenshot = lambda path: print(f"skelfuse view: wrote {path}", file=sys.stderr,
                                              flush=True)
    print(f"skelfuse view: {len(source.cameras)} cameras, {len(player):,} ticks"
          f"{', ground truth' if truth is not None else ''}"
          f"{f', showing {args.fused}' if fused is not None else ''}; Ctrl-C ends",
          file=sys.stderr)
    serve_until_stopped(viewer, threading.Event(), args.duration)
    return EXIT_OK
