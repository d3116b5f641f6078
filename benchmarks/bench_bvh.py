"""BVH speed: parse, forward kinematics and ``load_motion`` on every clip in ../shared/data/bvh,
the shipped sample, and a long 120 fps clip (the CMU start–walk–stop tiled to 7200 frames,
one minute, written to a temporary folder).

Run from the project root:  python benchmarks/bench_bvh.py [--repeats N]

Prints one table of best-of-N wall-clock milliseconds and what each clip was detected as.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from skelfuse.sim.bvh import forward_kinematics, read_bvh, write_bvh
from skelfuse.sim.retarget import load_motion, shipped_clip_path

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def best_of(repeats: int, function, *args):
    """(smallest wall-clock milliseconds of ``repeats`` calls, the last result)."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function(*args)
        times.append(time.perf_counter() - start)
    return 1000 * min(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    clips = sorted(DATA.glob("bvh/*/*.bvh")) + [shipped_clip_path("cmu_131_01")]
    with tempfile.TemporaryDirectory() as folder:
        source = DATA / "bvh" / "cmu" / "131_01.bvh"
        if source.exists():
            motion = read_bvh(source)
            tiled = np.tile(motion.motion, (-(-7200 // motion.n_frames), 1))[:7200]
            long_clip = Path(folder) / "131_01_x7200.bvh"
            write_bvh(dataclasses.replace(motion, motion=tiled), long_clip, decimals=4)
            clips.append(long_clip)
        print(f"{'clip':44s} {'frames':>6s} {'parse':>7s} {'FK':>7s} {'load':>7s}  "
              "unit     stature")
        for path in clips:
            parse_ms, motion = best_of(args.repeats, read_bvh, path)
            fk_ms, _ = best_of(args.repeats, forward_kinematics, motion)
            load_ms, clip = best_of(args.repeats, load_motion, path)
            print(f"{path.name:44s} {motion.n_frames:6d} {parse_ms:7.1f} {fk_ms:7.1f} "
                  f"{load_ms:7.1f}  {clip.metadata['unit']:8s} {clip.metadata['stature']:.2f} m")


if __name__ == "__main__":
    main()
