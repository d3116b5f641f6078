"""Fusion speed: the online step (ms per tick) and offline frames per second.

Run from the project root:  python benchmarks/bench_fusion.py [--fixed-lag N]

Online: ``Fuser.step`` on every tick of simulated four- and eight-camera recordings (Kinect v2, 25
joints), median and 95th percentile. Offline: ``Fuser.run`` over three cameras, frames per
second, the recording repeated to about a minute so fixed costs do not dominate. The numba
kernel's one-time compile (cached on disk after the first run) is reported separately.

``--relative``: the offline run is also timed against a fixed compiled loop run right after
each pass, and the median ratio printed. On a machine whose speed drifts (this project's
varies by 1.5× within the hour) the ratio compares two versions of the kernel where
frames per second cannot: run it for each, and compare the ratios.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.fuser import Fuser
from skelfuse.fusion.observe import CameraFrame, frames_from_recording
from skelfuse.fusion.warmup import warm_up
from skelfuse.model.recording import CameraStream, Recording
from skelfuse.sim.simulate import simulate


def _longer(recording: Recording, times: int) -> Recording:
    """The recording played ``times`` times back to back (timestamps continued)."""
    streams = []
    for stream in recording.streams():
        period = float(np.median(np.diff(stream.timestamps)))
        span = stream.timestamps[-1] - stream.timestamps[0] + period
        streams.append(CameraStream(
            stream.name, stream.skeleton,
            np.concatenate([stream.timestamps + k * span for k in range(times)]),
            np.concatenate([stream.positions] * times), np.concatenate([stream.states] * times),
            np.concatenate([stream.body_ids] * times)))
    return Recording.from_streams(streams, calibration=recording.calibration)


def _step_times(fuser: Fuser, recording: Recording) -> np.ndarray:
    """Milliseconds per ``Fuser.step`` over every tick of ``recording``, three passes."""
    raw = frames_from_recording(recording, recording.calibration)
    times = []
    for _ in range(3):
        fuser.reset()
        for k, tick in enumerate(raw.tick_times):
            frameset = {name: CameraFrame(raw.positions[c][k], raw.states[c][k],
                                          raw.body_ids[c][k])
                        for c, name in enumerate(raw.cameras)}
            begin = time.perf_counter()
            fuser.step(tick, frameset)
            times.append(time.perf_counter() - begin)
    return np.array(times) * 1000


def _reference_loop(values: np.ndarray, rounds: int) -> float:
    """A fixed scalar workload, compiled: the yardstick of ``--relative``."""
    total = 0.0
    for k in range(rounds):
        for i in range(values.shape[0]):
            total += values[i] * values[(i * 7 + k) % values.shape[0]]
    return total


def _relative(fuser: Fuser, recording: Recording) -> float:
    """Median over 25 passes of (offline run time) / (reference loop time)."""
    from numba import njit

    loop = njit(_reference_loop)
    values = np.random.default_rng(0).random(4096)
    loop(values, 1)
    ratios = []
    for _ in range(25):
        fuser.reset()
        begin = time.perf_counter()
        fuser.run(recording)
        run = time.perf_counter() - begin
        begin = time.perf_counter()
        loop(values, 30)
        ratios.append(run / (time.perf_counter() - begin))
    return statistics.median(ratios)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--relative", action="store_true",
                        help="also time the offline run against a fixed compiled loop")
    parser.add_argument("--fixed-lag", type=int, default=1, metavar="FRAMES",
                        help="the fixed lag every fuser runs with (default 1)")
    args = parser.parse_args()
    config = FusionConfig().with_changes(filter={"fixed_lag": args.fixed_lag})
    print(f"skelfuse fusion benchmark — {time.strftime('%Y-%m-%d')}, {platform.machine()}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"  fixed lag {args.fixed_lag} frame(s)")
    warm = warm_up(config)
    print(f"  kernels {'compiled' if warm.compiled else 'loaded from the cache'} in "
          f"{warm.seconds:.2f} s (before any timing)")
    four = simulate("cmu_131_01", "around-4", "kinect2", 0).recording
    fuser = Fuser(four.camera_names, [s.skeleton for s in four.streams()], four.calibration,
                  config)
    fuser.run(four)  # the first run of a fuser allocates what later runs reuse

    times = _step_times(fuser, four)
    print(f"  online step, 4 cameras × 25 joints: median {np.median(times):.3f} ms, "
          f"p95 {np.percentile(times, 95):.3f} ms")
    eight = simulate("cmu_131_01", "ring:8", "kinect2", 0).recording
    times = _step_times(Fuser(eight.camera_names, [s.skeleton for s in eight.streams()],
                              eight.calibration, config), eight)
    print(f"  online step, 8 cameras × 25 joints: median {np.median(times):.3f} ms, "
          f"p95 {np.percentile(times, 95):.3f} ms")

    three = _longer(simulate("cmu_131_01", "front-3", "kinect2", 0).recording, 8)
    fuser = Fuser(three.camera_names, [s.skeleton for s in three.streams()], three.calibration,
                  config)
    best = np.inf
    for _ in range(3):
        fuser.reset()
        begin = time.perf_counter()
        result = fuser.run(three)
        best = min(best, time.perf_counter() - begin)
    frames = result.timestamps.size
    print(f"  offline run, 3 cameras × 25 joints, {frames} frames: {frames / best:,.0f} "
          f"frames/s ({1e6 * best / frames:.0f} µs per frame)")
    if args.relative:
        print(f"  offline run against the reference loop: {_relative(fuser, three):.0f}× "
              "(median of 25; compare between versions, lower is faster)")


if __name__ == "__main__":
    main()
