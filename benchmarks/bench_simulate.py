"""Simulator speed: frames per second of a whole rig, clip loading included.

Run from the project root:  python benchmarks/bench_simulate.py
"""

from __future__ import annotations

import os
import platform
import time

from skelfuse.sim.retarget import load_motion
from skelfuse.sim.simulate import simulate


def main() -> None:
    clip = "cmu_131_01"
    frames = len(load_motion(clip).timestamps)
    print(f"skelfuse simulator benchmark — {time.strftime('%Y-%m-%d')}, {platform.machine()}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}; clip {clip}, "
          f"{frames} frames")
    for rig in ("front-1", "thesis-90", "front-3", "around-4"):
        for sensor in ("kinect2", "azure"):
            simulate(clip, rig, sensor, 0)  # warm caches
            best = min(_timed(clip, rig, sensor, seed) for seed in range(5))
            cameras = len(simulate(clip, rig, sensor, 0).recording.cameras)
            print(f"  {rig:13s} {sensor:8s} {cameras} cameras: {frames / best:8.0f} frames/s "
                  f"({1000 * best:.0f} ms)")


def _timed(clip: str, rig: str, sensor: str, seed: int) -> float:
    start = time.perf_counter()
    simulate(clip, rig, sensor, seed)
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
