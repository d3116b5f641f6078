"""What a recording holds, and whether several cameras look synchronised (``skelfuse info``)."""

from __future__ import annotations

from itertools import combinations
from typing import Any

import numpy as np

from ..io.registry import format_title
from ..model.recording import CameraStream, Recording

__all__ = ["describe_camera", "describe_recording", "format_report", "sync_report"]


def describe_camera(stream: CameraStream) -> dict[str, Any]:
    """Facts about one camera stream, as a JSON-serialisable dict."""
    bodies = stream.bodies_per_frame()
    ids = stream.body_ids[stream.present]
    out: dict[str, Any] = {
        "name": stream.name,
        "path": stream.metadata.get("path"),
        "format": stream.source_format,
        "skeleton": stream.skeleton.name,
        "joints": stream.n_joints,
        "frames": stream.n_frames,
        "duration_s": stream.duration(),
        "rate_hz": stream.rate(),
        "timestamps_nominal": stream.timestamps_nominal,
        "start_s": float(stream.timestamps[0]) if stream.n_frames else None,
        "bodies_per_frame": {
            "min": int(bodies.min()) if bodies.size else 0,
            "max": int(bodies.max()) if bodies.size else 0,
            "mean": float(bodies.mean()) if bodies.size else 0.0,
            "histogram": {int(k): int(v) for k, v in zip(*np.unique(bodies, return_counts=True),
                                                          strict=True)},
        },
        "distinct_body_ids": int(np.unique(ids).size),
        "joint_states": stream.state_shares(),
        "has_positions": stream.has_positions,
        "has_orientations": stream.orientations is not None,
    }
    if stream.n_frames > 1 and not stream.timestamps_nominal:
        steps = np.diff(stream.timestamps)
        period = np.median(steps)
        out["frame_period_us"] = {
            "median": float(period * 1e6),
            "min": float(steps.min() * 1e6),
            "max": float(steps.max() * 1e6),
        }
        out["dropped_frames"] = int(np.round(steps / period - 1).clip(0).sum())
    return out


def sync_report(recording: Recording) -> list[dict[str, Any]]:
    """For every pair of cameras: do they look synchronised, and why (not)?

    Cameras without timestamps (NTU, Northwestern-UCLA) are synchronised when their frame
    counts agree, since their frame k is taken as one instant. Timestamped cameras are
    synchronised when they run at the same rate (within 1 %) over overlapping times and each
    frame of one has a frame of the other within a tenth of a period (hardware sync); one may
    have started a few frames earlier.
    """
    pairs = []
    for a, b in combinations(recording.streams(), 2):
        entry: dict[str, Any] = {"cameras": [a.name, b.name]}
        if a.timestamps_nominal or b.timestamps_nominal:
            same = a.n_frames == b.n_frames
            entry["synchronised"] = same
            entry["reason"] = (
                f"same frame count ({a.n_frames}): frame k of one pairs with frame k of the other"
                if same
                else f"frame counts differ ({a.n_frames} vs {b.n_frames}) and there are no "
                "timestamps: the views were cut separately and need a time offset"
            )
        else:
            entry.update(_timestamp_sync(a, b))
        pairs.append(entry)
    return pairs


