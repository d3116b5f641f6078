"""The ``skelfuse`` command line: the parser of every subcommand, and the dispatch to its
module (``skelfuse fuse`` runs :func:`skelfuse.commands.fuse.run`), which calls one library
function and reports.

Command modules are imported only when their command runs, so ``skelfuse --help``
answers at once. Exit status: 0 success, 2 bad input or usage (one line on stderr), 1 anything
else. Every value is checked before any work starts; an output is never one of the inputs.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import math
import signal
import sys
from collections.abc import Sequence

from .. import __version__
from .common import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_OK, EXIT_TERMINATED

INPUT_HELP = "input files; NAME=PATH names the camera (default: the file's stem)"
#: The most people ``simulate`` places in a scene (what Kinect v2 and Azure Kinect track).
MAX_SIMULATED_PEOPLE = 6


class _Terminated(BaseException):
    """SIGTERM (or SIGHUP) arrived: unwinds like Ctrl-C, so temporary files are removed."""


def _terminate(signum, frame) -> None:
    raise _Terminated(signum)


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors as one line on stderr (exit status 2)."""

    def error(self, message: str):
        message = message.removeprefix("argument ")  # "--seed: must be ...", as elsewhere
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: {message} (see {self.prog} --help)\n")


# ----- value checks (argparse types): one message naming the flag's range ------------------

