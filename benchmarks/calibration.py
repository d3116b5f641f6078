"""Calibration accuracy and speed — the README's calibration table.

Run from the project root:  python benchmarks/calibration.py

Simulated: 40 s of the shared BVH walks chained into a walk-around (``chain_motion``), Kinect
v2 with every sensor error on, random rigs of 2-4 cameras; errors are the worst camera pair's
relative rotation and translation against the truth, the worst relative clock error and the
floor normal's error; beside it a plain robust Kabsch given the true clocks. Real: the two
Azure Kinect sets calibrated independently (they share a rig), and the Northwestern-UCLA
subject-1 triplets calibrated together as takes. Speed: a 60 s four-camera recording.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from skelfuse.calibrate import calibrate, kabsch_calibration
from skelfuse.io import read_recording
from skelfuse.model.geometry import invert, rotation_angle_deg
from skelfuse.model.recording import Recording
from skelfuse.sim.chain import chain_motion
from skelfuse.sim.simulate import simulate

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def pair_errors(estimate, truth, names, clocks=True):
    rotation, translation, clock = [], [], []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            e = invert(estimate.camera(a).world_from_camera) @ estimate.camera(b).world_from_camera
            t = invert(truth.camera(a).world_from_camera) @ truth.camera(b).world_from_camera
            rotation.append(rotation_angle_deg(e[:3, :3].T @ t[:3, :3]))
            translation.append(100 * np.linalg.norm(e[:3, 3] - t[:3, 3]))
            if clocks:
                de = estimate.camera(b).time_offset - estimate.camera(a).time_offset
                dt = truth.camera(b).time_offset - truth.camera(a).time_offset
                clock.append(30 * abs(de - dt))
    return max(rotation), max(translation), max(clock) if clock else float("nan")


def on_true_clocks(recording: Recording) -> Recording:
    """The recording with every camera's timestamps moved onto the world clock."""
    streams = [dataclasses.replace(s, timestamps=s.timestamps
                                   + recording.calibration.camera(s.name).time_offset)
               for s in recording.streams()]
    return Recording.from_streams(streams)


def fused_mpjpe(recording: Recording, calibration) -> float:
    """MPJPE (mm) of the default fusion with ``calibration``, its output put on the world
    clock (a calibration's clock is its reference camera's) and aligned rigidly to the truth
    (its world is its own: floor and heading)."""
    from skelfuse.evaluation.metrics import rigid_mpjpe_mm
    from skelfuse.fusion.fuser import fuse_recording
    from skelfuse.model.recording import PoseSequence

    fused = fuse_recording(recording, calibration)
    reference = calibration.extra.get("reference") or recording.camera_names[0]
    shift = recording.calibration.camera(reference).time_offset \
        - calibration.camera(reference).time_offset
    fused = PoseSequence(fused.timestamps + shift, fused.positions, fused.person_ids,
                         fused.skeleton)
    return rigid_mpjpe_mm(fused, recording.truth)


def main() -> None:
    walks = sorted(str(p) for p in DATA.glob("bvh/**/*walk*.bvh")) or ["sample"]
    print(f"calibration, {time.strftime('%Y-%m-%d')}, Kinect v2 simulated, 40 s walk-around")
    print(f"  {'rig':10s}{'cams':>5s}{'rot °':>8s}{'trans cm':>10s}{'clock fr':>10s}"
          f"{'floor °':>9s}{'Kabsch rot °':>14s}{'Kabsch cm':>11s}{'s':>6s}")
    for seed in range(6):
        rig = f"random:{seed}"
        recording = simulate(chain_motion(walks, 40.0, seed=seed), rig, "kinect2",
                             seed).recording
        names = recording.camera_names
        started = time.perf_counter()
        cal = calibrate(recording)
        seconds = time.perf_counter() - started
        rot, trans, clock = pair_errors(cal, recording.calibration, names)
        up = np.array([0.0, 1.0, 0.0])
        est = invert(cal.camera(names[0]).world_from_camera)[:3, :3] @ up
        ref = invert(recording.calibration.camera(names[0]).world_from_camera)[:3, :3] @ up
        floor = np.degrees(np.arccos(np.clip(est @ ref, -1, 1)))
        plain = kabsch_calibration(on_true_clocks(recording))
        krot, ktrans, _ = pair_errors(plain, recording.calibration, names, clocks=False)
        print(f"  {rig:10s}{len(names):5d}{rot:8.2f}{trans:10.2f}{clock:10.2f}{floor:9.2f}"
              f"{krot:14.2f}{ktrans:11.2f}{seconds:6.1f}")

    recording = simulate(chain_motion(walks, 60.0, seed=9), "around-4", "kinect2", 9).recording
    started = time.perf_counter()
    calibrate(recording)
    print(f"60 s, 4 cameras (around-4): {time.perf_counter() - started:.1f} s")

    recording = simulate(chain_motion(walks, 40.0, seed=3), "ring:8", "kinect2", 3).recording
    started = time.perf_counter()
    cal = calibrate(recording)
    seconds = time.perf_counter() - started
    rot, trans, clock = pair_errors(cal, recording.calibration, recording.camera_names)
    own = fused_mpjpe(recording, cal)
    true = fused_mpjpe(recording, recording.calibration)
    print(f"40 s, 8 cameras (ring:8): rot {rot:.2f}°, trans {trans:.2f} cm, clock {clock:.2f} fr, "
          f"{seconds:.1f} s; fused MPJPE {own:.1f} mm with it, {true:.1f} mm with the true poses")

    azure = DATA / "azure_kinect_dual"
    if azure.exists():
        poses = []
        for s in ("01", "02"):
            rec = read_recording([f"master={azure / f'{s}_master' / 'positions_3d.csv'}",
                                  f"sub={azure / f'{s}_sub' / 'positions_3d.csv'}"])
            cal = calibrate(rec)
            pair = cal.extra["quality"]["pairs"]["master-sub"]
            plain = kabsch_calibration(rec).camera("sub").extra["residual_median_mm"]
            verdict = cal.extra["quality"]["verdict"]
            print(f"Azure set {s}: residual median {pair['median_mm']} mm (plain Kabsch "
                  f"{plain} mm), p95 {pair['p95_mm']} mm, verdict {verdict}")
            poses.append(invert(cal.camera("master").world_from_camera)
                         @ cal.camera("sub").world_from_camera)
        a, b = poses
        angle = rotation_angle_deg(a[:3, :3].T @ b[:3, :3])
        print(f"Azure sets 01 and 02 agree within {angle:.2f}° "
              f"and {100 * np.linalg.norm(a[:3, 3] - b[:3, 3]):.2f} cm")
    nw = sorted((DATA / "nw_ucla").glob("*_s01_*.json"))
    if nw:
        groups: dict[str, list[str]] = {}
        for path in nw:
            take, _, view = path.stem.rpartition("_")
            groups.setdefault(take, []).append(f"{view}={path}")
        takes = [read_recording(g) for g in groups.values()]
        cal = calibrate(takes)
        print(f"NW-UCLA subject 1, {len(takes)} takes: verdict {cal.extra['quality']['verdict']}")
        for pair, entry in cal.extra["quality"]["pairs"].items():
            print(f"  {pair}: median {entry['median_mm']} mm, p95 {entry['p95_mm']} mm, "
                  f"{entry['frames_shared']} frames")


if __name__ == "__main__":

    main()
