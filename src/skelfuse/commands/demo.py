"""``skelfuse demo``: the whole pipeline on built-in data, no files needed.

Simulates the shipped CMU motion clip on a three-camera Kinect v2 rig, fuses it with the
default settings and, for comparison, with everything a user would otherwise reach for: each
camera alone, the best camera, the naive and the confidence-weighted average, winner-takes-all
per joint, Holt smoothing (the Kinect SDK's filter) and One Euro on the weighted average, and
each of the thesis's update rules with a constant-velocity Kalman filter, and the particle
filter. Prints one table,
writes the fused CSV, two figures (error per joint, a hand's trajectory) and the HTML report
(``report.html``, as ``skelfuse report`` writes it) into the output
folder, and ends with ``demo: fused MPJPE X mm, best camera Y mm``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import AbstractContextManager

__all__ = ["DEMO_CLIP", "DEMO_RIG", "run", "run_demo"]

DEMO_CLIP = "cmu_131_01"
DEMO_RIG = "front-3"
THESIS_RULES = ("sequential", "average", "weighted-average", "best-camera",
                "extended-best-camera")


def run_demo(output: str | os.PathLike[str], *, seed: int = 0,
             compile_note: AbstractContextManager | None = None) -> Iterator[str]:
    """Run the demo into folder ``output``, yielding the lines it reports.

    The Kalman and particle kernels are compiled (or loaded from numba's cache) once, before
    the first fusion, inside ``compile_note`` when they compile."""
    from ..evaluation.baselines import WEIGHTED_AVERAGE, baselines
    from ..evaluation.figures import write_report
    from ..evaluation.metrics import evaluate
    from ..evaluation.report import format_table
    from ..fusion.config import FusionConfig
    from ..fusion.fuser import Fuser, fuse_recording
    from ..fusion.smoothers import smooth_pose_sequence
    from ..fusion.warmup import warm_up
    from ..io.atomic import output_folder
    from ..io.calibration import write_calibration
    from ..io.native import write_native
    from ..sim.simulate import simulate
    from ..sinks.csv import CsvSink
    from ..sinks.memory import MemorySink
    from ..sinks.tee import TeeSink

    output_folder(output, "the demo")
    os.makedirs(output, exist_ok=True)
    recording = simulate(DEMO_CLIP, DEMO_RIG, "kinect2", seed).recording
    truth = recording.truth
    yield (f"demo: simulated the shipped clip {DEMO_CLIP} ({truth.timestamps.size} frames at "
           f"30 Hz, a person starting, walking, turning and stopping) on the {DEMO_RIG} rig "
           f"of {len(recording.cameras)} Kinect v2 cameras")
    write_native(recording, os.path.join(output, "recording.skf"), created=None)
    write_calibration(recording.calibration, os.path.join(output, "calibration.json"))

    default = FusionConfig()
    particle = default.with_changes(filter={"kind": "particle"})
    warm_up(default, particle, note=compile_note)
    fuser = Fuser(recording.camera_names, [s.skeleton for s in recording.streams()],
                  recording.calibration, default)
    memory = MemorySink()  # and fused.csv beside it, with the spreads a PoseSequence lacks
    with TeeSink(CsvSink(os.path.join(output, "fused.csv")), memory) as sink:
        sink.open(fuser.skeleton)
        for chunk in fuser.chunks(recording):
            sink.write_chunk(chunk)
    fused = memory.sequence()
    estimates = {f"skelfuse ({default.rule.rule}, Kalman CV)": fused}
    candidates = baselines(recording)
    estimates.update(candidates)
    weighted = candidates[WEIGHTED_AVERAGE]
    estimates["Holt (Kinect SDK default) on the weighted average"] = smooth_pose_sequence(
        weighted, "holt", preset="default")
    estimates["One Euro on the weighted average"] = smooth_pose_sequence(weighted, "one-euro")
    for rule in THESIS_RULES:
        config = default.with_changes(rule={"rule": rule})
        estimates[f"thesis: {rule}, Kalman CV"] = fuse_recording(recording, config=config)
    estimates[f"particle filter ({particle.particles.count:,} per joint, CV)"] = fuse_recording(
        recording, config=particle)
    rows = {name: evaluate(sequence, truth) for name, sequence in estimates.items()}

    best = next(name for name in rows if name.startswith("best camera"))
    figure_rows = {name: rows[name] for name in (next(iter(rows)), best, "naive average",
                                                 "thesis: extended-best-camera, Kalman CV")}
    figures = write_report(output, truth,
                           {name: estimates[name] for name in figure_rows}, figure_rows)
    yield format_table(rows)
    from ..evaluation.html_report import build_report
    from ..io.atomic import atomic_write_text

    page = build_report(recording, recording.calibration, fused, truth=truth, config=default,
                        rows=figure_rows, title=f"skelfuse demo: {DEMO_CLIP} on {DEMO_RIG}")
    atomic_write_text(os.path.join(output, "report.html"), page)
    written = ["recording.skf", "calibration.json", "fused.csv",
               *(os.path.basename(f) for f in figures), "report.html"]
    yield f"demo: wrote {', '.join(written)} in {output}"
    yield (f"demo: fused MPJPE {rows[next(iter(rows))].mpjpe_mm:.1f} mm, "
           f"best camera {rows[best].mpjpe_mm:.1f} mm")


def run(args) -> int:
    """``skelfuse demo``."""
    from .compiling import CompileNote

    for line in run_demo(args.output, compile_note=CompileNote("demo")):
        print(line, flush=True)
    return 0

