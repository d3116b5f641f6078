"""The two tasks of a batch: calibrate a rig (:func:`calibrate_rig`) and fuse a take
(:func:`fuse_take`). Each runs anywhere (in this process, or on a Dask worker that sees the
same files), takes and returns plain data (strings, numbers, dicts), and writes its results
to disk itself, atomically, so a batch killed at any moment leaves only whole files.

What goes where under ``OUT_DIR`` (:func:`take_outputs`)::

    RIG/calibration.json          the rig's calibration, from its takes together
    RIG/TAKE.csv                  the fused people (or TAKE.skf)
    RIG/TAKE.calibration.json     the calibration the take was fused with (its clock offsets)
    RIG/TAKE.result.json          the take's line of summary.csv, written last: a take with
                                  one saying "ok" for the same inputs and settings is done
"""

from __future__ import annotations

import json
import os
import time
import traceback
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["calibrate_rig", "fingerprint", "fuse_take", "read_result", "rig_calibration_path",
           "rig_result", "take_outputs", "take_row"]

#: Seconds of a rig's takes its calibration uses, by default (takes spread evenly over the
#: rig): what ``skelfuse calibrate`` uses of a long recording, two minutes of motion, so a
#: setup of NTU RGB+D 120 (about 1,200 takes) calibrates in a minute, not in half an hour.
SAMPLE_SECONDS = 120.0
#: A take's verdict from the worst camera's residual (mm): the calibration report's bounds.
GOOD_MM, FAIR_MM = 60.0, 90.0
#: A camera body counts towards the residual with at least this many tracked joints.
MIN_JOINTS = 8
#: Frames of a camera compared with the fused people at once (bounded memory).
RESIDUAL_FRAMES = 2048


def rig_calibration_path(out_dir: str, rig: str) -> str:
    return os.path.join(out_dir, rig, "calibration.json")


def take_outputs(out_dir: str, key: str, output_format: str = "csv") -> dict[str, str]:
    """The files of take ``key`` (``rig/take``) under ``out_dir``."""
    rig, take = key.split("/", 1)
    base = os.path.join(out_dir, rig, take)
    return {"fused": f"{base}.{output_format}", "calibration": f"{base}.calibration.json",
            "result": f"{base}.result.json"}


def fingerprint(cameras: dict[str, str]) -> dict[str, list[int]]:
    """``camera -> [size, mtime_ns]`` of each input: a file changed since means its take
    is fused again."""
    out = {}
    for camera, path in sorted(cameras.items()):
        try:
            stat = os.stat(path)
            out[camera] = [stat.st_size, stat.st_mtime_ns]
        except OSError:
            out[camera] = [-1, -1]
    return out


def read_result(path: str) -> dict[str, Any] | None:
    """A take's result file, or None when there is none (or it cannot be read)."""
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _write_json(path: str, data: dict) -> None:
    from ..io.atomic import atomic_write_text

    os.makedirs(os.path.dirname(path), exist_ok=True)
    atomic_write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def _one_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    text = text[0] if text else ""
    if isinstance(error, InputError):
        return text
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


# ----- calibrate a rig --------------------------------------------------------------------

def _calibration_set(takes: list[dict]) -> tuple[list[str], list[dict]]:
    """The cameras to calibrate together and the takes that have them: of the camera sets
    the takes have (two cameras or more), the one that covers the most camera views
    (cameras × takes that have them all), so one take with an extra camera does not leave
    a thousand without one out."""
    sets = {tuple(sorted(take["cameras"])) for take in takes if len(take["cameras"]) >= 2}
    if not sets:
        return [], []

    def having(cameras):
        return [t for t in takes if set(cameras) <= set(t["cameras"])]

    best = max(sorted(sets), key=lambda s: (len(s) * len(having(s)), len(s)))
    return list(best), having(best)


def spread_order(n: int) -> list[int]:
    """``range(n)`` in an order that covers it evenly at every length: the first and the
    last, then the middle, then the quarters, and so on."""
    order, seen, count = [], set(), 1
    while len(order) < n:
        count = min(count, n)
        for i in np.round(np.linspace(0, n - 1, count)).astype(int).tolist():
            if i not in seen:
                seen.add(i)
                order.append(i)
        count = 2 if count == 1 else 2 * count - 1  # 1, 2, 3, 5, 9, ...: halving the gaps
    return order


