"""Where the fused error comes from: the simulator's error terms turned off one at a time.

Run from the project root:  python benchmarks/error_budget.py [--sensor kinect2] [--seeds 2]

Simulates the shipped clip on each rig of ``fusion_accuracy.py`` with the sensor's error
model, then with one term of it set to zero (the depth bias along the viewing ray, each
camera's static per-joint bias, the skeleton scale, the slow and the fast noise, the
inferred joints' drift), fuses each with the defaults and prints the fused MPJPE (mm, mean
over seeds) and how much lower it is without the term: what removing that error, were it
estimable, could gain at most.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from skelfuse.evaluation.metrics import evaluate
from skelfuse.fusion.fuser import fuse_recording
from skelfuse.fusion.warmup import warm_up
from skelfuse.sim.sensors import get_sensor
from skelfuse.sim.simulate import simulate

RIGS = ("thesis-90", "thesis-facing", "front-3", "around-4", "random:1", "random:2")
TERMS = {"ray bias": {"view_ray_bias": 0.0}, "joint bias": {"joint_bias": 0.0},
         "scale": {"bone_scale": 0.0}, "slow noise": {"slow_noise": 0.0},
         "fast noise": {"fast_noise": 0.0}, "inferred drift": {"inferred_offset": 0.0}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sensor", default="kinect2", help="kinect1, kinect2 or azure")
    parser.add_argument("--seeds", type=int, default=2)
    args = parser.parse_args()
    warm_up()
    base = get_sensor(args.sensor).errors
    print(f"error budget, {args.sensor}, the shipped clip, {args.seeds} seeds, "
          f"{time.strftime('%Y-%m-%d')}: fused MPJPE mm, and % lower without each term")
    print(f"  {'rig':14s}{'all':>7s}" + "".join(f"{name:>16s}" for name in TERMS))
    def mpjpe(rig: str, errors) -> float:
        values = []
        for seed in range(args.seeds):
            recording = simulate("cmu_131_01", rig, args.sensor, seed, errors=errors).recording
            values.append(evaluate(fuse_recording(recording), recording.truth).mpjpe_mm)
        return float(np.mean(values))

    for rig in RIGS:
        everything = mpjpe(rig, base)
        cells = []
        for change in TERMS.values():
            without = mpjpe(rig, dataclasses.replace(base, **change))
            cells.append(f"{without:8.1f} ({100 * (1 - without / everything):3.0f}%)")
        print(f"  {rig:14s}{everything:7.1f}" + "".join(f"{c:>16s}" for c in cells), flush=True)


if __name__ == "__main__":
    main()
