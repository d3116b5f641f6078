"""Compile time of the fusion kernels from a cold cache, with deferred linking and numba's
own way side by side.

Run from the project root:  python benchmarks/bench_compile.py [--rounds N] [--particle]

Each measurement is a fresh Python process with an empty ``NUMBA_CACHE_DIR`` (a temporary
folder, removed after), which fuses a short simulated recording with the Kalman kernel
(``--particle``: then with the particle kernel too, in the same process, as the demo does)
and reports the CPU seconds of each first fusion, which is nearly all compiling. The two ways
alternate, round after round, because this machine's speed drifts within the hour; compare
figures of one round, or the medians.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

_CHILD = """
import sys, time
from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.fuser import fuse_recording
from skelfuse.sim.simulate import simulate

recording = simulate("cmu_131_01", "front-3", "kinect2", 1).recording
for kind in sys.argv[1:]:
    config = FusionConfig().with_changes(filter={"kind": kind}, particles={"count": 64})
    begin = time.process_time()
    fuse_recording(recording, config=config)
    print(kind, time.process_time() - begin)
"""


def _measure(kinds: list[str], eager: bool) -> dict[str, float]:
    """CPU seconds of the first fusion with each of ``kinds``, in order, in one fresh
    process on an empty numba cache."""
    folder = tempfile.mkdtemp(prefix="skelfuse-bench-compile-")
    try:
        env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR",
                                                                "SKELFUSE_EAGER_LINKING")}
        env["NUMBA_CACHE_DIR"] = folder
        env["SKELFUSE_EAGER_LINKING"] = "1" if eager else "0"
        done = subprocess.run([sys.executable, "-c", _CHILD, *kinds], env=env,
                              capture_output=True, text=True, timeout=1800, check=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return {line.split()[0]: float(line.split()[1]) for line in done.stdout.splitlines()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="rounds of both ways (3)")
    parser.add_argument("--particle", action="store_true",
                        help="also the particle loop, compiled after the Kalman one")
    args = parser.parse_args()
    kinds = ["kalman", "particle"] if args.particle else ["kalman"]
    print(f"skelfuse compile benchmark — {time.strftime('%Y-%m-%d %H:%M')}, "
          f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    figures: dict[tuple[str, str], list[float]] = {}
    for round_ in range(1, args.rounds + 1):
        for way, eager in (("deferred linking", False), ("numba's own way", True)):
            seconds = _measure(kinds, eager)
            for kind, value in seconds.items():
                figures.setdefault((way, kind), []).append(value)
            shown = ", ".join(f"{kind} {value:.1f} s" for kind, value in seconds.items())
            print(f"  round {round_}, {way}: {shown} CPU", flush=True)
    for (way, kind), values in figures.items():
        print(f"  {kind}, {way}: median {statistics.median(values):.1f} s, "
              f"range {min(values):.1f}–{max(values):.1f} s over {len(values)} rounds")


if __name__ == "__main__":
    main()
