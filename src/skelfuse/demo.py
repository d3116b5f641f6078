"""``skelfuse demo``: the whole pipeline on built-in data, no files needed.

Simulates the shipped CMU motion clip on a three-camera Kinect v2 rig, writes the recording,
its true calibration and the ground truth, and evaluates what exists so far against the
truth: each camera alone, the best camera and the naive average of tracked joints. Fusion
(issue 4) will join this table as its first row.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

__all__ = ["run_demo"]

DEMO_CLIP = "cmu_131_01"
DEMO_RIG = "front-3"


def run_demo(output: str | os.PathLike[str], *, seed: int = 0) -> Iterator[str]:
    """Run the demo into folder ``output``, yielding the lines it reports."""
    from .baselines import baselines
    from .calibration import write_calibration
    from .io.csv import write_fused_csv
    from .io.native import write_native
    from .metrics import evaluate
    from .report import format_table
    from .sim.simulate import simulate

    os.makedirs(output, exist_ok=True)
    recording = simulate(DEMO_CLIP, DEMO_RIG, "kinect2", seed).recording
    truth = recording.truth
    yield (f"demo: simulated the shipped clip {DEMO_CLIP} ({truth.timestamps.size} frames at "
           f"30 Hz) on the {DEMO_RIG} rig of {len(recording.cameras)} Kinect v2 cameras")
    write_native(recording, os.path.join(output, "recording.skf"), created=None)
    write_calibration(recording.calibration, os.path.join(output, "calibration.json"))
    write_fused_csv(os.path.join(output, "truth.csv"), truth.timestamps, truth.positions,
                    truth.person_ids, truth.skeleton.joint_names)
    candidates = baselines(recording)
    rows = {name: evaluate(sequence, truth) for name, sequence in candidates.items()}
    average = candidates["naive average"]
    write_fused_csv(os.path.join(output, "naive-average.csv"), average.timestamps,
                    average.positions, average.person_ids, average.skeleton.joint_names)
    yield f"demo: wrote recording.skf, calibration.json, truth.csv, naive-average.csv in {output}"
    yield format_table(rows)
    best = next(name for name in rows if name.startswith("best camera"))
    yield (f"demo: fusion is not built yet (issue 4): naive average MPJPE "
           f"{rows['naive average'].mpjpe_mm:.1f} mm, best camera {rows[best].mpjpe_mm:.1f} mm")
