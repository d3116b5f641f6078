"""``skelfuse node``: publish recordings, a simulated rig or an Azure Kinect as live MoCap
streams (:mod:`skelfuse.live.node`)."""

from __future__ import annotations

import argparse
import sys
import threading

from ..errors import InputError
from .common import EXIT_OK, on_stop_signals, read_options


def run(args: argparse.Namespace) -> int:
    from ..live.lsl import LslTransport

    sources = [bool(args.inputs), args.simulate, args.azure]
    if sum(sources) != 1:
        raise InputError("give recordings to replay, or --simulate, or --azure (one of them)")
    if args.duration is not None and args.duration <= 0:
        raise InputError(f"--duration must be positive, got {args.duration:g}")
    transport = LslTransport(args.lsl_config)
    stop = threading.Event()  # SIGINT, SIGTERM: the outlets closed, exit status 0
    on_stop_signals(stop.set)
    if args.azure:
        from ..live.node import run_azure

        pushed = run_azure(transport, device=args.device, orbbec=args.orbbec,
                           latency=args.latency, duration=args.duration, stop=stop.is_set)
    else:
        from ..live.node import replay

        if args.simulate:
            from ..sim.simulate import simulate

            recording = simulate(args.motion, args.rig, args.sensor, args.seed,
                                 people=args.people).recording
            loop, model = True, f"simulated {args.sensor}"
        else:
            from ..io import read_recording

            recording = read_recording(args.inputs, **read_options(args))
            loop, model = args.loop, "replay"
        pushed = replay(transport, recording, speed=args.speed, loop=loop,
                        duration=args.duration, model=model, cameras=args.camera,
                        stop=stop.is_set)
    print(f"skelfuse node: published {pushed:,} frames", file=sys.stderr)
    return EXIT_OK
