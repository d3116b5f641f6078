"""``skelfuse simulate``."""

from __future__ import annotations

import argparse

from .common import EXIT_OK


def run(args: argparse.Namespace) -> int:
    from ..sim.simulate import simulate_to_folder

    written = simulate_to_folder(args.motion, args.rig, args.output, args.sensor, args.seed,
                                 export=args.export, people=args.people,
                                 overwrite=args.overwrite)
    print(f"simulated {args.rig} with {args.sensor} cameras (seed {args.seed}): "
          f"wrote {len(written)} files into {args.output}")
    return EXIT_OK

