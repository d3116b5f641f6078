"""Bit-identity of the fused output across a change to the kernel: save a reference of many
rig × setting cases before it, check against it after.

Run from the project root:
    python benchmarks/kernel_reference.py save REFERENCE.npz    (before the change)
    python benchmarks/kernel_reference.py check REFERENCE.npz   (after it)

Cases: the shipped clip on front-3, thesis-90 (two people), around-4 and azure-pair, each
with the defaults, every rule, the Kalman filter with zero velocity, the particle filter
(constant and zero velocity, few particles), no constraints, no gating, no labels, the
one-frame smoother, no fixed lag, and the none, Holt and One Euro filters: 64 in all.
``check`` lists every case whose positions (NaN where absent, compared as such) or person
ids differ, with the largest difference, and exits 1 when any does. A change that is meant
to change the output (a fix, a retuning) shows here which cases it moved and by how much.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.fuser import fuse_recording
from skelfuse.sim.simulate import simulate

SETTINGS = {
    "default": {}, "none": {"filter": {"kind": "none"}}, "holt": {"filter": {"kind": "holt"}},
    "euro": {"filter": {"kind": "one-euro"}}, "smooth": {"filter": {"smooth": True}},
    "lag0": {"filter": {"fixed_lag": 0}},
    "particle": {"filter": {"kind": "particle"}, "particles": {"count": 300}},
    "particle-zv": {"filter": {"kind": "particle", "motion": "zero-velocity"},
                    "particles": {"count": 200}},
    "zero-velocity": {"filter": {"motion": "zero-velocity"},
                      "rule": {"rule": "extended-best-camera"}},
    "sequential": {"rule": {"rule": "sequential"}}, "average": {"rule": {"rule": "average"}},
    "weighted": {"rule": {"rule": "weighted-average"}},
    "best": {"rule": {"rule": "best-camera"}},
    "no-constraints": {"constraints": {"enabled": False}},
    "no-gating": {"outliers": {"enabled": False}}, "no-labels": {"labels": {"auto": False}},
}
RIGS = (("front-3", "kinect2", 1), ("thesis-90", "kinect2", 2), ("around-4", "kinect2", 1),
        ("azure-pair", "azure", 1))


def _cases():
    """(name, fused sequence) of every rig × setting."""
    for rig, sensor, people in RIGS:
        recording = simulate("cmu_131_01", rig, sensor, 1, people=people).recording
        for name, changes in SETTINGS.items():
            sequence = fuse_recording(recording, config=FusionConfig().with_changes(**changes))
            yield f"{rig}/{name}", sequence


def _difference(kept: np.ndarray, now: np.ndarray) -> str:
    if kept.shape != now.shape:
        return f"shape {kept.shape} against {now.shape}"
    absent = int((np.isnan(kept) != np.isnan(now)).sum())
    both = ~np.isnan(kept) & ~np.isnan(now)
    largest = float(np.max(np.abs(kept[both] - now[both]))) if both.any() else 0.0
    return f"largest difference {1000 * largest:.3f} mm, {absent} values absent in one only"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=("save", "check"))
    parser.add_argument("reference", help="the .npz file to write or compare with")
    args = parser.parse_args()
    begin = time.perf_counter()
    kept = {} if args.mode == "save" else dict(np.load(args.reference))
    store, differ, count = {}, 0, 0
    for name, sequence in _cases():
        count += 1
        if args.mode == "save":
            store[f"{name}/positions"] = sequence.positions
            store[f"{name}/ids"] = sequence.person_ids
            continue
        positions, ids = kept.get(f"{name}/positions"), kept.get(f"{name}/ids")
        if positions is None:
            print(f"  {name}: not in the reference")
            differ += 1
        elif not np.array_equal(positions, sequence.positions, equal_nan=True):
            print(f"  {name}: positions differ, {_difference(positions, sequence.positions)}")
            differ += 1
        elif not np.array_equal(ids, sequence.person_ids):
            print(f"  {name}: person ids differ")
            differ += 1
    seconds = time.perf_counter() - begin
    if args.mode == "save":
        np.savez_compressed(args.reference, **store)
        print(f"saved {count} cases to {args.reference} in {seconds:.0f} s")
        return 0
    print(f"{count - differ} of {count} cases identical to {args.reference} ({seconds:.0f} s)")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
