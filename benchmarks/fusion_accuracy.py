"""Fusion accuracy across rigs, clips and seeds, against every baseline — the README table.

Run from the project root:  python benchmarks/fusion_accuracy.py [--seeds 2]
                            [--split tune|held-out|all] [--rigs R,R,...] [--sensor kinect2]

Every BVH clip in ../shared/data/bvh (the shipped sample is a copy of cmu/131_01, so it is not
counted twice), on the rigs below, Kinect v2 sensors. Clips alternate between two sets: the
default settings were chosen on the first (``--split tune``), and the figures reported are on
the second (``--split held-out``, the default). Per rig the table gives medians over clips and
seeds of: fused MPJPE over the best single camera's, and over each baseline's; jitter over the
truth's; lag; coverage of the joint-frames some camera sees; left/right label errors after the
first second. The table is offline fusion with the defaults (``skelfuse fuse``: bone lengths
learned from the whole recording); below it, the online figures (lengths learned as they
come, as ``Fuser.step`` and the live hub learn them). "÷best,same" compares fusion with the
best camera on the joint-frames that camera sees (fusion also covers frames where only weaker
cameras see the person, which the plain ratio holds against it).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from skelfuse.evaluation.baselines import baselines
from skelfuse.evaluation.metrics import evaluate
from skelfuse.fusion.config import RULES, FusionConfig
from skelfuse.fusion.fuser import fuse_recording
from skelfuse.fusion.smoothers import smooth_pose_sequence
from skelfuse.fusion.warmup import warm_up
from skelfuse.model.recording import PoseSequence
from skelfuse.sim.simulate import simulate

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
RIGS = ("thesis-90", "thesis-facing", "front-3", "around-4", "random:1", "random:2")


def clips(split: str) -> list[str]:
    every = sorted(str(p) for p in DATA.glob("bvh/**/*.bvh"))
    if split == "all":
        return every
    return every[0::2] if split == "tune" else every[1::2]


def after(sequence: PoseSequence, seconds: float) -> PoseSequence:
    keep = sequence.timestamps >= sequence.timestamps[0] + seconds
    return PoseSequence(sequence.timestamps[keep], sequence.positions[keep],
                        sequence.person_ids, sequence.skeleton)


def on_frames_of(fused: PoseSequence, other: PoseSequence) -> PoseSequence:
    """``fused`` on ``other``'s ticks, and only on the joint-frames ``other`` estimates."""
    from skelfuse.sync.match import match_frames, take_frames

    index = match_frames(fused.timestamps, other.timestamps)
    positions = take_frames(fused.positions, index)
    positions[~np.isfinite(other.positions)] = np.nan
    return PoseSequence(other.timestamps, positions, fused.person_ids, fused.skeleton)


def seen_by(recording, cameras: int) -> np.ndarray:
    """``(T,)`` truth frames where at least ``cameras`` cameras track 12 or more joints."""
    from skelfuse.sync.match import match_frames

    truth = recording.truth
    count = np.zeros(truth.timestamps.shape[0], np.int64)
    for stream in recording.streams():
        times = stream.timestamps + recording.calibration.camera(stream.name).time_offset
        index = match_frames(times, truth.timestamps)
        tracked = (stream.states[np.clip(index, 0, None), 0] == 2).sum(axis=1) >= 12
        count += (index >= 0) & tracked
    return count >= cameras


def ratio_on(frames: np.ndarray, fused: PoseSequence, other: PoseSequence,
             truth: PoseSequence) -> float:
    """Fused MPJPE over ``other``'s on the truth ``frames`` both estimate (NaN if none)."""
    from skelfuse.evaluation.metrics import align_to_truth

    a = np.linalg.norm(align_to_truth(fused, truth).positions - truth.positions, axis=-1)
    b = np.linalg.norm(align_to_truth(other, truth).positions - truth.positions, axis=-1)
    ok = frames[:, None, None] & np.isfinite(a) & np.isfinite(b)
    return float(a[ok].mean() / b[ok].mean()) if ok.any() else float("nan")


