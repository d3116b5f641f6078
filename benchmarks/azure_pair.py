"""Fusing the two real Azure Kinects of ../shared/data: steadier than either camera?

Run from the project root:  python benchmarks/azure_pair.py

Calibrates the pair from the skeletons (robust Kabsch on tracked joints), fuses with the
defaults, and compares the fused skeleton with each camera and with their plain average:
bone-length spread (median over limb bones of each bone's length std) and jitter (median
size of the second difference), both in mm.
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


def main() -> None:
    from skelfuse.fusion.config import FusionConfig

    print(f"two real Azure Kinects (../shared/data/azure_kinect_dual), {time.strftime('%Y-%m-%d')}")
    print(f"  {'set':4s} {'':22s} {'spread mm':>10s} {'÷better':>8s} {'jitter mm':>10s} "
          f"{'÷better':>8s}")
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
        rows["plain average"] = naive_average(np.moveaxis(prepared.positions[:, :, 0], 1, 0),
                                              np.moveaxis(prepared.states[:, :, 0], 1, 0))
        rows["skelfuse"] = fuse_recording(recording, calibration).positions[:, 0]
        better_spread = min(spread(rows[n], skeleton) for n in recording.cameras)
        better_jitter = min(jitter(rows[n]) for n in recording.cameras)
        for name, positions in rows.items():
            s, j = spread(positions, skeleton), jitter(positions)
            print(f"  {session:4s} {name:22s} {s:10.2f} {s / better_spread:8.2f} {j:10.2f} "
                  f"{j / better_jitter:8.2f}")


if __name__ == "__main__":
    main()
