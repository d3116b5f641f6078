"""How good a calibration is, in numbers a user can act on.

Residuals are distances (mm) between what two cameras report for the same joint at the same
moment once both are in the world frame: per camera against the consensus of the others, per
pair against each other, each as median and 95th percentile, also per joint group. The
verdict weighs the residuals and how many frames support each camera; the advice says what to
do in front of the cameras when the verdict is not good.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..model.skeletons import JOINT_GROUPS, SkeletonDefinition
from .refine import Refined

__all__ = ["assess", "format_report"]

#: A camera supported by fewer ticks than this (seconds of shared view) is poorly calibrated.
GOOD_SECONDS, FAIR_SECONDS = 10.0, 3.0
#: Pair residual medians (mm) for a good and a fair verdict: two depth-camera trackers agree
#: to about 20-35 mm on a well-calibrated rig; more means a pose error or bad sync.
GOOD_MM, FAIR_MM = 60.0, 90.0


def _stats(distances: np.ndarray) -> dict[str, float]:
    d = distances[np.isfinite(distances)]
    if not d.size:
        return {"median_mm": None, "p95_mm": None}
    return {"median_mm": round(1000 * float(np.median(d)), 1),
            "p95_mm": round(1000 * float(np.percentile(d, 95)), 1)}


def _by_group(distances: np.ndarray, groups: np.ndarray) -> dict[str, float | None]:
    out = {}
    for group in JOINT_GROUPS:
        d = distances[..., groups == group]
        d = d[np.isfinite(d)]
        out[group] = round(1000 * float(np.median(d)), 1) if d.size else None
    return out


def assess(refined: Refined, names: list[str], skeleton: SkeletonDefinition, period: float
           ) -> dict[str, Any]:
    """The quality report: per camera and per pair residuals, frames used, verdict, advice."""
    groups = np.array(skeleton.groups)
    world = refined.world
    cams = len(names)
    cameras: dict[str, Any] = {}
    for c, name in enumerate(names):
        others = refined.consensus(leave_out=c)
        d = np.linalg.norm(world[c] - others, axis=-1)  # (K, J)
        ticks = int((np.isfinite(d).sum(axis=1) >= 8).sum())
        crossed = refined.crossed[c][np.isfinite(d).any(axis=1)]
        cameras[name] = {**_stats(d), "groups_median_mm": _by_group(d, groups),
                         "frames_used": ticks,
                         "mirrored_share": round(float(crossed.mean()), 3) if crossed.size else 0.0}
    pairs: dict[str, Any] = {}
    for a in range(cams):
        for b in range(a + 1, cams):
            d = np.linalg.norm(world[a] - world[b], axis=-1)
            ticks = int((np.isfinite(d).sum(axis=1) >= 8).sum())
            pairs[f"{names[a]}-{names[b]}"] = {**_stats(d), "frames_shared": ticks,
                                               "groups_median_mm": _by_group(d, groups)}
    advice: list[str] = []
    verdict = 2  # good
    for name, entry in cameras.items():
        seconds = entry["frames_used"] * period
        if seconds < FAIR_SECONDS:
            verdict = min(verdict, 0)
        elif seconds < GOOD_SECONDS:
            verdict = min(verdict, 1)
        if seconds < GOOD_SECONDS:
            partner = max((p for p in pairs if name in p.split("-")),
                          key=lambda p: pairs[p]["frames_shared"], default=None)
            other = [n for n in (partner or "").split("-") if n != name]
            where = f"{name} and {other[0]}" if other else name
            advice.append(f"camera {name} shares only {seconds:.1f} s of view with the others: "
                          f"walk where cameras {where} both see you, for 30 s or more")
    for pair, entry in pairs.items():
        median = entry["median_mm"]
        if median is None or entry["frames_shared"] * period < FAIR_SECONDS:
            continue
        if median > FAIR_MM:
            verdict = min(verdict, 0)
        elif median > GOOD_MM:
            verdict = min(verdict, 1)
        if median > GOOD_MM:
            a, b = pair.split("-", 1)
            advice.append(f"cameras {a} and {b} disagree by {median:.0f} mm (median): check "
                          "that neither camera moved during the recording, and walk slowly "
                          "where both see you, turning to face each in turn")
    if not advice and verdict < 2:
        advice.append("record longer, moving around the whole area the cameras share")
    return {"verdict": ("poor", "fair", "good")[verdict], "advice": advice,
            "cameras": cameras, "pairs": pairs}


def format_report(quality: dict[str, Any], offsets: dict[str, float] | None = None) -> str:
    """The report as the lines ``skelfuse calibrate`` prints."""
    lines = [f"  {'camera':24s} {'median mm':>10s} {'p95 mm':>8s} {'frames':>7s} "
             f"{'mirrored':>9s} {'clock s':>9s}"]
    for name, entry in quality["cameras"].items():
        offset = "" if offsets is None else f"{offsets.get(name, 0.0):+9.3f}"
        lines.append(f"  {name:24s} {_mm(entry['median_mm']):>10s} {_mm(entry['p95_mm']):>8s} "
                     f"{entry['frames_used']:7d} {100 * entry['mirrored_share']:8.0f}% "
                     f"{offset}")
    for pair, entry in quality["pairs"].items():
        lines.append(f"  pair {pair:19s} {_mm(entry['median_mm']):>10s} "
                     f"{_mm(entry['p95_mm']):>8s} {entry['frames_shared']:7d}")
    lines.append(f"verdict: {quality['verdict']}")
    lines.extend(f"advice: {text}" for text in quality["advice"])
    return "\n".join(lines)


def _mm(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"