def rig_result(rig: str, **changes) -> dict:
    """A rig's calibration result (see :func:`calibrate_rig`), ``changes`` on top of the
    defaults of a rig with nothing to calibrate."""
    return {"rig": rig, "status": "none", "path": None, "error": None, "cameras": [],
            "takes": 0, "seconds": 0.0, "verdict": None, **changes}


def take_row(take: dict, **changes) -> dict:
    """A take's summary row (``state.SUMMARY_COLUMNS``), ``changes`` on top of the row of a
    take that failed before it got anywhere."""
    return {"rig": take["rig"], "take": take["name"], "status": "failed",
            "cameras": " ".join(sorted(take["cameras"])), "frames": 0, "people": 0,
            "residual_mm": "", "worst_residual_mm": None, "verdict": "failed",
            "calibration": "", "seconds": 0.0, "output": "", "error": "", **changes}


def calibrate_rig(rig: str, takes: list[dict], out_dir: str, settings: dict) -> dict:
    """Task: calibrate rig ``rig`` from its takes together (``skelfuse calibrate --takes``)
    and write ``RIG/calibration.json``; reuse that file when a batch with the same settings
    wrote it before.

    ``takes`` are ``{"name", "cameras": {camera: path}}``. The takes with the cameras that
    cover the most views calibrate: spread over the rig (:func:`spread_order`), as many as
    make ``settings["sample"]`` seconds (0: all of them); a take that cannot be read is
    left out (its own fusion reports it).

    Returns ``{"rig", "status", "path", "error", "cameras", "takes", "seconds", "verdict"}``,
    ``status`` one of ``calibrated``, ``reused``, ``given`` (``--calibration``: nothing to
    do), ``none`` (no take has two cameras: nothing to calibrate) and ``failed`` (``error``
    says why); never raises for bad data.
    """
    from ..calibrate.rig import calibrate
    from ..io.calibration import read_calibration, write_calibration
    from ..io.source import open_recording

    started = time.perf_counter()
    path = rig_calibration_path(out_dir, rig)
    result = rig_result(rig)
    if settings.get("calibration"):
        return {**result, "status": "given", "path": settings["calibration"]}
    cameras, having = _calibration_set(takes)
    if not cameras:
        return result
    result["cameras"] = cameras
    if os.path.exists(path):
        try:
            previous = read_calibration(path)
            if previous.extra.get("batch", {}).get("settings") == settings["calibration_key"]:
                quality = previous.extra.get("quality", {})
                return {**result, "status": "reused", "path": path,
                        "takes": len(previous.extra["batch"].get("takes", [])),
                        "verdict": quality.get("verdict")}
        except InputError:
            pass  # calibrated again below
    budget = settings.get("sample", SAMPLE_SECONDS)
    loaded, seconds, skipped = {}, 0.0, 0
    for index in spread_order(len(having)):
        if budget and seconds >= budget:
            break
        take = having[index]
        try:
            inputs = [f"{camera}={take['cameras'][camera]}" for camera in cameras]
            source = open_recording(inputs, max_range=settings["max_range"],
                                    out_of_range=settings["out_of_range"])
            loaded[index] = (take["name"], source.load())
            seconds += source.duration()
        except InputError:
            skipped += 1
    names = [loaded[i][0] for i in sorted(loaded)]
    recordings = [loaded[i][1] for i in sorted(loaded)]
    try:
        if not recordings:
            raise InputError(f"none of the {skipped} takes with cameras "
                             f"{', '.join(cameras)} could be read")
        calibration = calibrate(recordings)
    except Exception as error:  # bad data or not: the rig's takes are told, not the batch
        return {**result, "status": "failed", "error": _one_line(error),
                "seconds": round(time.perf_counter() - started, 2)}
    calibration.extra["batch"] = {"rig": rig, "takes": names, "unreadable": skipped,
                                  "settings": settings["calibration_key"]}
    os.makedirs(os.path.dirname(path), exist_ok=True)
    write_calibration(calibration, path)
    return {**result, "status": "calibrated", "path": path, "takes": len(names),
            "seconds": round(time.perf_counter() - started, 2),
            "verdict": calibration.extra["quality"]["verdict"]}


# ----- fuse a take ------------------------------------------------------------------------

