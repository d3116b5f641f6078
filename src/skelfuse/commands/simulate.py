"""``skelfuse simulate``."""

from __future__ import annotations

import argparse

from .common import EXIT_OK


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..sim.simulate import simulate_to_folder

    if args.dataset is not None:
        return _dataset(args)
    if args.rig is None:
        raise InputError("--rig is needed (or --dataset, for a folder of takes)")
    if args.takes is not None or args.rigs is not None or args.seconds is not None:
        raise InputError("--takes, --rigs and --seconds go with --dataset")
    args.sensor = args.sensor or "kinect2"

    written = simulate_to_folder(args.motion, args.rig, args.output, args.sensor, args.seed,
                                 export=args.export, people=args.people,
                                 overwrite=args.overwrite)
    print(f"simulated {args.rig} with {args.sensor} cameras (seed {args.seed}): "
          f"wrote {len(written)} files into {args.output}")
    return EXIT_OK


def _dataset(args: argparse.Namespace) -> int:
    """``--dataset ntu|nwucla``: a folder of takes for ``skelfuse batch``."""
    from ..errors import InputError
    from ..sim.takes import RIGS, simulate_dataset

    sensor = {"ntu": "kinect2", "nwucla": "kinect1"}[args.dataset]
    for flag, value, default in (("--rig", args.rig, None), ("--export", args.export, None),
                                 ("--people", args.people, 1),
                                 ("--sensor", args.sensor, sensor)):
        if value not in (default, None):
            raise InputError(f"{flag} does not go with --dataset {args.dataset} (its takes "
                             f"are {sensor} cameras in three-camera rigs, one person each)")
    written = simulate_dataset(args.output, args.dataset, args.rigs or 2, args.takes or 10,
                               seconds=args.seconds or 6.0, seed=args.seed, clip=args.motion,
                               overwrite=args.overwrite)
    rigs = ", ".join(RIGS[:args.rigs or 2])
    print(f"simulated {args.takes or 10} takes in each of {args.rigs or 2} rigs ({rigs}) with "
          f"{sensor} cameras, named as {args.dataset} (seed {args.seed}): wrote "
          f"{len(written)} files into {args.output}/takes, the truth into {args.output}/truth")
    return EXIT_OK
