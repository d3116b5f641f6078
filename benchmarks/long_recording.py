"""An hour of two Azure Kinects through ``skelfuse fuse``: peak memory and wall time.

Run from the project root:  python benchmarks/long_recording.py [--seconds 3600] [--keep DIR]

The hour is made from the two real synchronised Azure Kinect sets of
``../shared/data/azure_kinect_dual`` (sets 01 and 02 in turn, each camera's timestamps moved
on by the same amount every repetition, so the pair stays in sync): two ``;``-separated Azure
CSV files of about 135 MB each, as the recorders write them. Without ``../shared`` the
benchmark says so and stops.

The command is run as a user would, in a child process (``skelfuse fuse master=… sub=… -o …``,
calibrating from the skeletons first); its peak resident memory comes from the kernel
(``ru_maxrss`` of the child) and its time is the wall time of the whole command: reading,
calibrating, fusing and writing. The target (issue 11) is 0.5 GB and 60 s on the project's
machine (2 cores, no GPU).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "azure_kinect_dual"


def make_long(folder: Path, seconds: float) -> list[Path]:
    """Write ``folder/master.csv`` and ``folder/sub.csv``: the real sets repeated for
    ``seconds`` of recording; returns the two paths."""
    outputs = []
    sets = ("01", "02")
    # each repetition moves both cameras' clocks on by the same step: the longer camera of
    # the set, plus a frame
    spans = {}
    for session in sets:
        ends = []
        for camera in ("master", "sub"):
            lines = (DATA / f"{session}_{camera}" / "positions_3d.csv").read_text().splitlines()
            ends.append(int(lines[-1].split(";", 1)[0]) - int(lines[1].split(";", 1)[0]))
        spans[session] = max(ends) + 33_333
    for camera in ("master", "sub"):
        path = folder / f"{camera}.csv"
        sources = {s: (DATA / f"{s}_{camera}" / "positions_3d.csv").read_text().splitlines()
                   for s in sets}
        origin = {s: int(sources[s][1].split(";", 1)[0]) for s in sets}
        with open(path, "w") as f:
            f.write(sources["01"][0] + "\n")
            shift, k = 0, 0
            while shift < seconds * 1e6:
                session = sets[k % 2]
                for line in sources[session][1:]:
                    stamp, rest = line.split(";", 1)
                    f.write(f"{int(stamp) - origin[session] + shift};{rest}\n")
                shift += spans[session]
                k += 1
        outputs.append(path)
    return outputs


def warm_up_for(fuse_argv: list[str]) -> None:
    """Compile the kernels ``skelfuse fuse fuse_argv`` runs into numba's cache first, so
    the timed run only loads them (its report says "loading the kernels")."""
    from skelfuse.commands.fuse import fusion_config
    from skelfuse.commands.main import build_parser
    from skelfuse.fusion.warmup import warm_up

    warm = warm_up(fusion_config(build_parser().parse_args(["fuse", *fuse_argv])))
    print(f"kernels {'compiled' if warm.compiled else 'loaded from the cache'} in "
          f"{warm.seconds:.1f} s (before the timed run)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--seconds", type=float, default=3600.0, help="recording length")
    parser.add_argument("--keep", metavar="DIR", help="build (or reuse) the files in DIR")
    parser.add_argument("fuse_args", nargs="*", help="more flags for skelfuse fuse (after --)")
    args = parser.parse_args()
    if not DATA.exists():
        print(f"long recording: {DATA} is absent; this benchmark needs the real Azure sets")
        return 0
    folder = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="skelfuse-hour-"))
    folder.mkdir(parents=True, exist_ok=True)
    master, sub = folder / "master.csv", folder / "sub.csv"
    if not (master.exists() and sub.exists()):
        start = time.perf_counter()
        make_long(folder, args.seconds)
        print(f"made {args.seconds:.0f} s of two Azure Kinects in {folder} "
              f"({time.perf_counter() - start:.0f} s)")
    size = (master.stat().st_size + sub.stat().st_size) / 1e6
    output = folder / "fused.csv"
    command = [sys.executable, "-m", "skelfuse", "fuse", f"master={master}", f"sub={sub}",
               "-o", str(output), *args.fuse_args]
    warm_up_for(command[4:])
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    sys.stderr.write(done.stderr)
    sys.stdout.write(done.stdout)
    if done.returncode != 0:
        print(f"skelfuse fuse failed with status {done.returncode}")
        return 1
    if peak <= before:
        print("(the peak memory of an earlier child hides this one's: run on its own)")
    print(f"long recording, {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores: "
          f"{args.seconds:.0f} s of two Azure Kinects ({size:.0f} MB of CSV): "
          f"skelfuse fuse took {seconds:.1f} s, peak memory {peak / 1024:.0f} MB; "
          f"output {output.stat().st_size / 1e6:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
