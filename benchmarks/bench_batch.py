"""Whole datasets on Dask: the figures of issue 16.

    python benchmarks/bench_batch.py [--rigs 4] [--takes 50] [--seconds 5]

1. **Data**: ``rigs`` × ``takes`` simulated three-camera takes (Kinect v2, each a walk of
   ``seconds`` with its own turns and noise) in the NTU RGB+D naming, made once into
   ``/tmp/skelfuse-bench-batch`` and reused.
2. **Runs** of ``skelfuse batch`` on them, each into a new output folder: serial (no
   Dask), then a local Dask cluster of 1 worker and of 2 workers. Wall time of the whole
   batch (the cluster's start, every rig's calibration and every take), takes per second,
   and the median time of one take (its reading, fusing and writing, as its summary row
   says). The kernels are compiled before the first run, so no run holds that.
3. **Scaling**: 2 workers against 1 (the target is 1.7 × or more), and a projection for
   NTU RGB+D 120 (114,480 files: 38,160 takes of three views, 32 setups) on 1, 8 and 64
   workers from the measured times (per take, all included, and per rig's calibration),
   assuming each worker has a core of this machine's speed and the efficiency measured at
   2 workers holds. The takes here are 5 s; NTU's are mostly shorter (the seven shared
   ones: 54 to 158 frames, 1.8 to 5.3 s), so this errs long.
4. **Accuracy** against the truth: ``skelfuse simulate --dataset`` folders in both namings
   (2 rigs × 10 takes of 6 s, with their truth), fused by the batch (serially, each rig
   calibrated from 30 s of its takes, so half the takes are re-timed): MPJPE
   after one rigid alignment per take, and the error of each take's clock offsets, for the
   takes the rig calibrated from and for those re-timed against its poses. Then the shared
   Northwestern-UCLA triplets (51 real takes of one rig), when present: each camera's
   residual against the fused people, and the verdicts.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from skelfuse.batch import batch_settings, discover, run_batch
from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.warmup import warm_up
from skelfuse.sim.takes import simulate_takes

DATA = Path(tempfile.gettempdir()) / "skelfuse-bench-batch"
NTU120_TAKES, NTU120_SETUPS = 114_480 // 3, 32


def make_data(rigs: int, takes: int, seconds: float) -> Path:
    folder = DATA / f"ntu-{rigs}x{takes}-{seconds:g}s"
    if (folder / "done").exists():
        print(f"1. data: {rigs} rigs x {takes} takes of {seconds:g} s, reused from {folder}")
        return folder
    shutil.rmtree(folder, ignore_errors=True)
    started = time.perf_counter()
    files = simulate_takes(folder, "ntu", rigs=rigs, takes=takes, seconds=seconds)
    (folder / "done").write_text("")
    print(f"1. data: {rigs} rigs x {takes} takes of {seconds:g} s, {len(files)} .skeleton "
          f"files simulated in {time.perf_counter() - started:.0f} s into {folder}")
    return folder


def run(folder: Path, engine: str, workers: int | None) -> dict:
    plan = discover(folder, "ntu")
    settings = batch_settings(FusionConfig())
    out = Path(tempfile.mkdtemp(prefix="skelfuse-bench-batch-out-"))
    try:
        started = time.perf_counter()
        result = run_batch(plan, str(out), settings, engine=engine, workers=workers,
                           dashboard=None)
        wall = time.perf_counter() - started
        with open(out / "summary.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        calibrations = [r["seconds"] for r in result.rigs.values()]
    finally:
        shutil.rmtree(out, ignore_errors=True)
    assert result.failed == 0 and len(rows) == len(plan.takes), "every take must fuse"
    take = statistics.median(float(r["seconds"]) for r in rows)
    label = "serial" if engine == "serial" else f"dask, {workers} worker{'s' * (workers > 1)}"
    print(f"   {label:17s} {wall:7.1f} s   {len(rows) / wall:6.2f} takes/s   one take "
          f"{1000 * take:5.0f} ms (median)   one rig's calibration "
          f"{statistics.median(calibrations):5.1f} s (median of {len(calibrations)})")
    return {"wall": wall, "take": take, "calibration": statistics.median(calibrations),
            "takes": len(rows), "rigs": len(calibrations)}


def project(one: dict, two: dict) -> None:
    speedup = one["wall"] / two["wall"]
    efficiency = speedup / 2
    print(f"3. scaling: 2 workers finish {speedup:.2f} x faster than 1 (target 1.7 x); "
          f"efficiency {100 * efficiency:.0f} %")
    # per take, all included: the 1-worker wall time less its rigs' calibrations
    per_take = (one["wall"] - one["rigs"] * one["calibration"]) / one["takes"]
    # a setup calibrates from 120 s of its takes (the default --sample), as these rigs did
    calibrate = one["calibration"]
    print(f"   NTU RGB+D 120 projection ({NTU120_TAKES:,} takes, {NTU120_SETUPS} setups; "
          f"{1000 * per_take:.0f} ms a take all included, {calibrate:.0f} s a setup's "
          f"calibration from 120 s of its takes):")
    for workers in (1, 8, 64):
        speed = 1.0 if workers == 1 else workers * efficiency
        rounds = -(-NTU120_SETUPS // workers)  # calibrations run side by side, a rig each
        seconds = rounds * calibrate / (1.0 if workers == 1 else efficiency) + \
            NTU120_TAKES * per_take / speed
        print(f"   {workers:3d} worker{'s' * (workers > 1)}: {seconds / 3600:6.2f} h")


def accuracy() -> None:
    from skelfuse.commands.main import main as cli
    from skelfuse.evaluation.metrics import rigid_mpjpe_mm
    from skelfuse.evaluation.report import read_estimate
    from skelfuse.io.calibration import read_calibration

    print("4. accuracy against the truth (2 rigs x 10 takes of 6 s each, fused serially, "
          "each rig calibrated from 30 s of its takes: 6 of them)")
    for scheme in ("ntu", "nwucla"):
        root = Path(tempfile.mkdtemp(prefix="skelfuse-bench-accuracy-"))
        try:
            with contextlib.redirect_stdout(io.StringIO()), \
                    contextlib.redirect_stderr(io.StringIO()):
                cli(["simulate", "--dataset", scheme, "--motion", "cmu_131_01", "--rigs", "2",
                     "--takes", "10", "-o", str(root / "sim")])
                # a rig calibrated from 30 s (6 takes): the other 4 are re-timed
                cli(["batch", str(root / "sim" / "takes"), "-o", str(root / "out"),
                     "--engine", "serial", "--sample", "30"])
            with open(root / "out" / "summary.csv", newline="") as f:
                rows = list(csv.DictReader(f))
            errors, clocks = [], {"rig": [], "rig, re-timed": []}
            for row in rows:
                truth = root / "sim" / "truth"
                fused = read_estimate(root / "out" / row["output"])
                found = read_calibration(root / "out" / row["rig"] /
                                         f"{row['take']}.calibration.json").cameras
                true = read_calibration(truth / f"{row['take']}.calibration.json").cameras
                ref = next(iter(true))
                fused.timestamps += true[ref].time_offset  # the fused clock is ref's
                errors.append(rigid_mpjpe_mm(fused, read_estimate(truth / f"{row['take']}.csv")))
                clocks[row["calibration"]] += [
                    1000 * abs(found[c].time_offset - true[c].time_offset
                               + true[ref].time_offset) for c in found if c != ref]
            clock = "; ".join(f"{where} {len(v) // 2} takes, max {max(v):.1f} ms"
                              for where, v in clocks.items() if v)
            print(f"   {scheme:7s} MPJPE median {statistics.median(errors):5.1f} mm, max "
                  f"{max(errors):5.1f} mm over {len(rows)} takes; clock offsets: {clock}")
        finally:
            shutil.rmtree(root, ignore_errors=True)
    real = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "nw_ucla"
    if not real.exists():
        print(f"   (no shared Northwestern-UCLA files at {real})")
        return
    out = Path(tempfile.mkdtemp(prefix="skelfuse-bench-nwucla-"))
    try:
        started = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()), \
                contextlib.redirect_stderr(io.StringIO()):
            cli(["batch", str(real), "-o", str(out), "--engine", "serial"])
        seconds = time.perf_counter() - started
        with open(out / "summary.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        cal = read_calibration(out / "s01" / "calibration.json")
        residuals = [float(v.split("=")[1]) for r in rows for v in r["residual_mm"].split()
                     if not v.endswith("=-")]
        verdicts = {v: sum(r["verdict"] == v for r in rows) for v in ("good", "fair", "poor")}
        print(f"   real N-UCLA: {len(rows)} takes in {seconds:.0f} s, all "
              f"{'ok' if all(r['status'] == 'ok' for r in rows) else 'NOT ok'}; rig "
              f"calibrated from {len(cal.extra['batch']['takes'])} takes, verdict "
              f"{cal.extra['quality']['verdict']}; camera residuals median "
              f"{statistics.median(residuals):.0f} mm; take verdicts {verdicts}")
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rigs", type=int, default=4)
    parser.add_argument("--takes", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--accuracy", action="store_true", help="part 4 alone")
    args = parser.parse_args()
    if args.accuracy:
        accuracy()
        return
    print(f"skelfuse batch benchmark, {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores")
    folder = make_data(args.rigs, args.takes, args.seconds)
    warm_up(FusionConfig())
    print("2. runs (wall time of the whole batch)")
    run(folder, "serial", None)
    one = run(folder, "dask", 1)
    two = run(folder, "dask", 2)
    project(one, two)
    accuracy()


if __name__ == "__main__":
    main()