def _take_calibration(take: dict, rig: dict, recording, settings: dict):
    """The calibration take ``take`` is fused with, and where it came from: the rig's poses
    with this take's clock offsets (from the rig's calibration when the take was one of its
    takes, else found now: :func:`~skelfuse.calibrate.rig.retime`), the calibration the user
    gave, or, for a single camera the rig's calibration lacks, its own frame."""
    from ..calibrate.rig import retime
    from ..io.calibration import read_calibration
    from ..model.calibration import Calibration, CameraCalibration

    names = recording.camera_names
    if settings.get("calibration"):
        given = read_calibration(settings["calibration"])
        for name in names:
            given.camera(name, settings["calibration"])
        return given, "given"
    rig_cal = read_calibration(rig["path"]) if rig.get("path") else None
    known = rig_cal is not None and all(name in rig_cal.cameras for name in names)
    if len(names) == 1 and not known:
        world = {names[0]: CameraCalibration(np.eye(4), 0.0, {"reference": True})}
        return Calibration(world, extra={"method": "one camera: its frame is the world",
                                         "reference": names[0]}), "own frame"
    if rig_cal is None:
        why = rig.get("error") or "no take of it has two cameras"
        raise InputError(f"rig {rig['rig']} has no calibration ({why}), and this take has "
                         f"{len(names)} cameras")
    if not known:
        missing = [n for n in names if n not in rig_cal.cameras]
        raise InputError(f"camera {missing[0]} is not in rig {rig['rig']}'s calibration (it "
                         f"calibrated {', '.join(rig_cal.cameras)}, from the takes that had "
                         "them all)")
    batch = rig_cal.extra.get("batch", {})
    entries = dict(zip(batch.get("takes", []), rig_cal.extra.get("takes", []), strict=False))
    entry = entries.get(take["name"])
    if entry is not None and entry.get("used", True):
        offsets, source = entry["time_offsets"], "rig"
    elif len(names) == 1:
        offsets, source = {names[0]: 0.0}, "rig"
    else:
        offsets, source = retime(recording, rig_cal), "rig, re-timed"
    cameras = {name: CameraCalibration(rig_cal.cameras[name].world_from_camera,
                                       float(offsets.get(name, 0.0)),
                                       dict(rig_cal.cameras[name].extra))
               for name in names}
    extra = {key: value for key, value in rig_cal.extra.items()
             if key not in ("takes", "batch", "path")}
    extra["batch"] = {"rig": rig["rig"], "take": take["name"], "clock offsets": source}
    return Calibration(cameras, rig_cal.floor_normal, rig_cal.floor_d, extra), source


def camera_residuals(recording, calibration, fused) -> dict[str, float | None]:
    """Each camera's agreement with the fused people: the median, over its frames and
    bodies with :data:`MIN_JOINTS` tracked joints or more, of the median distance (mm) of
    those joints from the nearest fused person's same joints, in the world frame, at the
    fused tick nearest the frame (within half a tick). Left and right may be swapped (a
    camera that sees the back), so the smaller of the straight and the mirrored distance
    counts. None for a camera with no such frame."""
    from ..model.recording import STATE_TRACKED
    from ..model.skeletons import joint_mapping, map_joints

    times = fused.timestamps
    if times.size == 0:
        return {name: None for name in recording.camera_names}
    period = float(np.median(np.diff(times))) if times.size > 1 else 1 / 30
    out: dict[str, float | None] = {}
    for name, stream in recording.cameras.items():
        cam = calibration.camera(name)
        at = stream.timestamps + cam.time_offset  # world clock
        after = np.clip(np.searchsorted(times, at), 0, times.size - 1)
        before = np.clip(after - 1, 0, times.size - 1)
        k = np.where(np.abs(times[before] - at) <= np.abs(times[after] - at), before, after)
        near = np.abs(times[k] - at) <= period / 2
        world = cam.world_from_camera
        # the camera's joints on the fused skeleton (the same one unless the rig mixes kinds)
        positions, states = map_joints(stream.positions, stream.states,
                                       joint_mapping(stream.skeleton, fused.skeleton))
        points = positions @ world[:3, :3].T + world[:3, 3]  # (T, B, J, 3)
        tracked = (states == STATE_TRACKED) & np.isfinite(points).all(axis=-1)
        best = np.full(tracked.shape[:2], np.inf)  # (T, B)
        for start in range(0, len(k), RESIDUAL_FRAMES):  # bounded memory on long takes
            rows = slice(start, start + RESIDUAL_FRAMES)
            best[rows] = _nearest_person(points[rows], tracked[rows], fused.positions[k[rows]],
                                         fused.skeleton.mirror)
        enough = (tracked.sum(axis=-1) >= MIN_JOINTS) & near[:, None] & np.isfinite(best)
        out[name] = round(1000 * float(np.median(best[enough])), 1) if enough.any() else None
    return out


