"""The ``skelfuse`` command line. Each subcommand parses, calls one library function, reports.

Heavy modules are imported inside the subcommand that needs them, so ``skelfuse --help``
answers at once. Exit status: 0 success, 2 bad input or usage (one line on stderr), 1 anything
else.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from . import __version__

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_INPUT = 2

INPUT_HELP = "input files; NAME=PATH names the camera (default: the file's stem)"


def _cmd_info(args: argparse.Namespace) -> int:
    import json

    from .io import read_recording
    from .summary import describe_recording, format_report

    report = describe_recording(read_recording(args.files))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_report(report))
    return EXIT_OK


def _cmd_convert(args: argparse.Namespace) -> int:
    from .io import read_recording, write
    from .io.native import write_native

    recording = read_recording(args.inputs)
    if args.compress:
        write_native(recording, args.output, compress=True)
    else:
        write(recording, args.output)
    frames = sum(s.n_frames for s in recording.streams())
    print(f"wrote {args.output}: {len(recording.cameras)} camera(s), {frames} frames")
    return EXIT_OK


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .sim.simulate import simulate_to_folder

    written = simulate_to_folder(args.motion, args.rig, args.output, args.sensor, args.seed,
                                 export=args.export, people=args.people)
    print(f"simulated {args.rig} with {args.sensor} cameras (seed {args.seed}): "
          f"wrote {len(written)} files into {args.output}")
    return EXIT_OK


def _cmd_eval(args: argparse.Namespace) -> int:
    from .report import evaluate_files

    print(evaluate_files(args.estimate, args.truth, json_out=args.json))
    return EXIT_OK


#: ``skelfuse fuse`` flags of the particle filter -> their keys in the ``[particles]`` table.
PARTICLE_FLAGS = {"particles": "count", "resampler": "resampler", "estimator": "estimator",
                  "grid": "grid", "particle_gate": "outlier_gate", "threads": "threads",
                  "seed": "seed"}


def _fusion_config(args: argparse.Namespace):
    from .fusion.config import load_config

    config = load_config(args.config)
    from .errors import InputError

    given = [dest for dest in PARTICLE_FLAGS if getattr(args, dest) is not None]
    kind = args.filter or config.filter.kind
    if given and kind != "particle":
        raise InputError(f"--{given[0].replace('_', '-')} is a particle filter setting; add "
                         "--filter particle")
    if args.smooth and kind != "kalman":
        raise InputError(f"--smooth smooths the Kalman filter; it does not apply to "
                         f"--filter {kind}")
    motion = {"cv": "constant-velocity", "zv": "zero-velocity"}.get(args.motion, args.motion)
    changes = {
        "filter": {k: v for k, v in (("kind", args.filter), ("motion", motion),
                                     ("smooth", args.smooth or None)) if v is not None},
        "rule": {"rule": args.rule} if args.rule else {},
        "constraints": {"enabled": False} if args.no_constraints else {},
        "outliers": {"enabled": False} if args.no_outliers else {},
        "labels": {"mirror": tuple(args.mirror)} if args.mirror else {},
        "particles": {PARTICLE_FLAGS[dest]: getattr(args, dest) for dest in given},
    }
    if args.process_noise is not None:
        changes["filter"]["process_noise"] = args.process_noise
    if args.max_people is not None:
        changes["association"] = {"max_people": args.max_people}
    return config.with_changes(**changes)


def _progress_printer():
    if not sys.stderr.isatty():
        return None

    def show(done: int, total: int) -> None:
        width = 30
        filled = int(width * done / max(total, 1))
        end = "\n" if done >= total else ""
        print(f"\rfusing [{'#' * filled}{'.' * (width - filled)}] {done}/{total} frames",
              end=end, file=sys.stderr, flush=True)

    return show


def _cmd_fuse(args: argparse.Namespace) -> int:
    from .fusion.files import fuse_files

    config = _fusion_config(args)
    if config.filter.kind == "particle":
        from .fusion.pipeline import warm_up

        seconds, compiled = warm_up(config)
        how = "compiled (cached for later runs)" if compiled else "loaded from the cache"
        print(f"skelfuse fuse: particle filter kernels {how} in {seconds:.1f} s; "
              f"{config.particles.count} particles per joint", file=sys.stderr)
    result = fuse_files(args.inputs, args.output, calibration=args.calibration, config=config,
                        progress=_progress_printer())
    if result.calibrated_here:
        quality = result.calibration.extra["quality"]
        residuals = ", ".join(f"{pair} {entry['median_mm']} mm"
                              for pair, entry in quality["pairs"].items())
        print(f"skelfuse fuse: no calibration given: calibrated from the skeletons first "
              f"(verdict {quality['verdict']}; pair residual medians {residuals}; save one "
              "with skelfuse calibrate)", file=sys.stderr)
    estimate = result.estimate
    frames = estimate.timestamps.size
    rate = frames / result.seconds if result.seconds > 0 else float("inf")
    print(f"fused {len(result.cameras)} cameras into {estimate.person_ids.size} person(s), "
          f"{frames} frames ({config.rule.rule}, {config.filter.kind}"
          f"{', smoothed' if config.filter.smooth and config.filter.kind == 'kalman' else ''}; "
          f"{rate:,.0f} frames/s): "
          f"wrote {args.output}")
    return EXIT_OK


def _takes(inputs: list[str], by_stem: bool) -> list[list[str]]:
    """Inputs grouped into takes of one rig: a camera named twice starts a new take.

    With ``by_stem`` a file's camera is the last ``_`` part of its name (``a01_s01_e00_v01``
    is camera ``v01`` of take ``a01_s01_e00``), as the Northwestern-UCLA files are named.
    """
    import os

    from .errors import InputError
    from .io import parse_input

    takes: dict[str, list[str]] = {}
    order: list[list[str]] = []
    counts: dict[str, int] = {}
    for spec in inputs:
        name, path = parse_input(spec)
        stem = os.path.splitext(os.path.basename(path))[0]
        if by_stem and name is None:
            take, _, name = stem.rpartition("_")
            if not take:
                raise InputError("--takes needs file names like TAKE_CAMERA", path)
            takes.setdefault(take, []).append(f"{name}={path}")
            continue
        camera = name or stem
        index = counts.get(camera, 0)
        counts[camera] = index + 1
        while len(order) <= index:
            order.append([])
        order[index].append(f"{camera}={path}" if name is None else spec)
    return list(takes.values()) if by_stem else order


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from .calibrate import calibrate
    from .calibrate.quality import format_report
    from .calibration import write_calibration
    from .io import read_recording

    groups = _takes(args.inputs, args.takes)
    recordings = [read_recording(group) for group in groups]
    calibration = calibrate(recordings, args.reference, time_offsets=not args.no_time_offsets)
    write_calibration(calibration, args.output)
    quality = calibration.extra["quality"]
    offsets = {name: cam.time_offset for name, cam in calibration.cameras.items()}
    takes = f", {len(recordings)} takes" if len(recordings) > 1 else ""
    print(f"calibrated {len(calibration.cameras)} cameras from the skeletons{takes} in "
          f"{calibration.extra['seconds']:.1f} s (reference {calibration.extra['reference']}; "
          f"floor from the {calibration.extra['floor_method']}); residuals:")
    print(format_report(quality, offsets if len(recordings) == 1 else None))
    print(f"wrote {args.output}")
    return EXIT_OK


def _cmd_config(args: argparse.Namespace) -> int:
    from .fusion.config import defaults_toml, load_config

    print(defaults_toml(None if args.defaults else load_config(args.file)))
    return EXIT_OK


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    for line in run_demo(args.output):
        print(line, flush=True)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="skelfuse",
        description="Fuse the skeletons seen by several depth cameras into one skeleton per "
        "person.",
    )
    parser.add_argument("--version", action="version", version=f"skelfuse {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of failures")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    info = commands.add_parser("info", help="what recordings hold, and whether they are in sync")
    info.add_argument("files", nargs="+", metavar="FILE", help=INPUT_HELP)
    info.add_argument("--json", action="store_true", help="print the facts as JSON")
    info.set_defaults(run=_cmd_info)

    convert = commands.add_parser(
        "convert", help="convert between formats; OUT's extension picks the format",
        description="Convert recordings. OUT.csv: the per-camera CSV layout "
        "(frame,time,body,joint,x,y,z,camera,state); OUT.skeleton: NTU RGB+D (one Kinect v2 "
        "camera); OUT.skf (or any other extension): the native skelfuse recording.",
    )
    convert.add_argument("inputs", nargs="+", metavar="INPUT", help=INPUT_HELP)
    convert.add_argument("-o", "--output", required=True, metavar="OUT", help="output file")
    convert.add_argument("--compress", action="store_true",
                         help="deflate a native recording (smaller, slower to load)")
    convert.set_defaults(run=_cmd_convert)

    simulate = commands.add_parser(
        "simulate", help="real motion capture seen by a rig of simulated depth cameras",
        description="Simulate a rig of depth cameras watching a motion clip. Writes "
        "DIR/recording.skf (cameras, true calibration, ground truth), DIR/calibration.json "
        "and DIR/truth.csv; with --export one file per camera.",
    )
    simulate.add_argument("--motion", required=True, metavar="CLIP",
                          help="a BVH file or a shipped clip name (cmu_131_01)")
    simulate.add_argument("--rig", required=True, metavar="RIG",
                          help="front-1, thesis-90, thesis-facing, front-3, around-4, "
                          "azure-pair, random:SEED or ring:N")
    simulate.add_argument("--sensor", default="kinect2", choices=["kinect1", "kinect2", "azure"])
    simulate.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    simulate.add_argument("--people", type=int, default=1, help="people in the scene")
    simulate.add_argument("-o", "--output", required=True, metavar="DIR")
    simulate.add_argument("--export", choices=["skeleton", "csv"],
                          help="also write one .skeleton (Kinect v2) or .csv file per camera")
    simulate.set_defaults(run=_cmd_simulate)

    evaluate = commands.add_parser(
        "eval", help="judge fused skeletons against ground truth, beside the baselines")
    evaluate.add_argument("estimate", metavar="ESTIMATE", nargs="?",
                          help="fused skeletons (CSV: frame,time,body,joint,x,y,z); "
                          "leave out to judge the baselines alone")
    evaluate.add_argument("--truth", required=True, metavar="RECORDING",
                          help="a recording with ground truth (skelfuse simulate's .skf)")
    evaluate.add_argument("--json", metavar="OUT", help="also write every figure as JSON")
    evaluate.set_defaults(run=_cmd_eval)

    fuse = commands.add_parser(
        "fuse", help="fuse several cameras into one skeleton per person",
        description="Fuse the skeletons of several cameras. Writes the fused-skeleton CSV "
        "(frame,time,body,joint,x,y,z; world frame, metres). Without --calibration, a "
        "recording's own calibration is used, or one is computed from the skeletons.",
    )
    fuse.add_argument("inputs", nargs="+", metavar="INPUT", help=INPUT_HELP)
    fuse.add_argument("-o", "--output", required=True, metavar="OUT.csv")
    fuse.add_argument("--calibration", metavar="CALIB.json")
    fuse.add_argument("--config", metavar="FILE.toml", help="fusion parameters "
                      "(see skelfuse config --defaults); flags override it")
    fuse.add_argument("--filter", choices=["kalman", "particle", "none", "holt", "one-euro"],
                      help="the state estimator (holt and one-euro are baselines)")
    fuse.add_argument("--motion", choices=["constant-velocity", "zero-velocity", "cv", "zv"])
    fuse.add_argument("--rule", choices=["covariance", "sequential", "average",
                                         "weighted-average", "best-camera",
                                         "extended-best-camera"])
    fuse.add_argument("--process-noise", type=float, metavar="SCALE",
                      help="multiply every joint group's process noise (more: less lag)")
    fuse.add_argument("--no-constraints", action="store_true", help="no bone-length constraints")
    fuse.add_argument("--no-outliers", action="store_true", help="no innovation gating")
    fuse.add_argument("--mirror", action="append", metavar="CAM", default=[],
                      help="swap left and right of camera CAM first (repeatable)")
    fuse.add_argument("--smooth", action="store_true",
                      help="offline Rauch-Tung-Striebel smoothing (best accuracy, not live)")
    fuse.add_argument("--max-people", type=int, metavar="N")
    fuse.add_argument("--particles", type=int, metavar="N",
                      help="particle filter: particles per joint (default 5000)")
    fuse.add_argument("--resampler", choices=["systematic", "stratified", "residual",
                                              "multinomial"],
                      help="particle filter: resampling scheme (default systematic)")
    fuse.add_argument("--estimator", choices=["mean", "mode"],
                      help="particle filter: weighted mean (default) or histogram mode")
    fuse.add_argument("--grid", type=float, metavar="METRES",
                      help="particle filter: round particle positions to this grid "
                      "(the thesis's 0.01 or 0.001)")
    fuse.add_argument("--particle-gate", type=float, metavar="D2",
                      help="particle filter: particles further than this squared Mahalanobis "
                      "distance from the measurement get no weight (thesis 3.2.5; default off)")
    fuse.add_argument("--threads", type=int, metavar="N",
                      help="particle filter: threads (default: every core)")
    fuse.add_argument("--seed", type=int, metavar="N",
                      help="particle filter: random seed (default 0; runs repeat exactly)")
    fuse.set_defaults(run=_cmd_fuse)

    calibrate = commands.add_parser(
        "calibrate", help="each camera's pose from the user's own skeleton",
        description="Calibrate cameras from one person walking around where they can see "
        "them: clock offsets from the motion, each pair by RANSAC over frames (a camera "
        "seeing the back is read mirrored), all cameras refined together, then the floor. "
        "Writes the calibration JSON of INTERFACES.md with a quality report, and prints it. "
        "Several takes of one fixed rig calibrate together: name a camera again "
        "(v1=a.json v2=b.json v1=c.json v2=d.json) or use --takes.",
    )
    calibrate.add_argument("inputs", nargs="+", metavar="INPUT", help=INPUT_HELP)
    calibrate.add_argument("-o", "--output", required=True, metavar="CALIB.json")
    calibrate.add_argument("--reference", metavar="NAME",
                           help="the camera whose clock is the world clock and whose heading "
                           "is the world's z axis (default: the first)")
    calibrate.add_argument("--no-time-offsets", action="store_true",
                           help="trust the timestamps (hardware-synchronised cameras)")
    calibrate.add_argument("--takes", action="store_true",
                           help="inputs are takes of one rig named TAKE_CAMERA "
                           "(a01_s01_e00_v01.json: camera v01 of take a01_s01_e00)")
    calibrate.set_defaults(run=_cmd_calibrate)

    config = commands.add_parser("config", help="print fusion parameters as TOML")
    config.add_argument("--defaults", action="store_true", help="the built-in defaults")
    config.add_argument("file", nargs="?", metavar="FILE.toml",
                        help="print this file's effective parameters")
    config.set_defaults(run=_cmd_config)

    demo = commands.add_parser("demo", help="run the pipeline on built-in data, no files needed")
    demo.add_argument("-o", "--output", default="skelfuse-demo", metavar="DIR",
                      help="folder for the outputs (default: ./skelfuse-demo)")
    demo.set_defaults(run=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="skelfuse: %(message)s",
    )
    from .errors import InputError

    try:
        return args.run(args)
    except InputError as error:
        print(f"skelfuse {args.command}: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("skelfuse: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return EXIT_OK
    except OSError as error:
        # output folder missing, disk full, permission denied: the user can fix these
        where = f"{error.filename}: " if error.filename else ""
        print(f"skelfuse {args.command}: {where}{error.strerror or error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as error:
        if args.debug:
            raise
        print(f"skelfuse {args.command}: internal error: {type(error).__name__}: {error} "
              "(run with --debug for the traceback, and please report it)", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
