"""Fusing the two real Azure Kinects of ../shared/data: steadier than either camera?

Run from the project root:  python benchmarks/azure_pair.py

Calibrates the pair from the skeletons (robust Kabsch on tracked joints), fuses with the
defaults (offline: bone lengths learned from the whole recording) and with the lengths
learned as they come (as live), and compares the fused skeleton with each camera and with
their plain average: bone-length spread (median over limb bones of each bone's length std
over the whole take, and after its first 8 s), jitter (median size of the second
difference), the median distance of the joints from the cameras' mean, all in mm, and the
lag behind that mean (the shift within ±5 frames that brings them closest), in ms.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from skelfuse.calibrate import kabsch_calibration
from skelfuse.evaluation.baselines import naive_average
from skelfuse.fusion.fuser import fuse_recording
from skelfuse.fusion.observe import frames_from_recording, observations
from skelfuse.io import read_recording

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "azure_kinect_dual"


def jitter(positions: np.ndarray) -> float:
    second = positions[2:] - 2 * positions[1:-1] + positions[:-2]
    return float(1000 * np.nanmedian(np.linalg.norm(second, axis=-1)))


def spread(positions: np.ndarray, skeleton) -> float:
    limbs = [k for k, (_, child) in enumerate(skeleton.bones)
             if skeleton.groups[child] in ("arm", "leg", "hand", "foot")]
    lengths = np.linalg.norm(positions[:, skeleton.bones[limbs, 1]]
                             - positions[:, skeleton.bones[limbs, 0]], axis=-1)
    return float(1000 * np.nanmedian(np.nanstd(lengths, axis=0)))


def to_mean(positions: np.ndarray, mean: np.ndarray) -> float:
    return float(1000 * np.nanmedian(np.linalg.norm(positions - mean, axis=-1)))


def lag_ms(positions: np.ndarray, mean: np.ndarray, period: float) -> float:
    """How far behind the cameras' mean ``positions`` are: the shift (frames, ±5) that
    minimises their median distance, in ms (positive: later)."""
    shifts = range(-5, 6)
    cost = [np.nanmedian(np.linalg.norm(positions[max(s, 0):len(positions) + min(s, 0)]
                                        - mean[max(-s, 0):len(mean) - max(s, 0)], axis=-1))
            for s in shifts]
    return 1000 * period * shifts[int(np.argmin(cost))]


def main() -> None:
    from skelfuse.fusion.config import FusionConfig

    print(f"two real Azure Kinects (../shared/data/azure_kinect_dual), {time.strftime('%Y-%m-%d')}")
    print(f"  {'set':4s} {'':32s} {'spread mm':>10s} {'÷better':>8s} {'after 8 s':>10s} "
          f"{'÷better':>8s} {'jitter mm':>10s} {'÷better':>8s} {'to mean mm':>10s} "
          f"{'lag ms':>7s}")
    for session in ("01", "02"):
        recording = read_recording([f"master={DATA / f'{session}_master' / 'positions_3d.csv'}",
                                    f"sub={DATA / f'{session}_sub' / 'positions_3d.csv'}"])
        calibration = kabsch_calibration(recording)
        skeleton = recording.streams()[0].skeleton
        rows = {}
        for name, stream in recording.cameras.items():
            world = calibration.camera(name).to_world(stream.positions[:, 0])
            world[stream.states[:, 0] == 0] = np.nan
            rows[name] = world
        prepared = observations(frames_from_recording(recording, calibration), calibration,
                                skeleton, FusionConfig())
        mean = naive_average(np.moveaxis(prepared.positions[:, :, 0], 1, 0),
                             np.moveaxis(prepared.states[:, :, 0], 1, 0))
        rows["plain average"] = mean
        running = FusionConfig().with_changes(constraints={"lengths": "running"})
        rows["skelfuse, lengths as they come"] = fuse_recording(recording, calibration,
                                                                running).positions[:, 0]
        rows["skelfuse"] = fuse_recording(recording, calibration).positions[:, 0]
        period = float(np.median(np.diff(prepared.tick_times)))
        late = round(8.0 / period)
        better_spread = min(spread(rows[n], skeleton) for n in recording.cameras)
        better_late = min(spread(rows[n][late:], skeleton) for n in recording.cameras)
        better_jitter = min(jitter(rows[n]) for n in recording.cameras)
        for name, positions in rows.items():
            s, s8, j = spread(positions, skeleton), spread(positions[late:], skeleton), \
                jitter(positions)
            ticks = name not in recording.cameras  # (a camera's frames are its own)
            near = f"{to_mean(positions, mean):10.1f}" if ticks else f"{'':10s}"
            lag = f"{lag_ms(positions, mean, period):7.0f}" if ticks else f"{'':7s}"
            print(f"  {session:4s} {name:32s} {s:10.2f} {s / better_spread:8.2f} {s8:10.2f} "
                  f"{s8 / better_late:8.2f} {j:10.2f} {j / better_jitter:8.2f} {near} {lag}")


if __name__ == "__main__":
    main()
