"""The evaluation report: a fixed-width table of metrics, and the work of ``skelfuse eval``.

``skelfuse eval ESTIMATE --truth RECORDING [--json OUT]`` reads a fused estimate (the fused
CSV layout ``frame,time,body,joint,x,y,z`` in the world frame, or a native recording holding
one such stream), judges it against the ground truth of RECORDING
(:func:`skelfuse.evaluation.metrics.evaluate`), judges the baselines built from RECORDING's
cameras the same way
(:func:`skelfuse.evaluation.baselines.baselines`), and prints one table with the estimate first.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from os import PathLike, fspath

import numpy as np

from ..errors import InputError
from ..model.calibration import CameraCalibration
from ..model.recording import MAX_RANGE_M, STATE_INFERRED, CameraStream, PoseSequence
from .metrics import Evaluation, check_pose_sequence, evaluate

__all__ = ["evaluate_files", "format_table", "pose_sequence_from_stream", "read_estimate",
           "read_estimate_spreads"]

# (heading, unit, attribute, scale, decimals)
_COLUMNS = (
    ("MPJPE", "mm", "mpjpe_mm", 1.0, 1),
    ("PCK@5cm", "%", "pck_5cm", 100.0, 1),
    ("PCK@10cm", "%", "pck_10cm", 100.0, 1),
    ("jitter", "m/s²", "jitter_m_s2", 1.0, 2),
    ("(truth)", "m/s²", "jitter_truth_m_s2", 1.0, 2),
    ("lag", "ms", "lag_ms", 1.0, 1),
    ("bone std", "mm, med.", "bone_length_std_median_mm", 1.0, 1),
    ("coverage", "%", "coverage", 100.0, 1),
    ("L/R err", "%", "left_right_error_rate", 100.0, 1),
    ("total sq err", "m²", "total_squared_error_m2", 1.0, 4),
)


def format_table(rows: Mapping[str, Evaluation]) -> str:
    """A fixed-width table, one row per evaluation, with a two-line header (names, units).

    Columns: MPJPE (mm), PCK at 5 and 10 cm (%), jitter of the estimate and, in the column
    ``(truth)`` beside it, of the truth on the same joint-frames (m/s²), lag (ms, positive =
    the estimate lags), median bone-length std (mm), coverage (%), left/right label errors
    (%), the thesis's total squared error (m²). A figure that could not be computed shows
    ``-``.
    """
    name_width = max([len(name) for name in rows] + [len("estimate")])
    widths = [max(len(heading), len(unit), 8) for heading, unit, *_ in _COLUMNS]
    lines = [
        " " * name_width + "".join(f"  {h:>{w}}" for (h, *_), w in zip(_COLUMNS, widths,
                                                                        strict=True)),
        " " * name_width + "".join(f"  {u:>{w}}" for (_, u, *_), w in zip(_COLUMNS, widths,
                                                                          strict=True)),
    ]
    for name, result in rows.items():
        cells = []
        for (_, _, attribute, scale, decimals), width in zip(_COLUMNS, widths, strict=True):
            value = float(getattr(result, attribute)) * scale
            # rounded first, so -0.004 shows as 0.0, not with a sign that is not there
            rounded = round(value, decimals) + 0.0 if math.isfinite(value) else value
            text = f"{rounded:.{decimals}f}" if math.isfinite(value) else "-"
            cells.append(f"  {text:>{width}}")
        lines.append(f"{name:<{name_width}}" + "".join(cells))
    return "\n".join(lines)


# --------------------------------------------------------------------------------------
# Reading an estimate


def pose_sequence_from_stream(
    stream: CameraStream, calibration: CameraCalibration | None = None
) -> PoseSequence:
    """One stream of fused skeletons as a :class:`PoseSequence`, person ids = its body ids.

    Parameters
    ----------
    stream:
        Positions ``(T, B, J, 3)`` metres in the world frame (``calibration`` None) or in a
        camera frame that ``calibration`` maps to the world; body ids are person ids.
        Joints of state 0 (not tracked) count as not estimated.
    calibration:
        Optional extrinsic and clock offset of the stream.

    Returns
    -------
    PoseSequence
        ``(T, P, J, 3)`` metres, world frame, ``P`` the distinct body ids in increasing order;
        NaN where a person or joint is absent. Timestamps on the world clock.
    """
    values = stream.positions.copy()
    values[stream.states < STATE_INFERRED] = np.nan
    ids, positions = _by_person(stream, values)
    times = stream.timestamps
    if calibration is not None:
        positions = calibration.to_world(positions)
        times = times + calibration.time_offset
    return PoseSequence(times, positions, ids, stream.skeleton)


def _by_person(stream: CameraStream, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``values`` ``(T, B, J, ...)`` on the stream's body slots, rearranged to one column
    per distinct body id ``(T, P, J, ...)`` (ids in increasing order, NaN where absent)."""
    ids = np.unique(stream.body_ids[stream.present])
    frame, slot = np.nonzero(stream.present)
    person = np.searchsorted(ids, stream.body_ids[frame, slot])
    out = np.full((stream.n_frames, ids.size, *values.shape[2:]), np.nan)
    out[frame, person] = values[frame, slot]
    return ids, out


def read_estimate(path: str | PathLike[str]) -> PoseSequence:
    """Read a fused estimate: a fused CSV, or a native recording of one stream.

    A fused CSV (``frame,time,body,joint,x,y,z``, world frame, ``body`` the person id) is
    read with :func:`skelfuse.io.csv.read_fused_csv`. A native recording must hold one
    camera stream (world frame, or mapped there by the recording's calibration) or, with no
    cameras, its poses alone.
    """
    return read_estimate_spreads(path)[0]


