"""Helpers for the live tests: skelfuse commands run as real processes on loopback, their
output lines collected as they come, stamped with the LSL clock (CLOCK_MONOTONIC, the clock
the hub's event times use too)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from skelfuse.io.calibration import write_calibration
from skelfuse.io.native import write_native
from skelfuse.model.recording import Recording


def clock() -> float:
    import pylsl  # the loopback configuration is set by conftest before this import

    return pylsl.local_clock()


class Command:
    """``python -m skelfuse ARGS`` in the background; ``lines`` and ``errors`` hold
    ``(clock, text)`` of its stdout and stderr lines as they arrive."""

    def __init__(self, *args: str) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.started = clock()
        self.process = subprocess.Popen([sys.executable, "-m", "skelfuse", *map(str, args)],
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True, env=env)
        self.lines: list[tuple[float, str]] = []
        self.errors: list[tuple[float, str]] = []
        self._readers = [threading.Thread(target=self._collect, args=(stream, into),
                                          daemon=True)
                         for stream, into in ((self.process.stdout, self.lines),
                                              (self.process.stderr, self.errors))]
        for reader in self._readers:
            reader.start()

    @staticmethod
    def _collect(stream, into) -> None:
        for line in stream:
            into.append((clock(), line.rstrip("\n")))

    def json(self) -> list[dict]:
        """Every JSON line on stdout (events and status), in order."""
        return [json.loads(text) for _, text in list(self.lines) if text.startswith("{")]

    def events(self, kind: str, **match) -> list[dict]:
        return [e for e in self.json() if e.get("event") == kind
                and all(e.get(k) == v for k, v in match.items())]

    def statuses(self) -> list[dict]:
        return [e for e in self.json() if "fused" in e]

    def stderr(self) -> str:
        return "\n".join(text for _, text in list(self.errors))

    def wait_for(self, condition, timeout: float, what: str):
        """Poll ``condition()`` until it is truthy (returned) or ``timeout`` seconds pass
        (an AssertionError naming ``what``, with the command's stderr)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            value = condition()
            if value:
                return value
            if self.process.poll() is not None:
                break
            time.sleep(0.02)
        raise AssertionError(f"{what}: not within {timeout} s\n{self.stderr()[-3000:]}")

    def signal(self, number: int) -> float:
        """Send a signal; the clock when it was sent."""
        sent = clock()
        self.process.send_signal(number)
        return sent

    def finish(self, timeout: float = 60.0) -> int:
        """Wait for the exit (SIGKILL after ``timeout``); the exit status."""
        try:
            self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        for reader in self._readers:
            reader.join(5)
        return self.process.returncode

    def stop(self, timeout: float = 10.0) -> int:
        """SIGTERM if it still runs (a hub then fuses what it holds, closes its outputs and
        exits 0), then :meth:`finish`; the exit status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
        return self.finish(timeout)


def write_rig(recording: Recording, folder: Path) -> Path:
    """``recording`` as ``rig.skf`` (nodes each publish some of its cameras with
    ``--camera``; looped replays of one file stay in step across processes) and its
    calibration as ``calibration.json``; the recording's path."""
    path = folder / "rig.skf"
    write_native(recording, path)
    write_calibration(recording.calibration, folder / "calibration.json")
    return path


def tick_gaps(csv_path: Path) -> np.ndarray:
    """Seconds between consecutive output times of a fused CSV."""
    times = np.unique(np.loadtxt(csv_path, delimiter=",", skiprows=1, usecols=1, ndmin=1))
    return np.diff(times)


def people_in(csv_path: Path) -> str:
    """Who a fused CSV holds, for a failure message: each person id's first and last output
    time (seconds from the first frame) and mean pelvis ``(x, z)`` in metres."""
    rows = np.genfromtxt(csv_path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    if rows.size == 0:
        return "no fused frames"
    start = float(rows["time"].min())
    lines = []
    for body in np.unique(rows["body"]):
        mine = rows[(rows["body"] == body) & (rows["joint"] == rows["joint"][0])]
        lines.append(f"person {body}: {mine['time'].min() - start:.2f}–"
                     f"{mine['time'].max() - start:.2f} s, {mine.size} frames, at "
                     f"({np.nanmean(mine['x']):.2f}, {np.nanmean(mine['z']):.2f}) m")
    return "; ".join(lines)

