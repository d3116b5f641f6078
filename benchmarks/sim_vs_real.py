"""The simulator's error model against the real recordings it is fitted to.

Run from the project root:  python benchmarks/sim_vs_real.py

Real: the two synchronised Azure Kinects of ../shared/data (sets 01 and 02) — how they
disagree after a robust rigid alignment — and the NTU RGB+D Kinect v2 files (jitter, share
of inferred joints). Simulated: the same statistics on simulated rigs of the same sensors,
over every BVH clip in ../shared/data/bvh and the shipped sample, three seeds each.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from skelfuse.io import read_file, read_recording
from skelfuse.model.recording import CameraStream
from skelfuse.sim.simulate import simulate
from skelfuse.sim.validation import pair_disagreement, stream_jitter

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
TORSO_V2 = [0, 1, 20]  # SpineBase, SpineMid, SpineShoulder


def clips(in_place: bool = False) -> list[str]:
    """Every shared BVH clip and the shipped sample; ``in_place``: those that stay facing
    forward (bow, punch, raise and wave), like the exercise of the real Azure recordings."""
    found = sorted(str(p) for p in DATA.glob("bvh/**/*.bvh"))
    if in_place:
        return [c for c in found if any(k in c for k in ("bow", "punch", "raise", "wave"))]
    return found + ["cmu_131_01"]


def real_azure() -> list[dict]:
    rows = []
    for session in ("01", "02"):
        recording = read_recording([
            f"master={DATA / 'azure_kinect_dual' / f'{session}_master' / 'positions_3d.csv'}",
            f"sub={DATA / 'azure_kinect_dual' / f'{session}_sub' / 'positions_3d.csv'}",
        ])
        stats = pair_disagreement(recording.cameras["master"], recording.cameras["sub"])
        stats["inferred"] = np.mean([s.state_shares()["inferred"] for s in recording.streams()])
        rows.append(stats)
    return rows


def simulated_azure(seeds: int) -> list[dict]:
    rows = []
    for clip in clips(in_place=True):
        for seed in range(seeds):
            recording = simulate(clip, "azure-pair", "azure", seed).recording
            a, b = recording.streams()
            cal = recording.calibration
            stats = pair_disagreement(a, b, offset_a=cal.camera(a.name).time_offset,
                                      offset_b=cal.camera(b.name).time_offset)
            stats["inferred"] = np.mean([s.state_shares()["inferred"] for s in (a, b)])
            rows.append(stats)
    return rows


def summarise(rows: list[dict]) -> dict:
    keys = ("median_mm", "static_mm", "varying_mm", "lag1", "lag10", "over_100mm", "inferred")
    out = {k: float(np.median([r[k] for r in rows])) for k in keys}
    for group in ("torso", "arm", "hand", "leg", "foot"):
        out[group] = float(np.median([r["by_group_mm"].get(group, np.nan) for r in rows]))
    return out


def ntu_like(seeds: int) -> tuple[dict, dict]:
    real = [read_file(p).streams()[0] for p in sorted(DATA.glob("ntu/*.skeleton"))]
    sim, truth = [], []
    for clip in clips():
        for seed in range(seeds):
            recording = simulate(clip, "front-1", "kinect2", seed).recording
            sim.extend(recording.streams())
            t = recording.truth
            truth.append(CameraStream("truth", t.skeleton, t.timestamps, t.positions,
                                      np.full(t.positions.shape[:-1], 2, np.uint8),
                                      np.zeros(t.positions.shape[:2], np.int64)))

    def facts(streams):
        return {
            "torso jitter mm": float(np.median([stream_jitter(s, TORSO_V2) for s in streams])),
            "all-joint jitter mm": float(np.median([stream_jitter(s) for s in streams])),
            "inferred share": float(np.median([s.state_shares()["inferred"] for s in streams])),
        }

    return facts(real), facts(sim), facts(truth)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    start = time.perf_counter()
    real, sim = summarise(real_azure()), summarise(simulated_azure(args.seeds))
    print(f"Azure Kinect pair — real (../shared/data, sets 01+02) vs simulated "
          f"(azure-pair rig, {len(clips(True))} in-place clips × {args.seeds} seeds), "
          f"{time.strftime('%Y-%m-%d')}")
    labels = {
        "median_mm": "median disagreement, both tracked (mm)",
        "static_mm": "  static part per joint (mm)",
        "varying_mm": "  time-varying part (mm)",
        "lag1": "  correlation at 1 frame",
        "lag10": "  correlation at 10 frames",
        "over_100mm": "share over 100 mm",
        "inferred": "share of inferred joints",
        "torso": "torso joints (mm)", "arm": "arm joints (mm)", "hand": "hand joints (mm)",
        "leg": "leg joints (mm)", "foot": "foot joints (mm)",
    }
    print(f"  {'':42s} {'real':>8s} {'sim':>8s}")
    for key, label in labels.items():
        print(f"  {label:42s} {real[key]:8.3f} {sim[key]:8.3f}")
    ntu_real, ntu_sim, ntu_truth = ntu_like(args.seeds)
    print("Kinect v2 — NTU RGB+D files (real) vs simulated front-1 rig, and the motion "
          "capture's own (truth)")
    print(f"  {'':42s} {'real':>8s} {'sim':>8s} {'truth':>8s}")
    for key in ("torso jitter mm", "all-joint jitter mm", "inferred share"):
        print(f"  {key:42s} {ntu_real[key]:8.3f} {ntu_sim[key]:8.3f} {ntu_truth[key]:8.3f}")
    print(f"({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main()
