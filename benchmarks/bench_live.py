"""The live hub on loopback: accuracy against offline fusion, latency, CPU, load and soak.

    python benchmarks/bench_live.py                 # 4 Kinect v2 cameras, 60 s: accuracy,
                                                    # latency, CPU (Kalman)
    python benchmarks/bench_live.py --load          # 8 cameras with 4 people; the particle
                                                    # filter at 10,000 particles, one person
    python benchmarks/bench_live.py --soak 600      # 10 minutes: memory over time

Each run simulates a rig watching the shipped clip, chained into a long performance, writes
it as a recording, replays it with ``skelfuse node`` (real time, its own process) and fuses
it with ``skelfuse live`` (another process) using the rig's true calibration, with the
loopback-only LSL configuration. Accuracy: the live CSV against the simulation's truth
beside ``skelfuse fuse`` on the same recording (the node's printed origin maps hub times to
the recording's). Latency: from each fused sample's time (the capture instant it stands
for) to its publication, as the hub measures it. CPU: the hub's process time over its
wall time while fusing.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "src" / "skelfuse" / "data" / "lsl-loopback.cfg"


def _simulate(folder: Path, rig: str, people: int, seconds: float) -> Path:
    from skelfuse.io.calibration import write_calibration
    from skelfuse.io.native import write_native
    from skelfuse.sim.chain import chain_motion
    from skelfuse.sim.simulate import simulate

    motion = chain_motion(["cmu_131_01"], seconds, seed=1)
    result = simulate(motion, rig, "kinect2", seed=0, people=people)
    path = folder / "rig.skf"
    write_native(result.recording, path)
    write_calibration(result.recording.calibration, folder / "calibration.json")
    return path


def _run(folder: Path, recording: Path, seconds: float, *flags: str) -> dict:
    """Replay ``recording`` with a node while a hub fuses it; the hub's JSON lines and the
    node's origin."""
    env = {**os.environ, "LSLAPICFG": str(CONFIG)}
    skelfuse = [sys.executable, "-m", "skelfuse"]
    out_path, err_path = folder / "hub.out", folder / "hub.err"
    with open(out_path, "w") as out, open(err_path, "w") as err:  # files: never a full pipe
        hub = subprocess.Popen([*skelfuse, "live", "--calibration",
                                str(folder / "calibration.json"), "--duration",
                                str(seconds + 4), "--status-json", "--csv",
                                str(folder / "live.csv"), *flags],
                               stdout=out, stderr=err, text=True, env=env)
    time.sleep(3.0)  # the hub loads its kernels and starts looking
    node = subprocess.run([*skelfuse, "node", str(recording)], capture_output=True, text=True,
                          env=env, check=True)
    hub.wait(timeout=seconds + 120)
    out, err = out_path.read_text(), err_path.read_text()
    if hub.returncode != 0:
        raise SystemExit(f"the hub failed:\n{err}")
    origin = float(next(line for line in node.stderr.splitlines()
                        if "origin" in line).split("origin ")[1].split()[0])
    lines = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return {"origin": origin, "lines": lines, "stderr": err}


def _accuracy(folder: Path, recording: Path, origin: float, config: list[str]
              ) -> tuple[float, float]:
    """MPJPE (mm) of the live CSV and of ``skelfuse fuse`` on the same recording, against
    the simulation's truth."""
    from dataclasses import replace

    from skelfuse.commands.main import main
    from skelfuse.evaluation.metrics import mpjpe_mm
    from skelfuse.evaluation.report import read_estimate
    from skelfuse.io.native import read_native

    source = read_native(recording)
    start = min(float(s.timestamps[0]) + source.calibration.cameras[s.name].time_offset
                for s in source.streams())
    live = read_estimate(str(folder / "live.csv"))
    live = replace(live, timestamps=live.timestamps - origin + start)
    assert main(["fuse", str(recording), "-o", str(folder / "offline.csv"), *config]) == 0
    offline = read_estimate(str(folder / "offline.csv"))
    return mpjpe_mm(live, source.truth), mpjpe_mm(offline, source.truth)


def _report(name: str, run: dict, deadline_ms: float) -> None:
    summary = next(line for line in run["lines"] if line.get("event") == "summary")
    statuses = [line for line in run["lines"] if "fused" in line]
    latency = summary["latency_ms"]
    rate = np.median([s["fused"]["ticks"] - p["fused"]["ticks"]
                      for p, s in itertools.pairwise(statuses[1:])])
    lost = sum(c["lost"] for c in summary["cameras"].values())
    print(f"{name}: {summary['ticks']:,} ticks ({rate:.0f}/s), latency p50 "
          f"{latency['p50']:.1f} ms, p99 {latency['p99']:.1f} ms (targets "
          f"{deadline_ms + 5:.0f} and {deadline_ms + 15:.0f}), hub CPU "
          f"{100 * summary['cpu']:.1f} % of one core, cameras lost {lost}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--load", action="store_true")
    parser.add_argument("--soak", type=float, metavar="SECONDS")
    parser.add_argument("--deadline", type=float, default=40.0, metavar="MS")
    parser.add_argument("--config", metavar="FILE.toml",
                        help="fusion parameters for the hub and for skelfuse fuse alike")
    args = parser.parse_args()
    print(f"{time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, loopback LSL")
    with tempfile.TemporaryDirectory(prefix="skelfuse-bench-live-") as scratch:
        folder = Path(scratch)
        if args.soak:
            recording = _simulate(folder, "around-4", 1, args.soak)
            run = _run(folder, recording, args.soak, "--deadline", str(args.deadline))
            _report(f"soak {args.soak:.0f} s", run, args.deadline)
            rss = [s["fused"]["rss_mb"] for s in run["lines"] if "fused" in s]
            minute = max(1, len(rss) // 10)
            print("hub memory (MB) every tenth of the run: "
                  + ", ".join(f"{v:.0f}" for v in rss[::minute]))
            return
        if args.load:
            recording = _simulate(folder, "ring:8", 4, args.seconds)
            run = _run(folder, recording, args.seconds, "--deadline", str(args.deadline))
            _report("8 cameras, 4 people, Kalman", run, args.deadline)
            recording = _simulate(folder, "around-4", 1, args.seconds)
            run = _run(folder, recording, args.seconds, "--deadline", str(args.deadline),
                       "--filter", "particle", "--particles", "10000")
            _report("4 cameras, 1 person, particle filter 10,000 per joint", run,
                    args.deadline)
            return
        config = ["--config", args.config] if args.config else []
        recording = _simulate(folder, "around-4", 1, args.seconds)
        run = _run(folder, recording, args.seconds, "--deadline", str(args.deadline), *config)
        _report("4 Kinect v2 cameras, 1 person, Kalman", run, args.deadline)
        live, offline = _accuracy(folder, recording, run["origin"], config)
        print(f"accuracy: live MPJPE {live:.1f} mm, skelfuse fuse on the same recording "
              f"{offline:.1f} mm: {live / offline:.3f} x (target <= 1.05 x)")
        if not config:  # live reports at once; fuse smooths one frame unless told not to
            _, same = _accuracy(folder, recording, run["origin"], ["--fixed-lag", "0"])
            print(f"          skelfuse fuse --fixed-lag 0 (live's default) {same:.1f} mm: "
                  f"{live / same:.3f} x")


if __name__ == "__main__":
    main()