def _timestamp_sync(a: CameraStream, b: CameraStream) -> dict[str, Any]:
    """Judge two timestamped cameras: one clock, same rate, frames that pair up?"""
    rate_a, rate_b = a.rate(), b.rate()
    period = 1.0 / max(rate_a, rate_b)
    start = float(b.timestamps[0] - a.timestamps[0])
    out: dict[str, Any] = {"start_difference_ms": start * 1e3}
    if abs(rate_a - rate_b) > 0.01 * max(rate_a, rate_b):
        return {**out, "synchronised": False,
                "reason": f"rates differ ({rate_a:.2f} vs {rate_b:.2f} Hz)"}
    overlap = min(a.timestamps[-1], b.timestamps[-1]) - max(a.timestamps[0], b.timestamps[0])
    shorter = min(a.timestamps[-1] - a.timestamps[0], b.timestamps[-1] - b.timestamps[0])
    if overlap < 0.5 * shorter:
        return {**out, "synchronised": False,
                "reason": f"their timestamps overlap little (starts {start:+.3f} s apart): "
                "different clocks or cut at different times; they need a time offset"}
    # distance from each frame of a to the nearest frame of b, where both run
    inside = (a.timestamps >= b.timestamps[0]) & (a.timestamps <= b.timestamps[-1])
    times = a.timestamps[inside]
    k = np.clip(np.searchsorted(b.timestamps, times), 1, b.n_frames - 1)
    nearest = np.minimum(np.abs(times - b.timestamps[k - 1]), np.abs(times - b.timestamps[k]))
    phase = float(np.median(nearest))
    out["phase_ms"] = phase * 1e3
    lead = round(start / period)
    lead_text = "" if lead == 0 else (
        f"; {b.name if lead < 0 else a.name} starts {abs(lead)} frame(s) earlier")
    if phase <= 0.1 * period:
        return {**out, "synchronised": True,
                "reason": f"same rate ({rate_a:.2f} Hz), frames pair within "
                f"{phase * 1e3:.1f} ms (median){lead_text}"}
    return {**out, "synchronised": False,
            "reason": f"same rate ({rate_a:.2f} Hz) but frames are {phase * 1e3:.1f} ms out of "
            "phase: not hardware-synchronised; fusion pairs the nearest frames"}


def describe_recording(recording: Recording) -> dict[str, Any]:
    """Facts about every camera, the pairwise sync report, and calibration/truth presence."""
    return {
        "cameras": [describe_camera(s) for s in recording.streams()],
        "sync": sync_report(recording),
        "calibration": None if recording.calibration is None
        else sorted(recording.calibration.cameras),
        "truth": None if recording.truth is None else {
            "frames": int(recording.truth.timestamps.shape[0]),
            "persons": int(recording.truth.person_ids.shape[0]),
            "skeleton": recording.truth.skeleton.name,
            # a recording of fused people (skelfuse batch --format skf) holds them as poses
            "fused": recording.metadata.get("poses") == "fused",
        },
    }


def format_report(report: dict[str, Any]) -> str:
    """The human-readable form of :func:`describe_recording`'s result."""
    out = []
    for cam in report["cameras"]:
        out.append(f"{cam['name']}  ({cam['path']})" if cam["path"] else cam["name"])
        out.append(f"  format    {format_title(cam['format'])}")
        out.append(f"  skeleton  {cam['skeleton']} ({cam['joints']} joints)")
        clock = "no timestamps: 30 Hz assumed" if cam["timestamps_nominal"] else "timestamped"
        rate = cam["rate_hz"]
        rate_text = "one frame" if rate != rate else f"{rate:.2f} Hz"
        out.append(f"  frames    {cam['frames']}, {cam['duration_s']:.2f} s at {rate_text} "
                   f"({clock})")
        if "frame_period_us" in cam:
            p = cam["frame_period_us"]
            out.append(f"  period    median {p['median']:.0f} µs (min {p['min']:.0f}, "
                       f"max {p['max']:.0f}); about {cam['dropped_frames']} dropped frames")
        b = cam["bodies_per_frame"]
        hist = ", ".join(f"{n} in {k} frames" for n, k in b["histogram"].items())
        out.append(f"  bodies    {b['mean']:.2f} per frame ({hist}); "
                   f"{cam['distinct_body_ids']} distinct body ids")
        if cam["has_positions"]:
            s = cam["joint_states"]
            out.append(f"  joints    {100 * s['tracked']:.1f} % tracked, "
                       f"{100 * s['inferred']:.1f} % inferred, "
                       f"{100 * s['not_tracked']:.1f} % not tracked")
        else:
            out.append("  joints    orientations only, no positions")
    if report["sync"]:
        out.append("synchronisation")
        for pair in report["sync"]:
            verdict = "synchronised" if pair["synchronised"] else "NOT synchronised"
            out.append(f"  {pair['cameras'][0]} / {pair['cameras'][1]}: {verdict}: "
                       f"{pair['reason']}")
    if report["calibration"]:
        out.append(f"calibration for {', '.join(report['calibration'])}")
    if report["truth"]:
        t = report["truth"]
        what = "fused people" if t.get("fused") else "ground truth"
        out.append(f"{what}: {t['frames']} frames, {t['persons']} person(s), "
                   f"{t['skeleton']}")
    return "\n".join(out)
