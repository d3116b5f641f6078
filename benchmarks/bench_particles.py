"""Particle filter: speed and accuracy against the particle count — the thesis's figures 4.8,
4.5 and 4.6, measured here.

Run from the project root:  python benchmarks/bench_particles.py [--quick]

1. **Speed** (figure 4.8): milliseconds per frame of the whole fusion (association, labels,
   gating, the particle filter, constraints, the one-frame smoother) for one person of 25
   joints seen by three cameras (simulated, Kinect v2 model, front-3 rig), N = 100 … 100,000
   particles per joint, on one thread and two, beside the Kalman filter on the same data.
2. **Accuracy** (figure 4.5): MPJPE against the simulator's ground truth as N grows, beside
   the best single camera and the Kalman filter (both motion models), over several clips and
   rigs (every BVH clip in ../shared/data/bvh where present, else the shipped clip).
3. **The grid** (figure 4.6): the thesis's histogram-mode estimate with particle positions
   on a centimetre or a millimetre grid, as N grows, for the thesis's zero-velocity model
   and for constant velocity.

Each particle-filter figure is the mean over three seeds (a particle filter is random; the
thesis averaged three runs too).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from skelfuse.evaluation.baselines import baselines
from skelfuse.evaluation.metrics import evaluate, mpjpe_mm
from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.fuser import Fuser
from skelfuse.fusion.warmup import warm_up
from skelfuse.sim.simulate import simulate

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SPEED_COUNTS = (100, 300, 1000, 3000, 10000, 30000, 100000)
ACCURACY_COUNTS = (100, 250, 500, 1000, 2500, 5000, 10000, 20000)
GRID_COUNTS = (100, 250, 500, 1000, 2500, 5000, 10000)
SEEDS = (0, 1, 2)


def particle(count: int, seed: int = 0, threads: int = 0, motion: str = "constant-velocity",
             **particles) -> FusionConfig:
    return FusionConfig().with_changes(filter={"kind": "particle", "motion": motion},
                                       particles={"count": count, "seed": seed,
                                                  "threads": threads, **particles})


def ms_per_frame(recording, config: FusionConfig, repeats: int) -> float:
    fuser = Fuser(recording.camera_names, [s.skeleton for s in recording.streams()],
                  recording.calibration, config)
    best = np.inf
    for _ in range(repeats):
        begin = time.perf_counter()
        out = fuser.run(recording)
        best = min(best, (time.perf_counter() - begin) / out.timestamps.size)
    return best * 1000


def speed(quick: bool) -> None:
    recording = simulate("cmu_131_01", "front-3", "kinect2", 0).recording
    warm = warm_up(FusionConfig(), particle(100))  # the Kalman row is timed too
    print(f"Kalman and particle kernels {'compiled' if warm.compiled else 'loaded from the cache'}"
          f" in {warm.seconds:.1f} s")
    kalman = ms_per_frame(recording, FusionConfig(), 5)
    print("\n### Speed: ms per frame, 25 joints × N particles × 3 cameras "
          f"({recording.truth.timestamps.size} frames)\n")
    print("| particles per joint | 1 thread | 2 threads | ÷ Kalman (1 thread) | "
          "particles × joints / s (2 threads) |")
    print("|---|---|---|---|---|")
    for count in SPEED_COUNTS[:5] if quick else SPEED_COUNTS:
        repeats = 5 if count <= 10000 else 3
        one = ms_per_frame(recording, particle(count, threads=1), repeats)
        two = ms_per_frame(recording, particle(count, threads=2), repeats)
        print(f"| {count:,} | {one:.2f} | {two:.2f} | {one / kalman:.0f}× | "
              f"{25 * count / two * 1000:.2e} |", flush=True)
    print(f"| Kalman filter | {kalman:.3f} | | 1× | |")


def scenarios(quick: bool) -> list[tuple[str, str]]:
    bvh = sorted(str(p) for p in DATA.glob("bvh/**/*.bvh"))
    clips = bvh[::4] if bvh else ["cmu_131_01"]
    if quick:
        clips = clips[:1]
    rigs = ("front-3", "thesis-90") if quick else ("front-3", "thesis-90", "around-4")
    return [(clip, rig) for clip in clips for rig in rigs]


def accuracy(quick: bool) -> None:
    cases = []
    for clip, rig in scenarios(quick):
        recording = simulate(clip, rig, "kinect2", 3).recording
        if recording.truth is None or recording.truth.timestamps.size < 60:
            continue
        rows = {k: evaluate(v, recording.truth) for k, v in baselines(recording).items()}
        best = next(r.mpjpe_mm for k, r in rows.items() if k.startswith("best camera"))
        cases.append((recording, best))
    names = ", ".join(sorted({Path(c).stem for c, _ in scenarios(quick)}))
    print(f"\n### Accuracy: MPJPE (mm) against the truth, mean over {len(cases)} "
          f"recordings (clips {names}; rigs front-3, thesis-90"
          f"{'' if quick else ', around-4'}), three seeds\n")

    rescued: list[float] = []

    def mean_mpjpe(config_of) -> float:
        """MPJPE over the recordings, each the mean over the seeds; the share of rescued
        updates (particle filter) goes to ``rescued``."""
        values, shares = [], []
        for recording, _ in cases:
            errors = []
            for seed in SEEDS:
                fuser = Fuser(recording.camera_names, [s.skeleton for s in recording.streams()],
                              recording.calibration, config_of(seed))
                errors.append(mpjpe_mm(fuser.run(recording), recording.truth))
                shares.append(fuser.rescued_share())
            values.append(np.mean(errors))
        rescued.append(float(np.nanmean(shares)) if np.isfinite(shares).any() else np.nan)
        return float(np.mean(values))

    best = float(np.mean([b for _, b in cases]))
    kalman_cv = mean_mpjpe(lambda seed: FusionConfig())
    kalman_zv = mean_mpjpe(lambda seed: FusionConfig().with_changes(
        filter={"motion": "zero-velocity"}))
    print("| particles per joint | constant velocity | ÷ Kalman CV | ÷ best camera | "
          "rescued updates | zero velocity | ÷ Kalman ZV |")
    print("|---|---|---|---|---|---|---|")
    for count in ACCURACY_COUNTS[:5] if quick else ACCURACY_COUNTS:
        cv = mean_mpjpe(lambda seed, count=count: particle(count, seed))
        share = rescued[-1]
        zv = mean_mpjpe(lambda seed, count=count: particle(count, seed, motion="zero-velocity"))
        print(f"| {count:,} | {cv:.1f} | {cv / kalman_cv:.3f} | {cv / best:.2f} | "
              f"{100 * share:.2f} % | {zv:.1f} | {zv / kalman_zv:.3f} |", flush=True)
    print(f"| Kalman filter | {kalman_cv:.1f} | 1 | {kalman_cv / best:.2f} | | "
          f"{kalman_zv:.1f} | 1 |")
    print(f"| best single camera | {best:.1f} | | 1 | | | |")

    print("\n### The grid: the histogram-mode estimate with particle positions on a grid, "
          "MPJPE (mm)\n")
    print("| particles per joint | zero velocity, 0.01 m | zero velocity, 0.001 m | "
          "constant velocity, 0.01 m | constant velocity, 0.001 m | constant velocity, "
          "weighted mean, no grid |")
    print("|---|---|---|---|---|---|")
    for count in GRID_COUNTS[:3] if quick else GRID_COUNTS:
        row = [mean_mpjpe(lambda seed, count=count, grid=grid, motion=motion: particle(
            count, seed, motion=motion, estimator="mode", grid=grid))
            for motion in ("zero-velocity", "constant-velocity") for grid in (0.01, 0.001)]
        mean = mean_mpjpe(lambda seed, count=count: particle(count, seed))
        print(f"| {count:,} | " + " | ".join(f"{v:.1f}" for v in row) + f" | {mean:.1f} |",
              flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer counts and scenarios")
    parser.add_argument("--only", choices=["speed", "accuracy"])
    args = parser.parse_args()
    print(f"skelfuse particle filter benchmark — {time.strftime('%Y-%m-%d')}, "
          f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    if args.only in (None, "speed"):
        speed(args.quick)
    if args.only in (None, "accuracy"):
        accuracy(args.quick)


if __name__ == "__main__":
    main()
