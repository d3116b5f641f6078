"""``skelfuse fuse``: read inputs, calibrate if needed, fuse, write the output CSV."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from os import PathLike, fspath

from ..calibration import Calibration, read_calibration
from ..errors import InputError
from ..recording import PoseSequence
from .config import FusionConfig

__all__ = ["FuseResult", "fuse_files"]


@dataclass
class FuseResult:
    """What ``fuse_files`` did, for the CLI to report."""

    estimate: PoseSequence
    calibration: Calibration
    calibrated_here: bool
    seconds: float
    cameras: list[str]


def fuse_files(
    inputs: Sequence[str | PathLike[str]],
    output: str | PathLike[str],
    *,
    calibration: str | PathLike[str] | None = None,
    config: FusionConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> FuseResult:
    """Fuse the cameras in ``inputs`` (``PATH`` or ``NAME=PATH``) and write ``output``.

    The calibration comes from ``calibration`` (a JSON file), else from the inputs (a
    simulated recording carries its own), else it is computed from the skeletons
    (:func:`skelfuse.calibrate.calibrate`), which ``calibrated_here`` reports.
    The output is the fused-skeleton CSV (INTERFACES.md): world frame, metres.
    """
    from ..calibrate import calibrate, kabsch_calibration
    from ..io import read_recording
    from ..io.csv import write_fused_csv
    from .pipeline import fuse_recording

    recording = read_recording(inputs)
    for stream in recording.streams():
        if not stream.has_positions:
            raise InputError(f"camera {stream.name!r} holds joint orientations only, no "
                             "positions: fuse the positions files", stream.metadata.get("path"))
    calibrated_here = False
    if calibration is not None:
        cal = read_calibration(calibration)
        path = fspath(calibration)
        for name in recording.camera_names:
            cal.camera(name, path)
    elif recording.calibration is not None:
        cal = recording.calibration
    elif len(recording.cameras) > 1:
        cal = calibrate(recording)
        calibrated_here = True
    else:
        cal = kabsch_calibration(recording)  # one camera: its frame is the world
    if len(recording.cameras) == 0:
        raise InputError("no cameras in the inputs")
    start = time.perf_counter()
    estimate = fuse_recording(recording, cal, config, progress=progress)
    seconds = time.perf_counter() - start
    write_fused_csv(output, estimate.timestamps, estimate.positions, estimate.person_ids,
                    estimate.skeleton.joint_names)
    return FuseResult(estimate, cal, calibrated_here, seconds, recording.camera_names)
