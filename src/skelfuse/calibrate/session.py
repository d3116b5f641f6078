"""Calibrating what a user gives: files grouped into takes, long recordings in windows.

:func:`calibrate_files` is ``skelfuse calibrate``: it reads the inputs as ``fuse`` does (the
same camera names, multi-camera files included), groups them into takes of one rig, and
calibrates. :func:`calibrate_source` calibrates one recording of any length: one longer than
the sample is calibrated on windows spread over it (each a take of the same rig, its clock
offsets the median over the windows), so an hour costs what two minutes cost.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from os import PathLike, fspath

import numpy as np

from ..errors import InputError
from ..io.source import RecordingSource, StreamSource, open_recording
from ..model.calibration import Calibration
from ..model.recording import MAX_RANGE_M
from .rig import calibrate

__all__ = ["SAMPLE_SECONDS", "WINDOW_SECONDS", "calibrate_files", "calibrate_source",
           "read_takes"]

#: Seconds of a long recording calibration looks at, by default.
SAMPLE_SECONDS = 120.0
#: ... in windows of about this length (each long enough to find the clock offsets in).
WINDOW_SECONDS = 30.0


def calibrate_source(source: RecordingSource, reference: str | None = None, *,
                     time_offsets: bool = True, seconds: float = SAMPLE_SECONDS,
                     seed: int = 0) -> Calibration:
    """Calibrate the cameras of ``source`` from the skeletons (:func:`calibrate`).

    A recording up to 1.25 × ``seconds`` long (or any, with ``seconds`` 0) is calibrated
    whole. A longer one is calibrated on ``seconds`` of it: windows of about
    :data:`WINDOW_SECONDS` spread evenly from its start to its end (so a walk anywhere in it
    counts), calibrated together as takes of one rig; each camera's clock offset is the
    median of the windows that fit the rig. ``extra["windows"]`` says which were used.
    """
    duration = source.duration()
    if not seconds or duration <= 1.25 * seconds:
        return calibrate(source.load(), reference, time_offsets=time_offsets, seed=seed)
    count = max(2, round(seconds / WINDOW_SECONDS))
    width = seconds / count / duration  # of each camera's span
    starts = np.linspace(0.0, 1.0 - width, count)
    takes = [source.window(float(a), float(a) + width) for a in starts]
    calibration = calibrate(takes, reference, time_offsets=time_offsets, seed=seed)
    windows = calibration.extra.pop("takes")
    used = [w for w in windows if w["used"]]
    for name, camera in calibration.cameras.items():
        camera.time_offset = float(np.median([w["time_offsets"][name] for w in used]))
    calibration.extra["windows"] = {
        "count": count, "seconds": float(seconds), "duration": duration,
        "starts": [round(float(a) * duration, 1) for a in starts],
        "used": [w["used"] for w in windows],
        "residual_median_mm": [w["residual_median_mm"] for w in windows],
    }
    return calibration


def calibrate_files(
    inputs: Sequence[str | PathLike[str]],
    reference: str | None = None,
    *,
    time_offsets: bool = True,
    by_stem: bool = False,
    seconds: float = SAMPLE_SECONDS,
    max_range: float = MAX_RANGE_M,
    out_of_range: str = "error",
) -> Calibration:
    """Calibrate the cameras in ``inputs`` (``PATH`` or ``NAME=PATH``).

    Cameras are named as everywhere else (a file's own camera names, else its stem, or
    NAME). A camera named again starts a new take of the same rig; with ``by_stem`` a
    single-camera file named ``TAKE_CAMERA`` is camera ``CAMERA`` of take ``TAKE`` (the
    Northwestern-UCLA naming). One take is calibrated with :func:`calibrate_source`, several
    together with :func:`calibrate`. ``max_range`` and ``out_of_range`` are
    :func:`~skelfuse.io.read_file`'s.
    """
    sources = read_takes(inputs, by_stem, max_range=max_range, out_of_range=out_of_range)
    if len(sources) == 1:
        return calibrate_source(sources[0], reference, time_offsets=time_offsets,
                                seconds=seconds)
    return calibrate([s.load() for s in sources], reference, time_offsets=time_offsets)


def read_takes(inputs: Sequence[str | PathLike[str]], by_stem: bool = False,
               **options) -> list[RecordingSource]:
    """The inputs opened (:func:`~skelfuse.io.source.open_recording`) and grouped into takes
    of one rig, as :func:`calibrate_files` describes; ``options`` are ``open_recording``'s.
    """
    from ..io import distinct_inputs

    takes: list[dict[str, StreamSource]] = []
    by_take: dict[str, dict[str, StreamSource]] = {}
    for name, path in distinct_inputs(inputs):
        spec = path if name is None else f"{name}={path}"
        if by_stem and name is None:
            stem = os.path.splitext(os.path.basename(path))[0]
            take, _, camera = stem.rpartition("_")
            if not take:
                raise InputError("--takes needs file names like TAKE_CAMERA", path)
            (stream,) = _single(open_recording([f"{camera}={path}"], **options), path)
            by_take.setdefault(take, {})[camera] = stream
            continue
        for stream in open_recording([spec], **options).streams():
            index = next((k for k, take in enumerate(takes) if stream.name not in take),
                         len(takes))
            if index == len(takes):
                takes.append({})
            takes[index][stream.name] = stream
    return [RecordingSource(take) for take in [*by_take.values(), *takes]]


def _single(source: RecordingSource, path: str | PathLike[str]) -> list[StreamSource]:
    if len(source.cameras) != 1:
        raise InputError(f"--takes reads one camera per file; this one holds "
                         f"{len(source.cameras)}", fspath(path))
    return source.streams()