def read_estimate_spreads(path: str | PathLike[str]
                          ) -> tuple[PoseSequence, np.ndarray | None]:
    """:func:`read_estimate`, and the joints' spreads where the file has them (a fused
    CSV's ``spread`` column): ``(T, P, J)`` metres on the estimate's frames and people,
    NaN where unknown; None when the file holds none."""
    from ..io import detect_format, read_file
    from ..io.csv import read_fused_csv

    path = fspath(path)
    fmt = detect_format(path)
    if fmt == "csv":
        stream, spreads = read_fused_csv(path)
        sequence = pose_sequence_from_stream(stream)
        if spreads is None:
            return sequence, None
        spreads = _by_person(stream, spreads)[1]
        spreads[~np.isfinite(sequence.positions).all(axis=-1)] = np.nan  # no joint, no spread
        return sequence, spreads
    if fmt != "native":
        raise InputError(
            "not a fused estimate: expected a fused CSV (frame,time,body,joint,x,y,z) or a "
            "skelfuse recording of one stream", path,
        )
    recording = read_file(path)
    if len(recording.cameras) == 1:
        stream = recording.streams()[0]
        calibration = None
        if recording.calibration is not None:
            calibration = recording.calibration.camera(stream.name, path)
        return pose_sequence_from_stream(stream, calibration), None
    if not recording.cameras and recording.truth is not None:
        return recording.truth, None
    raise InputError(
        f"holds {len(recording.cameras)} camera streams: an estimate is one stream of fused "
        "skeletons", path,
    )


# --------------------------------------------------------------------------------------
# The eval command


def _nothing_compared(estimate: PoseSequence, truth: PoseSequence) -> str:
    """Why no joint of ``estimate`` could be judged against ``truth``."""
    est, ref = estimate.timestamps, truth.timestamps
    if not np.isfinite(estimate.positions).any():
        return "the estimate holds no joint positions: nothing to judge"
    if est[-1] < ref[0] or est[0] > ref[-1]:
        return (f"the estimate ({est[0]:.2f}-{est[-1]:.2f} s) and the truth ({ref[0]:.2f}-"
                f"{ref[-1]:.2f} s) share no time: is the estimate of another recording, or "
                "on another clock?")
    return ("no joint of the estimate falls on a frame and joint of the truth: is it of "
            "another recording?")


def evaluate_files(
    estimate_path: str | PathLike[str] | None,
    truth_path: str | PathLike[str],
    json_out: str | PathLike[str] | None = None,
    *,
    max_range: float = MAX_RANGE_M,
    out_of_range: str = "error",
) -> str:
    """Judge the estimate in ``estimate_path`` and the baselines against ``truth_path``.

    Parameters
    ----------
    estimate_path:
        A fused CSV or a native recording of one stream (:func:`read_estimate`); None to
        judge the baselines alone.
    truth_path:
        A native recording with ground truth; with cameras it must also carry a calibration
        naming all of them, and the baselines (each camera, the best camera, the naive
        average) are judged beside the estimate.
    json_out:
        Optional path for every figure as JSON (per joint, per bone and per frame too),
        written atomically.

    Returns
    -------
    str
        A title line and the table (:func:`format_table`), estimate first.

    Raises
    ------
    InputError
        Naming the file: no ground truth in the recording, an unreadable file, an estimate
        whose joints are not the truth's, a camera missing from the calibration.
    """
    from ..io import read_file
    from ..io.atomic import atomic_write_text
    from .baselines import baselines

    truth_path = fspath(truth_path)
    estimate_path = None if estimate_path is None else fspath(estimate_path)
    recording = read_file(truth_path, max_range=max_range, out_of_range=out_of_range)
    truth = recording.truth
    if truth is None:
        raise InputError("no ground truth in this recording (evaluation needs one, as "
                         "skelfuse simulate writes)", truth_path)
    try:
        check_pose_sequence(truth, "truth")
    except InputError as error:
        raise error.located(truth_path) from None
    results = {}
    if estimate_path is not None:
        estimate = read_estimate(estimate_path)
        try:
            result = evaluate(estimate, truth)
        except InputError as error:
            raise error.located(estimate_path) from None
        if result.joint_frames == 0:
            raise InputError(_nothing_compared(estimate, truth), estimate_path)
        results[os.path.basename(estimate_path)] = result
    label = next(iter(results), "the baselines")
    try:
        for name, sequence in baselines(recording).items():
            results[name if name not in results else f"{name} (baseline)"] = evaluate(
                sequence, truth)
    except InputError as error:
        raise error.located(truth_path) from None

    persons = truth.person_ids.size
    title = (f"{label} against the truth in {os.path.basename(truth_path)}: "
             f"{truth.timestamps.size} frames, {persons} person{'s' if persons != 1 else ''}, "
             f"{truth.skeleton.title} skeleton")
    if len(results) == (estimate_path is not None):
        title += " (no cameras in the recording: no baselines)"
    if json_out is not None:
        report = {
            "estimate": None if estimate_path is None
            else {"file": estimate_path, "label": label},
            "truth": {"file": truth_path, "skeleton": truth.skeleton.name,
                      "frames": int(truth.timestamps.size), "persons": int(persons)},
            "results": {name: result.to_dict() for name, result in results.items()},
        }
        atomic_write_text(json_out, json.dumps(report, indent=1, allow_nan=False) + "\n")
    return title + "\n" + format_table(results)