def _nearest_person(points: np.ndarray, tracked: np.ndarray, people: np.ndarray,
                    mirror: np.ndarray) -> np.ndarray:
    """``(T, B)`` metres: each body's median joint distance from the nearest of ``people``
    ``(T, P, J, 3)``, straight or mirrored, over its ``tracked`` joints; inf for none."""
    import warnings

    best = np.full(tracked.shape[:2], np.inf)
    for order in (slice(None), mirror):
        d = np.linalg.norm(points[:, :, None, order] - people[:, None], axis=-1)
        d = np.where(tracked[:, :, None, order], d, np.nan)  # (T, B, P, J)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a body far from everyone
            median = np.nanmedian(d, axis=-1)  # (T, B, P)
        if median.shape[-1]:
            best = np.minimum(best, np.where(np.isnan(median), np.inf, median).min(-1))
    return best


def verdict(residuals: dict[str, float | None]) -> str:
    """``good``, ``fair`` or ``poor`` by the worst camera's residual (:data:`GOOD_MM`,
    :data:`FAIR_MM`); ``single camera`` with one camera; ``no overlap`` when no camera's
    bodies meet the fused people."""
    values = [v for v in residuals.values() if v is not None]
    if len(residuals) == 1:
        return "single camera"
    if not values:
        return "no overlap"
    worst = max(values)
    return "good" if worst <= GOOD_MM else "fair" if worst <= FAIR_MM else "poor"


def fuse_take(take: dict, rig: dict, out_dir: str, settings: dict) -> dict:
    """Task: fuse take ``take`` (``{"key", "rig", "name", "cameras": {camera: path}}``) of rig
    ``rig`` (:func:`calibrate_rig`'s result) and write its outputs (:func:`take_outputs`),
    the result file last. Returns the take's summary row; never raises for a bad take: its
    row says ``failed`` and why (a traceback too, in the result file, for an unexpected
    error), and what an earlier run wrote for it is removed, so no stale output stays."""
    from ..fusion.config_file import config_from_toml
    from ..io.calibration import write_calibration
    from ..io.source import open_recording
    from ..pipeline.offline import fuse_files
    from ..sinks import CsvSink, MemorySink, SkfSink, TeeSink

    started = time.perf_counter()
    paths = take_outputs(out_dir, take["key"], settings["format"])
    row = take_row(take)
    detail: dict[str, Any] = {}
    try:
        os.makedirs(os.path.dirname(paths["result"]), exist_ok=True)
        source = open_recording([f"{c}={p}" for c, p in sorted(take["cameras"].items())],
                                max_range=settings["max_range"],
                                out_of_range=settings["out_of_range"])
        recording = source.load()
        calibration, where = _take_calibration(take, rig, recording, settings)
        config = config_from_toml(settings["config"])
        memory = MemorySink()
        if settings["format"] == "skf":
            target = SkfSink(paths["fused"], calibration, {"take": take["key"]})
        else:
            target = CsvSink(paths["fused"])
        fused = fuse_files(source, TeeSink(target, memory), calibration=calibration,
                           config=config)
        write_calibration(calibration, paths["calibration"])
        residuals = camera_residuals(recording, calibration, memory.sequence())
        values = [v for v in residuals.values() if v is not None]
        row.update({
            "status": "ok", "frames": fused.ticks, "people": fused.people,
            "residual_mm": " ".join(f"{c}={'-' if v is None else v}"
                                    for c, v in residuals.items()),
            "worst_residual_mm": max(values) if values else None,
            "verdict": verdict(residuals), "calibration": where,
            "output": os.path.relpath(paths["fused"], out_dir), "error": ""})
    except Exception as error:  # a bad take never stops the batch: it is reported
        row["error"] = _one_line(error)
        if not isinstance(error, InputError):
            detail["traceback"] = traceback.format_exc()
        for key in ("fused", "calibration"):
            if os.path.exists(paths[key]):
                os.remove(paths[key])
    row["seconds"] = round(time.perf_counter() - started, 3)
    _write_json(paths["result"], {"row": row, "inputs": fingerprint(take["cameras"]),
                                  "settings": settings["key"], **detail})
    return row
