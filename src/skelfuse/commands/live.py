"""``skelfuse live``: the hub (:mod:`skelfuse.live.hub`) with its sinks, recorder and status
display, until interrupted or ``--duration`` ends."""

from __future__ import annotations

import argparse
import os
import sys

from ..errors import InputError
from .common import EXIT_OK, on_stop_signals


def _checked(args: argparse.Namespace) -> None:
    from ..io.atomic import refuse_inputs

    for flag, value, low in (("--rate", args.rate, 0.0), ("--deadline", args.deadline, 0.0),
                             ("--stall", args.stall, 0.0), ("--calibrate-for",
                                                            args.calibrate_for, 0.0)):
        if not value > low:
            raise InputError(f"{flag} must be positive, got {value:g}")
    if args.duration is not None and args.duration <= 0:
        raise InputError(f"--duration must be positive, got {args.duration:g}")
    outputs = [o for o in (args.csv, args.record, args.save_calibration) if o]
    for output, extension, flag in ((args.csv, ".csv", "--csv"),
                                    (args.record, ".skf", "--record"),
                                    (args.save_calibration, ".json", "--save-calibration")):
        if output is None:
            continue
        refuse_inputs(output, [args.calibration, args.config])
        if os.path.splitext(output)[1].lower() != extension:
            raise InputError(f"{flag}: name the file {extension}", output)
    if len(set(outputs)) != len(outputs):
        raise InputError("--csv, --record and --save-calibration must name different files")
    if args.save_calibration and args.calibration:
        raise InputError("--save-calibration saves a live calibration; --calibration gives "
                         "one already")


def _live_defaults(config, args: argparse.Namespace):
    """Live reports each tick at once (``filter.fixed_lag`` 0): one frame of smoothing
    would add a frame period to every sample's latency. A ``--fixed-lag`` flag or a
    ``fixed_lag`` in the ``--config`` file says otherwise."""
    import tomllib

    if args.fixed_lag is not None:
        return config
    if args.config is not None:
        with open(args.config, "rb") as file:
            if "fixed_lag" in tomllib.load(file).get("filter", {}):
                return config
    return config.with_changes(filter={"fixed_lag": 0})


def _status_display(as_json: bool, console, shown: list[int]):
    """The once-a-second status: a JSON line on stdout with ``--status-json``; the table on
    stderr, redrawn in place on a terminal (``shown[0]``: its lines on screen, 0 once an
    event line has been printed below it), every ten seconds on a log."""
    from ..live.status import status_json, status_table

    def show(snapshot: dict) -> None:
        if as_json:
            console.out(status_json(snapshot))
        table = status_table(snapshot)
        if sys.stderr.isatty():
            up = f"\x1b[{shown[0]}F\x1b[J" if shown[0] else ""
            console.err(up + table)
            shown[0] = table.count("\n") + 1
        elif not as_json and int(snapshot["time"]) % 10 == 0:
            console.err(table)  # a log gets it every ten seconds

    return show


