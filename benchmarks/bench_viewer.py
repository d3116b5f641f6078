"""What the browser viewer costs the live hub: 4 cameras, 2 people, on loopback.

    python benchmarks/bench_viewer.py               # 30 s per run
    python benchmarks/bench_viewer.py --seconds 60

Three runs of ``skelfuse live`` (its own process) fusing a ``skelfuse node`` replay of a
simulated around-4 rig watching two people: without a viewer; with ``--viewer`` and a
headless chromium (software WebGL) showing it; and with that browser slowed twenty times
(Chrome's CPU throttling), a stand-in for a slow machine or a background tab. Each prints
the hub's CPU per fused tick (process time over wall time, divided by the tick rate: the
viewer's drawing thread counts, it runs in the hub's process), the tick rate and the
latency from a tick's time to its publication. The viewer's cost is the CPU per tick it
adds; a slow browser must not change the rate or the latency. Then, in this process, the
time one frame of the scene takes to draw (the viewer thread's work per frame).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_live import CONFIG, _simulate

FLAGS = ["--disable-background-networking", "--disable-component-update", "--no-first-run"]


def _hub(folder: Path, recording: Path, seconds: float, viewer: str | None) -> dict:
    """One live session of ``seconds``; ``viewer``: None, ``"browser"`` or ``"slow"``."""
    env = {**os.environ, "LSLAPICFG": str(CONFIG)}
    skelfuse = [sys.executable, "-m", "skelfuse"]
    out_path, err_path = folder / "hub.out", folder / "hub.err"
    flags = ["--viewer"] if viewer else []
    with open(out_path, "w") as out, open(err_path, "w") as err:
        hub = subprocess.Popen([*skelfuse, "live", "--calibration",
                                str(folder / "calibration.json"), "--duration",
                                str(seconds + 6), "--status-json", *flags],
                               stdout=out, stderr=err, text=True, env=env)
        node = subprocess.Popen([*skelfuse, "node", str(recording), "--loop"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        try:
            if viewer:
                _watch(out_path, viewer == "slow", seconds + 4)
            hub.wait(timeout=seconds + 120)
        finally:
            node.terminate()
            node.wait(10)
    if hub.returncode != 0:
        raise SystemExit(f"the hub failed:\n{err_path.read_text()}")
    lines = [json.loads(line) for line in out_path.read_text().splitlines()
             if line.startswith("{")]
    summary = next(line for line in lines if line.get("event") == "summary")
    statuses = [line["fused"]["ticks"] for line in lines if "fused" in line]
    summary["rate"] = float(np.median(np.diff(statuses[1:]))) if len(statuses) > 3 else 0.0
    return summary


def _watch(out_path: Path, slow: bool, seconds: float) -> None:
    """Open the viewer in headless chromium (slowed twenty times if ``slow``) for
    ``seconds``."""
    from playwright.sync_api import sync_playwright

    end = time.monotonic() + 120
    url = None
    while url is None and time.monotonic() < end:
        url = next((line.split()[1] for line in out_path.read_text().splitlines()
                    if line.startswith("viewer: ")), None)
        time.sleep(0.2)
    if url is None:
        raise SystemExit("the hub printed no viewer address")
    with sync_playwright() as driver:
        browser = driver.chromium.launch(executable_path=shutil.which("chromium"), args=FLAGS)
        page = browser.new_page(viewport={"width": 1280, "height": 720})
        if slow:
            page.context.new_cdp_session(page).send("Emulation.setCPUThrottlingRate",
                                                    {"rate": 20})
        page.goto(url)
        page.wait_for_timeout(1000 * seconds)
        browser.close()


def _line(name: str, summary: dict) -> float:
    latency = summary["latency_ms"]
    rate = summary["rate"]  # ticks per second while fusing (status lines a second apart)
    cpu_ms = 1e3 * summary["cpu"] / max(rate, 1e-9)
    print(f"{name:<34} {rate:5.1f} ticks/s  CPU {1e2 * summary['cpu']:5.1f} % of a core = "
          f"{cpu_ms:5.2f} ms per tick  latency p50 {latency['p50']:5.1f} ms, p99 "
          f"{latency['p99']:5.1f} ms")
    return cpu_ms


def _draw_time(recording: Path) -> float:
    """Milliseconds to draw one frame of ``recording`` (4 cameras, 2 people) in the scene,
    median of 300 frames (no browser needed: the server queues the messages)."""
    from skelfuse.fusion.config import FusionConfig
    from skelfuse.io.source import open_recording
    from skelfuse.viewer.app import start_server, stop_server
    from skelfuse.viewer.playback import Player
    from skelfuse.viewer.scene import Scene

    source = open_recording([recording])
    player = Player(source, source.calibration, FusionConfig())
    views = [player.frame(k) for k in range(300)]
    server = start_server(0)
    scene = Scene(server, player.skeleton)
    times = []
    for view in views:
        started = time.perf_counter()
        scene.draw(view)
        times.append(time.perf_counter() - started)
    stop_server(server)
    return 1e3 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    args = parser.parse_args()
    print(f"{time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, no GPU, loopback LSL, "
          "around-4 rig, 2 people, Kalman")
    with tempfile.TemporaryDirectory(prefix="skelfuse-bench-viewer-") as scratch:
        folder = Path(scratch)
        recording = _simulate(folder, "around-4", 2, max(args.seconds, 20.0))
        plain = _line("no viewer", _hub(folder, recording, args.seconds, None))
        shown = _line("viewer, browser showing it",
                      _hub(folder, recording, args.seconds, "browser"))
        _line("viewer, browser slowed 20x", _hub(folder, recording, args.seconds, "slow"))
        print(f"the viewer costs the hub {shown - plain:.2f} ms per tick (target 3)")
        print(f"one frame of the scene (4 cameras, 2 people) draws in "
              f"{_draw_time(recording):.2f} ms on the viewer's thread")


if __name__ == "__main__":
    main()
