"""Reader and writer speed: NTU throughput on the shared files, and native load of an hour.

Run from the project root:  python benchmarks/bench_readers.py

Prints one table. Figures are best-of-N wall-clock times on this machine; the shared data is
expected at ../shared/data (the NTU, Azure and CSV rows are skipped without it).
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from skelfuse.io import read_file, write
from skelfuse.io.azure_csv import read as read_azure_csv
from skelfuse.io.csv import read_csv
from skelfuse.io.native import read_native, write_native
from skelfuse.io.ntu import read_ntu
from skelfuse.model.recording import CameraStream, Recording

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def best_of(repeats: int, function, *args) -> float:
    """Smallest wall-clock seconds of ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function(*args)
        times.append(time.perf_counter() - start)
    return min(times)


def throughput(files: list[Path], reader, repeats: int) -> tuple[float, float]:
    """(MB/s over all files read one after another, megabytes)."""
    size = sum(f.stat().st_size for f in files) / 1e6

    def read_all():
        for f in files:
            reader(str(f))

    return size / best_of(repeats, read_all), size


def an_hour(cameras: int = 4, rate: float = 30.0) -> Recording:
    """Synthetic recording: ``cameras`` Kinect v2 cameras, one body, an hour at ``rate``."""
    rng = np.random.default_rng(0)
    frames = int(3600 * rate)
    streams = []
    for c in range(cameras):
        positions = rng.normal(size=(frames, 1, 25, 3)) * 0.3 + (0, 0, 2.5)
        states = rng.integers(1, 3, size=(frames, 1, 25), dtype=np.uint8)
        streams.append(CameraStream(f"cam{c}", "kinect_v2", np.arange(frames) / rate,
                                    positions, states, np.ones((frames, 1), np.int64)))
    return Recording.from_streams(streams)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rows = []
    if DATA.exists():
        ntu = sorted(DATA.glob("ntu/*.skeleton"))
        rate, size = throughput(ntu, read_ntu, args.repeats)
        rows.append((f"NTU .skeleton reader ({len(ntu)} files, {size:.1f} MB)", f"{rate:.0f} MB/s"))
        azure = sorted(DATA.glob("azure_kinect_dual/*/positions_3d.csv"))
        rate, size = throughput(azure, lambda p: read_azure_csv(p, None), args.repeats)
        rows.append((f"Azure Kinect CSV reader ({len(azure)} files, {size:.1f} MB)",
                     f"{rate:.0f} MB/s"))
        with tempfile.TemporaryDirectory() as folder:
            csv = Path(folder) / "ntu.csv"
            write(read_file(ntu[1]), csv)
            rate, size = throughput([csv], read_csv, args.repeats)
            rows.append((f"skelfuse CSV reader ({size:.1f} MB)", f"{rate:.0f} MB/s"))
    with tempfile.TemporaryDirectory() as folder:
        hour = an_hour()
        path = Path(folder) / "hour.skf"
        seconds = best_of(1, write_native, hour, path)
        size = os.path.getsize(path) / 1e6
        rows.append((f"native write, 1 h × 4 cameras × 30 Hz ({size:.0f} MB)", f"{seconds:.2f} s"))
        seconds = best_of(args.repeats, read_native, path)
        rows.append(("native load, same file", f"{seconds:.2f} s"))
    width = max(len(r[0]) for r in rows)
    print(f"skelfuse reader benchmark — {time.strftime('%Y-%m-%d')}, {platform.machine()}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    for label, value in rows:
        print(f"  {label:<{width}}  {value:>10}")


if __name__ == "__main__":
    main()