def run(args: argparse.Namespace) -> int:
    from ..io.calibration import read_calibration, write_calibration
    from ..live.console import Console
    from ..live.fused_stream import FusedStreamSink
    from ..live.hub import Hub, HubOptions
    from ..live.lsl import LslTransport
    from ..live.status import status_json
    from ..sinks.csv import CsvSink
    from .fuse import fusion_config

    _checked(args)
    config = _live_defaults(fusion_config(args), args)
    calibration = read_calibration(args.calibration) if args.calibration else None
    transport = LslTransport(args.lsl_config)
    sinks = [FusedStreamSink(transport, config.association.max_people)]
    if args.csv:
        sinks.append(CsvSink(args.csv))
    if args.websocket is not None:
        from ..live.websocket import WebSocketSink

        feed = WebSocketSink(args.websocket)
        try:  # the feed serves once fusion starts; a taken port is said now
            feed.bind()
        except OSError as error:
            raise InputError(f"--websocket {args.websocket}: cannot serve there "
                             f"({error.strerror or error})") from None
        sinks.append(feed)
    if args.vmc is not None:
        from ..sinks.vmc import VmcSink

        vmc = VmcSink(args.vmc, people=args.vmc_people)
        sinks.append(vmc)
        print(f"skelfuse live: VMC to {vmc.describe()}", file=sys.stderr)
    viewer = None
    if args.viewer is not None:
        from ..viewer.app import LiveViewer
        from .view import check_screenshots, open_server

        check_screenshots(args.screenshots)
        viewer = LiveViewer(open_server(args.viewer, "--viewer"), config,
                            retune=lambda changed, refused: hub.retune(changed, refused),
                            screenshots=args.screenshots)
        sinks.append(viewer)
    recorder = None
    if args.record:
        from ..live.recorder import LiveRecorder

        def recorder(cameras, calibration, config, skeleton):
            return LiveRecorder(args.record, cameras, calibration, config, skeleton)

    console = Console()
    shown = [0]  # lines of the status table on the terminal now

    def say(text: str) -> None:
        console.err(f"skelfuse live: {text}")
        shown[0] = 0  # the table is no longer the last thing on screen: draw it afresh

    def calibrated(result) -> None:
        quality = result.extra.get("quality", {})
        console.err(f"skelfuse live: calibrated {len(result.cameras)} cameras (verdict "
                    f"{quality.get('verdict', 'n/a')})")
        if args.save_calibration:
            write_calibration(result, args.save_calibration)
            console.err(f"skelfuse live: wrote {args.save_calibration}")

    def opened(sink) -> None:  # a network sink's address, once it serves
        if sink is viewer:
            viewer.attach(hub.fuser.cameras, hub.fuser.camera_skeletons, hub.calibration)
        elif getattr(sink, "url", None):
            console.out(f"websocket: {sink.url}")

    show = _status_display(args.status_json, console, shown)

    def status(snapshot: dict) -> None:
        show(snapshot)
        if viewer is not None:
            viewer.status(snapshot)

    options = HubOptions(calibration=calibration, cameras=args.camera, rate=args.rate,
                         deadline=args.deadline / 1e3, duration=args.duration,
                         stall=args.stall / 1e3, calibrate_for=args.calibrate_for,
                         config=config)
    hub = Hub(transport, options, sinks, recorder=recorder, say=say, status=status,
              on_calibrated=calibrated,
              events=(lambda event: console.out(status_json(event)))
              if args.status_json else None, on_open=opened,
              on_tick=None if viewer is None else viewer.tick)
    on_stop_signals(hub.stop)
    from ..fusion.warmup import warm_up
    from .compiling import CompileNote

    warm_up(config, note=CompileNote("live"))  # before any stream: the loop never waits on it
    if args.vmc is not None:
        from .compiling import warm_animation

        warm_animation("live")
    if viewer is not None:
        console.out(f"viewer: {viewer.url}")
    try:
        hub.run()
    finally:
        if viewer is not None:
            viewer.stop()
        console.close()
    summary = hub.summary()
    if args.status_json:
        print(status_json(summary), flush=True)
    latency = summary["latency_ms"]
    if latency["p50"] is not None:
        print(f"skelfuse live: latency from a tick's time to its publication: median "
              f"{latency['p50']:.1f} ms, 99th percentile {latency['p99']:.1f} ms; CPU "
              f"{100 * summary['cpu']:.0f} % of one core", file=sys.stderr)
    if not hub.cameras:
        print("skelfuse live: no camera stream was found (is a node running? on another "
              "machine, does discovery reach it? see --lsl-config); nothing was written",
              file=sys.stderr)
    elif hub.fuser is None:
        print("skelfuse live: stopped before fusing began; nothing was written",
              file=sys.stderr)
    print(f"skelfuse live: fused {hub.ticks:,} ticks, published {hub.published:,} frames",
          file=sys.stderr)
    return EXIT_OK