def _whole(low: int, high: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be from {low:,} to {high:,}, got {value:,}")
        return value
    parse.__name__ = "whole number"
    return parse


def _integer(text: str) -> int:
    """A whole number; its range is the configuration's to check (one message for the flag
    and the TOML key alike)."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


_SEED = _whole(0, 2**63 - 1)


# ----- the parser ------------------------------------------------------------------------------

def _reading(parser: argparse.ArgumentParser) -> None:
    """The flags of every command that reads camera recordings."""
    parser.add_argument("--max-range", type=_finite, default=20.0, metavar="METRES",
                        help="a tracked joint further than this from its camera (on any axis) "
                        "is a glitch (default 20)")
    parser.add_argument("--out-of-range", choices=["error", "drop"], default="error",
                        help="such a joint stops the command with an error naming its file "
                        "and frame (default), or is left out as not tracked")


def _sample_flag(parser: argparse.ArgumentParser, default: float = 120.0) -> None:
    parser.add_argument("--sample", type=_finite, default=default, metavar="SECONDS",
                        help="calibrate on at most this many seconds of a longer recording, "
                        f"in windows spread over it (default {default:g}; 0: all of it)")


def _fusion_flags(parser: argparse.ArgumentParser) -> None:
    """The filter, rule and --config flags of ``fuse``, which ``live`` shares."""
    parser.add_argument("--config", metavar="FILE.toml", help="fusion parameters "
                        "(see skelfuse config --defaults); flags override it")
    parser.add_argument("--filter", choices=["kalman", "particle", "none", "holt", "one-euro"],
                        help="the state estimator (holt and one-euro are baselines)")
    motions = ["constant-velocity", "zero-velocity", "cv", "zv"]
    parser.add_argument("--motion-model", choices=motions,
                        help="the filters' motion model (default constant-velocity)")
    parser.add_argument("--motion", choices=motions, dest="motion_alias",
                        help="deprecated: the old name of --motion-model")
    parser.add_argument("--rule", choices=["covariance", "sequential", "average",
                                           "weighted-average", "best-camera",
                                           "extended-best-camera"])
    parser.add_argument("--process-noise", type=_finite, metavar="SCALE",
                        help="multiply every joint group's process noise (more: less lag)")
    parser.add_argument("--fixed-lag", type=_integer, metavar="FRAMES",
                        help="frames of latency spent on smoothing: 1 (fuse's default) "
                        "smooths each tick with the next one's measurements, 0 (live's "
                        "default) reports at once, 2 to 10 smooth each tick backwards over "
                        "that many (steadier with noisy trackers; 3 is a good choice)")
    parser.add_argument("--no-constraints", action="store_true", help="no bone-length constraints")
    parser.add_argument("--no-outliers", action="store_true", help="no innovation gating")
    parser.add_argument("--mirror", action="append", metavar="CAM", default=[],
                        help="swap left and right of camera CAM first (repeatable)")
    parser.add_argument("--max-people", type=_integer, metavar="N",
                        help="follow at most N people at once (default 6)")
    parser.add_argument("--particles", type=_integer, metavar="N",
                        help="particle filter: particles per joint (default 5000)")
    parser.add_argument("--resampler", choices=["systematic", "stratified", "residual",
                                                "multinomial"],
                        help="particle filter: resampling scheme (default systematic)")
    parser.add_argument("--estimator", choices=["mean", "mode"],
                        help="particle filter: weighted mean (default) or histogram mode")
    parser.add_argument("--grid", type=_finite, metavar="METRES",
                        help="particle filter: round particle positions to this grid "
                        "(the thesis's 0.01 or 0.001)")
    parser.add_argument("--particle-gate", type=_finite, metavar="D2",
                        help="particle filter: particles further than this squared Mahalanobis "
                        "distance from the measurement get no weight (thesis 3.2.5; default off)")
    parser.add_argument("--threads", type=_integer, metavar="N",
                        help="particle filter: threads (default: every core)")
    parser.add_argument("--seed", type=_integer, metavar="N",
                        help="particle filter: random seed (default 0; runs repeat exactly)")


def _bones_flag(parser: argparse.ArgumentParser) -> None:
    """Where an offline fusion takes bone lengths from."""
    parser.add_argument("--bones", choices=["recording", "running"],
                        help="each person's bone lengths: learned from the whole recording "
                        "and held from the first frame (recording, the default), or learned "
                        "as the recording goes, as live does (running)")


def _fuses_as_fuse_does(parser: argparse.ArgumentParser, run: str, *,
                        whole: bool = True) -> None:
    """The flags of a command that fuses recordings as ``fuse`` does (but for ``--smooth``,
    which only ``fuse`` offers; and ``--bones`` only where the whole recording is fused
    before anything is shown, ``whole``), and the command to run."""
    _fusion_flags(parser)
    if whole:
        _bones_flag(parser)
    _sample_flag(parser)
    _reading(parser)
    parser.set_defaults(run=run, smooth=False)


def _lsl_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--lsl-config", metavar="FILE", help="liblsl configuration file, or "
                        "'loopback' for the shipped one that keeps discovery on this machine "
                        "(default: liblsl's own rules, LSLAPICFG, else the local network)")


def _live_parsers(commands) -> None:
    """``skelfuse node`` and ``skelfuse live`` (INTERFACES.md, "Live")."""
    node = commands.add_parser(
        "node", help="publish cameras as live Lab Streaming Layer streams",
        description="Publish each camera as an LSL MoCap stream: recordings replayed at their "
        "own pace (INPUT...), a simulated rig (--simulate), or an Azure Kinect or Orbbec Femto "
        "(--azure). Runs until interrupted, --duration ends, or (replays without --loop) the "
        "recording ends.")
    node.add_argument("inputs", nargs="*", metavar="INPUT", help=INPUT_HELP)
    node.add_argument("--loop", action="store_true", help="replay again and again")
    node.add_argument("--speed", type=_finite, default=1.0, metavar="X",
                      help="replay at X times the recorded pace (default 1)")
    node.add_argument("--camera", action="append", default=[], metavar="NAME",
                      help="publish only this camera of the recording (repeatable)")
    node.add_argument("--simulate", action="store_true",
                      help="a simulated rig watching a motion clip, looped")
    node.add_argument("--motion", default="cmu_131_01", metavar="CLIP",
                      help="--simulate: a BVH file or shipped clip (default cmu_131_01)")
    node.add_argument("--rig", default="around-4", metavar="RIG",
                      help="--simulate: the rig (as skelfuse simulate; default around-4)")
    node.add_argument("--sensor", default="kinect2", choices=["kinect1", "kinect2", "azure"])
    node.add_argument("--people", type=_whole(1, MAX_SIMULATED_PEOPLE), default=1)
    node.add_argument("--seed", type=_SEED, default=0, help="--simulate: random seed")
    node.add_argument("--azure", action="store_true",
                      help="an Azure Kinect or Orbbec Femto through the Body Tracking SDK "
                      "(pip install 'skelfuse[azure]')")
    node.add_argument("--device", type=_whole(0, 63), default=0,
                      help="--azure: the device index (default 0)")
    node.add_argument("--orbbec", action="store_true",
                      help="--azure: an Orbbec Femto through Orbbec's K4A wrapper")
    node.add_argument("--latency", type=_finite, default=0.0, metavar="S",
                      help="--azure: seconds of body-tracking latency to take off each "
                      "stamp (default 0: unknown, not compensated)")
    node.add_argument("--duration", type=_finite, metavar="S", help="stop after S seconds")
    _lsl_flag(node)
    _reading(node)
    node.set_defaults(run="node")

    live = commands.add_parser(
        "live", help="the hub: fuse live camera streams on a deadline",
        description="Find the MoCap streams on the network, map their clocks, group frames "
        "on a deadline at the fusion rate, fuse them with every filter and rule fuse has, and "
        "publish the fused people as the LSL stream 'skelfuse' (plus --csv, --websocket, "
        "--vmc, --record). Without --calibration, calibrates from the user walking first.")
    live.add_argument("--calibration", metavar="CALIB.json")
    live.add_argument("--calibrate-for", type=_finite, default=60.0, metavar="S",
                      help="without --calibration: collect S seconds of walking, then "
                      "calibrate (default 60)")
    live.add_argument("--save-calibration", metavar="OUT.json",
                      help="write the live calibration here")
    live.add_argument("--camera", action="append", default=[], metavar="NAME",
                      help="use this stream (repeatable; default: every MoCap stream)")
    live.add_argument("--rate", type=_finite, default=30.0, metavar="HZ",
                      help="fused ticks per second (default 30)")
    live.add_argument("--deadline", type=_finite, default=40.0, metavar="MS",
                      help="fuse a tick this long after its time, whoever is missing "
                      "(default 40)")
    live.add_argument("--stall", type=_finite, default=200.0, metavar="MS",
                      help="a camera silent this long is lost (default 200)")
    live.add_argument("--duration", type=_finite, metavar="S", help="stop after S seconds")
    live.add_argument("--record", metavar="OUT.skf",
                      help="record every camera frame, the calibration and the output")
    live.add_argument("--csv", metavar="OUT.csv", help="also write the fused CSV")
    live.add_argument("--websocket", type=_whole(0, 65535), metavar="PORT",
                      help="serve a WebSocket JSON feed on 127.0.0.1:PORT (0: any free)")
    _vmc_flags(live)
    live.add_argument("--status-json", action="store_true",
                      help="print the status as one JSON line a second on stdout")
    live.add_argument("--viewer", type=_whole(0, 65535), nargs="?", const=0, metavar="PORT",
                      help="serve the browser viewer on 127.0.0.1:PORT (default: any free "
                      "port; pip install 'skelfuse[viewer]')")
    _screenshot_flag(live)
    _fusion_flags(live)
    _lsl_flag(live)
    live.set_defaults(run="live", smooth=False)


def _vmc_flags(parser: argparse.ArgumentParser, required: bool = False) -> None:
    parser.add_argument("--vmc", nargs="?", const="127.0.0.1:39539", required=required,
                        metavar="HOST:PORT", help="send the fused people to avatars as VMC "
                        "(OSC over UDP; Unity, Unreal, VSeeFace; default 127.0.0.1:39539)")
    parser.add_argument("--vmc-people", type=_whole(1, 64), default=1, metavar="N",
                        help="VMC: up to N avatars, one port each from PORT (default 1)")


def _animation_parsers(commands) -> None:
    """``skelfuse export`` and ``skelfuse stream`` (INTERFACES.md, "Live")."""
    export = commands.add_parser(
        "export", help="fused people as BVH animation, C3D or TRC markers",
        description="Write each person's motion as OUT.bvh (bone rotations on the person's "
        "own rest skeleton: Blender, MotionBuilder), OUT.c3d or OUT.trc (one marker per "
        "joint: OpenSim, Visual3D, Nexus); several people go to OUT_person<ID>.EXT. INPUT is "
        "a fused CSV, or camera recordings (native, live, or camera files), fused first as "
        "fuse would.")
    export.add_argument("inputs", nargs="+", metavar="INPUT", help=INPUT_HELP)
    export.add_argument("-o", "--output", required=True, metavar="OUT.bvh|OUT.c3d|OUT.trc")
    export.add_argument("--person", type=_whole(0, 2**62), metavar="ID",
                        help="export this person only, to OUT itself")
    export.add_argument("--units", choices=["m", "cm", "mm"],
                        help="length unit (default: m for BVH, mm for C3D and TRC)")
    export.add_argument("--calibration", metavar="CALIB.json")
    _fuses_as_fuse_does(export, "export")

    stream = commands.add_parser(
        "stream", help="replay fused people to avatars over VMC, at their own pace",
        description="Send a fused CSV's people, or a live recording's (its ticks fused "
        "again as fuse would), as VMC frames (OSC over UDP), paced by their timestamps: what "
        "skelfuse live --vmc sent, byte for byte, when the file is its --csv or --record. "
        "Runs until the file ends (or, with --loop, until interrupted).")
    stream.add_argument("input", metavar="FUSED.csv|SESSION.skf")
    _vmc_flags(stream, required=True)
    stream.add_argument("--speed", type=_finite, default=1.0, metavar="X",
                        help="replay at X times the recorded pace (default 1)")
    stream.add_argument("--loop", action="store_true", help="replay again and again")
    stream.set_defaults(run="stream")


def _batch_parser(commands) -> None:
    """``skelfuse batch`` (INTERFACES.md, "Commands")."""
    batch = commands.add_parser(
        "batch", help="calibrate and fuse every take of a dataset folder, on Dask",
        description="Group the files of INPUT_DIR into takes and rigs by their names, "
        "calibrate each rig once from its takes, fuse every take, and write OUT_DIR/RIG/"
        "TAKE.csv, its calibration and a line of OUT_DIR/summary.csv. Takes already done are "
        "skipped, so an interrupted batch resumes; a bad take is listed as failed and the "
        "batch goes on. Exit status 0 when every take fused, 2 when some failed.")
    batch.add_argument("input", metavar="INPUT_DIR", help="the dataset folder (searched "
                       "through its sub-folders)")
    batch.add_argument("-o", "--output", required=True, metavar="OUT_DIR",
                       help="the output folder (made if missing)")
    naming = batch.add_mutually_exclusive_group()
    naming.add_argument("--scheme", choices=["ntu", "nwucla"],
                        help="the dataset's naming (default: whichever names more files)")
    naming.add_argument("--pattern", metavar="P", help="a naming of your own, such as "
                        "'{rig}/{take}_{camera}.csv' (fields {rig}, {take}, {camera}; * any "
                        "text within a folder or file name)")
    batch.add_argument("--engine", choices=["dask", "serial"], default="dask",
                       help="dask (default: a local cluster, or --scheduler's) or serial "
                       "(this process, no Dask)")
    batch.add_argument("--workers", type=_whole(1, 4096), metavar="N",
                       help="local cluster: worker processes, one take each at a time "
                       "(default: one per core)")
    batch.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                       help="use a running Dask cluster (see docs/batch.md)")
    batch.add_argument("--dashboard", default="127.0.0.1:8787", metavar="HOST:PORT",
                       help="local cluster: where Dask's dashboard listens (default "
                       "127.0.0.1:8787, another port if taken)")
    batch.add_argument("--no-dashboard", action="store_true", help="no dashboard")
    batch.add_argument("--dry-run", action="store_true",
                       help="list the rigs and takes found, and what is left to do; fuse nothing")
    batch.add_argument("--format", choices=["csv", "skf"], default="csv",
                       help="each take's fused people: the fused CSV (default) or a .skf")
    batch.add_argument("--calibration", metavar="CALIB.json",
                       help="fuse every take with this calibration instead of calibrating "
                       "each rig")
    batch.add_argument("--sample", type=_finite, default=120.0, metavar="SECONDS",
                       help="calibrate a rig from its takes spread over it, as many as make "
                       "this many seconds (default 120; 0: all of them)")
    batch.add_argument("--redo", action="store_true", help="fuse every take again, even "
                       "those done before")
    _fusion_flags(batch)
    batch.add_argument("--smooth", action="store_true",
                       help="offline Rauch-Tung-Striebel smoothing (best accuracy)")
    _bones_flag(batch)
    _reading(batch)
    batch.set_defaults(run="batch")


def _screenshot_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--screenshots", default=".", metavar="DIR",
                        help="the viewer's screenshot button writes PNGs here (default: the "
                        "current folder)")


def _view_parser(commands) -> None:
    """``skelfuse view`` (INTERFACES.md, "Viewer")."""
    view = commands.add_parser(
        "view", help="see a recording in 3D in the browser, fused as it plays",
        description="Serve the browser viewer on 127.0.0.1 for a recording: each camera's "
        "skeletons, the fused people (fused as it plays, retunable from the page), the ground "
        "truth where the recording has one, the camera frusta; play, pause, speed, steps, "
        "scrubbing and a loop range. Prints 'viewer: URL' and runs until interrupted. "
        "pip install 'skelfuse[viewer]'.")
    view.add_argument("inputs", nargs="+", metavar="INPUT", help=INPUT_HELP)
    view.add_argument("--calibration", metavar="CALIB.json")
    view.add_argument("--fused", metavar="FUSED.csv",
                      help="show this fused result instead of fusing here")
    view.add_argument("--port", type=_whole(0, 65535), default=0,
                      help="serve on 127.0.0.1:PORT (default 0: any free port)")
    view.add_argument("--duration", type=_finite, metavar="S", help="stop after S seconds")
    _screenshot_flag(view)
    _fuses_as_fuse_does(view, "view", whole=False)  # fused as it is watched, as live


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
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
    _reading(info)
    info.set_defaults(run="info")

    convert = commands.add_parser(
        "convert", help="convert between formats; OUT's extension picks the format",
        description="Convert recordings. OUT.csv: the per-camera CSV layout "
        "(frame,time,body,joint,x,y,z,camera,state); OUT.skeleton: NTU RGB+D (one Kinect v2 "
        "camera); OUT.skf: the native skelfuse recording. Other extensions are refused. "
        "'-' writes to standard output (CSV unless --to says otherwise).",
    )
    convert.add_argument("inputs", nargs="+", metavar="INPUT", help=INPUT_HELP)
    convert.add_argument("-o", "--output", required=True, metavar="OUT", help="output file")
    convert.add_argument("--to", choices=["csv", "skeleton", "skf"],
                         help="the format, for an output whose name does not say (-, a FIFO)")
    convert.add_argument("--compress", action="store_true",
                         help="deflate a native recording (smaller, slower to load)")
    _reading(convert)
    convert.set_defaults(run="convert")

    simulate = commands.add_parser(
        "simulate", help="real motion capture seen by a rig of simulated depth cameras",
        description="Simulate a rig of depth cameras watching a motion clip. Writes "
        "DIR/recording.skf (cameras, true calibration, ground truth), DIR/calibration.json "
        "and DIR/truth.csv; with --export one file per camera. DIR must be new or empty "
        "(or --overwrite); its parent folder must exist. The folder is built beside DIR and "
        "moved into place, so it is never half written.",
    )
    simulate.add_argument("--motion", required=True, metavar="CLIP",
                          help="a BVH file or a shipped clip name (cmu_131_01)")
    simulate.add_argument("--rig", metavar="RIG",
                          help="front-1, thesis-90, thesis-facing, front-3, around-4, "
                          "azure-pair, random:SEED or ring:N (1 to 16)")
    simulate.add_argument("--sensor", choices=["kinect1", "kinect2", "azure"],
                          help="the cameras (default kinect2)")
    simulate.add_argument("--seed", type=_SEED, default=0, help="random seed (default 0)")
    simulate.add_argument("--people", type=_whole(1, MAX_SIMULATED_PEOPLE), default=1,
                          help=f"people in the scene, 1 to {MAX_SIMULATED_PEOPLE} (default 1)")
    simulate.add_argument("-o", "--output", required=True, metavar="DIR")
    simulate.add_argument("--export", choices=["skeleton", "csv"],
                          help="also write one .skeleton (Kinect v2) or .csv file per camera")
    simulate.add_argument("--overwrite", action="store_true",
                          help="replace DIR and everything in it")
    simulate.add_argument("--dataset", choices=["ntu", "nwucla"],
                          help="instead: a folder of takes for skelfuse batch, named as NTU "
                          "RGB+D (Kinect v2 .skeleton) or Northwestern-UCLA (Kinect v1 CSV) "
                          "name theirs, in DIR/takes, their truth in DIR/truth")
    simulate.add_argument("--rigs", type=_whole(1, 4), metavar="N",
                          help="--dataset: rigs of three cameras (1 to 4, default 2)")
    simulate.add_argument("--takes", type=_whole(1, 10_000), metavar="N",
                          help="--dataset: takes per rig (default 10)")
    simulate.add_argument("--seconds", type=_finite, metavar="S",
                          help="--dataset: seconds per take (default 6)")
    simulate.set_defaults(run="simulate")

    evaluate = commands.add_parser(
        "eval", help="judge fused skeletons against ground truth, beside the baselines")
    evaluate.add_argument("estimate", metavar="ESTIMATE", nargs="?",
                          help="fused skeletons (CSV: frame,time,body,joint,x,y,z); "
                          "leave out to judge the baselines alone")
    evaluate.add_argument("--truth", required=True, metavar="RECORDING",
                          help="a recording with ground truth (skelfuse simulate's .skf)")
    evaluate.add_argument("--json", metavar="OUT", help="also write every figure as JSON")
    _reading(evaluate)
    evaluate.set_defaults(run="evaluate")

    report = commands.add_parser(
        "report", help="one self-contained HTML page of figures of a fusion",
        description="Fuse the cameras (or read --fused) and write one HTML page with every "
        "figure embedded: each joint's error, a joint's trajectory, left/right labels, each "
        "camera's share and weight, the update rules, particles against error, bone "
        "lengths. The figures that need ground truth need --truth (or inputs that carry it).")
    report.add_argument("inputs", nargs="+", metavar="INPUT",
                        help="camera recordings (PATH or NAME=PATH), as fuse takes them")
    report.add_argument("-o", "--output", required=True, metavar="REPORT.html")
    report.add_argument("--truth", metavar="RECORDING",
                        help="a recording with ground truth (skelfuse simulate's .skf)")
    report.add_argument("--fused", metavar="FUSED.csv",
                        help="a fusion already made (skelfuse fuse's CSV) instead of fusing")
    report.add_argument("--calibration", metavar="CALIB.json")
    report.add_argument("--joint", metavar="NAME",
                        help="the joint whose trajectory is drawn (default the right hand)")
    report.add_argument("--person", type=_integer, metavar="ID",
                        help="the fused person the figures are of (default: the one "
                        "estimated in the most frames)")
    report.add_argument("--title", default="skelfuse report")
    report.add_argument("--seconds", type=_finite, metavar="S",
                        help="report on the first S seconds (default: all, up to 600)")
    _fusion_flags(report)
    _bones_flag(report)
    _reading(report)
    report.set_defaults(run="report", smooth=False)

    fuse = commands.add_parser(
        "fuse", help="fuse several cameras into one skeleton per person",
        description="Fuse the skeletons of several cameras. Writes the fused-skeleton CSV "
        "(frame,time,body,joint,x,y,z; world frame, metres) as it goes, so a recording of "
        "any length fuses in bounded memory. Without --calibration, a recording's own "
        "calibration is used, or one is computed from the skeletons.",
    )
    fuse.add_argument("inputs", nargs="+", metavar="INPUT", help=INPUT_HELP)
    fuse.add_argument("-o", "--output", required=True, metavar="OUT.csv|OUT.skf",
                      help="the fused CSV (- for standard output), or a .skf recording of "
                           "the fused people at full precision, with their calibration")
    fuse.add_argument("--calibration", metavar="CALIB.json")
    _fusion_flags(fuse)
    fuse.add_argument("--smooth", action="store_true",
                      help="offline Rauch-Tung-Striebel smoothing (best accuracy, not live)")
    _bones_flag(fuse)
    _sample_flag(fuse)
    _reading(fuse)
    fuse.set_defaults(run="fuse")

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
    _sample_flag(calibrate)
    _reading(calibrate)
    calibrate.set_defaults(run="calibrate")

    config = commands.add_parser("config", help="print fusion parameters as TOML")
    config.add_argument("--defaults", action="store_true", help="the built-in defaults")
    config.add_argument("file", nargs="?", metavar="FILE.toml",
                        help="print this file's effective parameters")
    config.set_defaults(run="config")

    _live_parsers(commands)
    _view_parser(commands)
    _animation_parsers(commands)
    _batch_parser(commands)

    demo = commands.add_parser("demo", help="run the pipeline on built-in data, no files needed")
    demo.add_argument("-o", "--output", default="skelfuse-demo", metavar="DIR",
                      help="folder for the outputs (default: ./skelfuse-demo; its parent "
                      "folder must exist)")
    demo.set_defaults(run="demo")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # --help, --version, or a usage error already printed
        return stop.code if isinstance(stop.code, int) else EXIT_BAD_INPUT
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="skelfuse: %(message)s",
    )
    from ..errors import InputError

    handlers = {}
    for name in ("SIGTERM", "SIGHUP"):
        # (ValueError: not the main thread, as in a test runner's worker)
        with contextlib.suppress(AttributeError, ValueError):
            handlers[name] = signal.signal(getattr(signal, name), _terminate)
    try:
        return importlib.import_module(f"{__package__}.{args.run}").run(args)
    except InputError as error:
        print(f"skelfuse {args.command}: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("skelfuse: interrupted", file=sys.stderr)
        return 130
    except _Terminated:
        print("skelfuse: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except BrokenPipeError:
        return EXIT_OK
    except MemoryError:
        print(f"skelfuse {args.command}: out of memory (use smaller settings, or split the "
              "input)", file=sys.stderr)
        return EXIT_BAD_INPUT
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
    finally:
        for name, handler in handlers.items():
            signal.signal(getattr(signal, name), handler)


if __name__ == "__main__":
    sys.exit(main())