def one(clip: str, rig: str, seed: int, rules: bool, sensor: str = "kinect2",
        lags: tuple[int, ...] = (1, 3)) -> dict:
    recording = simulate(clip, rig, sensor, seed).recording
    truth = recording.truth
    fused = fuse_recording(recording)
    result = evaluate(fused, truth)
    candidates = baselines(recording)
    base = {k: evaluate(v, truth) for k, v in candidates.items()}
    weighted = candidates["confidence-weighted average"]
    base["Holt"] = evaluate(smooth_pose_sequence(weighted, "holt"), truth)
    base["One Euro"] = evaluate(smooth_pose_sequence(weighted, "one-euro"), truth)
    thesis = FusionConfig().with_changes(rule={"rule": "best-camera"})
    base["thesis Kalman best-camera"] = evaluate(fuse_recording(recording, config=thesis), truth)
    best_name = next(k for k in base if k.startswith("best camera"))
    best = base[best_name]
    same = evaluate(on_frames_of(fused, candidates[best_name]), truth)
    smoothed = evaluate(fuse_recording(recording, config=FusionConfig().with_changes(
        filter={"smooth": True})), truth)
    row = {}
    for lag in lags:  # online: bone lengths as they come, each tick reported lag frames late
        online = evaluate(fuse_recording(recording, config=FusionConfig().with_changes(
            constraints={"lengths": "running"}, filter={"fixed_lag": lag})), truth)
        row[f"online_mm {lag}"] = online.mpjpe_mm
        row[f"online_jitter {lag}"] = online.jitter_m_s2 / online.jitter_truth_m_s2
        row[f"online_lag {lag}"] = online.lag_ms
    row |= {
        "smooth_best": smoothed.mpjpe_mm / best.mpjpe_mm,
        "smooth_jitter": smoothed.jitter_m_s2 / smoothed.jitter_truth_m_s2,
        "best": result.mpjpe_mm / best.mpjpe_mm,
        "best_same": same.mpjpe_mm / best.mpjpe_mm,
        "best_3": ratio_on(seen_by(recording, 3), fused, candidates[best_name], truth),
        "fused_mm": result.mpjpe_mm,
        "best_mm": best.mpjpe_mm,
        "jitter": result.jitter_m_s2 / result.jitter_truth_m_s2,
        "lag": result.lag_ms,
        "coverage": result.coverage / max(base["naive average"].coverage, 1e-9),
        "lr": evaluate(after(fused, 1.0), truth).left_right_error_rate,
    }
    for name in ("naive average", "confidence-weighted average", "winner-takes-all", "Holt",
                 "One Euro", "thesis Kalman best-camera"):
        row[name] = result.mpjpe_mm / base[name].mpjpe_mm
    if rules:
        for rule in RULES:
            config = FusionConfig().with_changes(rule={"rule": rule})
            row[f"rule {rule}"] = evaluate(fuse_recording(recording, config=config),
                                           truth).mpjpe_mm
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--split", choices=("tune", "held-out", "all"), default="held-out")
    parser.add_argument("--rigs", default=",".join(RIGS), help="comma-separated rig names")
    parser.add_argument("--sensor", default="kinect2", help="kinect1, kinect2 or azure")
    parser.add_argument("--lags", default="1,3",
                        help="the fixed lags (frames) of the online figures, comma-separated")
    args = parser.parse_args()
    warm = warm_up()  # compiling stays out of the time this reports
    print(f"(kernels {'compiled' if warm.compiled else 'loaded'} in {warm.seconds:.0f} s)")
    started = time.perf_counter()
    lags = tuple(int(lag) for lag in args.lags.split(","))
    rows = {rig: [one(c, rig, s, True, args.sensor, lags) for c in clips(args.split)
                  for s in range(args.seeds)]
            for rig in args.rigs.split(",")}
    names = [c.split("/")[-1] for c in clips(args.split)]
    print(f"fusion accuracy, {args.split} clips ({', '.join(names)}), {args.seeds} seeds, "
          f"{args.sensor}, {time.strftime('%Y-%m-%d')}")
    print("medians over clips and seeds; MPJPE ratios are fused / baseline (below 1: fusion "
          "wins)")
    columns = [("best", "÷best cam"), ("best_same", "÷best,same"), ("best_3", "÷best,3+"),
               ("naive average", "÷naive"),
               ("confidence-weighted average", "÷weighted"), ("winner-takes-all", "÷WTA"),
               ("Holt", "÷Holt"), ("One Euro", "÷1€"), ("thesis Kalman best-camera", "÷thesis"),
               ("fused_mm", "fused mm"), ("best_mm", "best mm"), ("jitter", "jit÷truth"),
               ("lag", "lag ms"), ("coverage", "coverage"), ("lr", "L/R>1s")]
    print(f"  {'rig':14s}" + "".join(f"{label:>10s}" for _, label in columns))
    for rig, items in rows.items():
        values = [np.nanmedian([r[key] for r in items]) if any(np.isfinite(r[key])
                  for r in items) else np.nan for key, _ in columns]
        print(f"  {rig:14s}" + "".join(f"{v:10.2f}" for v in values))
    print("jitter ÷ truth's per clip and seed: range, and the clips above 1.5 ×")
    for rig, items in rows.items():
        ratios = np.array([r["jitter"] for r in items])
        over = sorted({c.split("/")[-1] for c, r in zip(
            [c for c in clips(args.split) for _ in range(args.seeds)], items, strict=True)
            if r["jitter"] > 1.5})
        print(f"  {rig:14s}{ratios.min():6.2f} – {ratios.max():5.2f}   "
              f"{', '.join(over) if over else '-'}")
    for lag in lags:
        print(f"online, fixed lag {lag} (bone lengths learned as they come, as live): fused mm, "
              "jitter / truth's (median, max), lag ms")
        for rig, items in rows.items():
            print(f"  {rig:14s}{np.median([r[f'online_mm {lag}'] for r in items]):10.2f}"
                  f"{np.median([r[f'online_jitter {lag}'] for r in items]):10.2f}"
                  f"{np.max([r[f'online_jitter {lag}'] for r in items]):10.2f}"
                  f"{np.median([r[f'online_lag {lag}'] for r in items]):10.2f}")
    print("offline, --smooth (RTS): fused / best camera, jitter / truth's")
    for rig, items in rows.items():
        print(f"  {rig:14s}{np.median([r['smooth_best'] for r in items]):10.2f}"
              f"{np.median([r['smooth_jitter'] for r in items]):10.2f}")
    print("update rules, MPJPE mm (median over every rig, clip and seed):")
    everything = [r for items in rows.values() for r in items]
    for rule in RULES:
        print(f"  {rule:22s} {np.median([r[f'rule {rule}'] for r in everything]):7.1f}")
    print(f"({time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
