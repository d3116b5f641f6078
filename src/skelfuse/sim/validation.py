"""How two cameras that watch one person disagree: the yardstick the sensor model is fitted to.

:func:`pair_disagreement` pairs the frames of two cameras by time, aligns one camera to the
other with a robust rigid fit on the joints both track, and describes what is left: the
median distance, its split into a static part and a time-varying part, the time correlation
of the latter, the share of gross errors, per joint group. The same function runs on the
real Azure Kinect pair in ``../shared/data`` and on simulated rigs
(``benchmarks/sim_vs_real.py``), so the two can be compared number for number.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..model.geometry import apply, robust_rigid_fit
from ..model.recording import STATE_TRACKED, CameraStream
from ..sync.match import match_frames

__all__ = ["pair_disagreement", "stream_jitter"]


def _autocorrelation(values: np.ndarray, lag: int) -> float:
    a, b = values[lag:], values[:-lag]
    ok = np.isfinite(a).all(axis=-1) & np.isfinite(b).all(axis=-1)
    x, y = np.clip(a[ok], -0.1, 0.1).ravel(), np.clip(b[ok], -0.1, 0.1).ravel()
    return float(np.corrcoef(x, y)[0, 1]) if x.size > 10 else float("nan")


def pair_disagreement(
    a: CameraStream, b: CameraStream, *, offset_a: float = 0.0, offset_b: float = 0.0,
    body: int = 0,
) -> dict[str, Any]:
    """Statistics of camera ``b`` against camera ``a`` after the best rigid alignment.

    Frames pair by time (each camera's ``offset`` added, nearest frame within half a period).
    Body slot ``body`` of each camera is used, joints both report tracked. Distances in mm.

    Returns
    -------
    dict with ``median_mm`` (the headline: median distance between the two cameras' reports
    of a joint), ``p90_mm``, ``static_mm`` (median size of each joint's mean offset),
    ``varying_mm`` (median size of what changes over time), ``lag1``/``lag10`` (time
    correlation of that part at 1 and 10 frames), ``over_100mm`` (share of gross errors),
    ``by_group_mm`` and ``b_from_a`` (the fitted 4×4, b's frame to a's).
    """
    ticks = a.timestamps + offset_a
    k = match_frames(b.timestamps, ticks, time_offset=offset_b)
    ok = k >= 0
    pa = a.positions[ok, body]
    pb = b.positions[k[ok], body]
    both = (a.states[ok, body] == STATE_TRACKED) & (b.states[k[ok], body] == STATE_TRACKED)
    both &= np.isfinite(pa).all(axis=-1) & np.isfinite(pb).all(axis=-1)
    fit = robust_rigid_fit(pb[both], pa[both])
    difference = apply(fit.target_from_source, pb) - pa
    difference[~both] = np.nan
    distance = np.linalg.norm(difference, axis=-1)
    static = np.nanmedian(difference, axis=0)
    varying = difference - static
    groups = a.skeleton.groups
    by_group = {}
    for group in dict.fromkeys(groups):
        columns = [j for j, g in enumerate(groups) if g == group]
        values = distance[:, columns][both[:, columns]]
        if values.size:
            by_group[group] = float(1000 * np.median(values))
    return {
        "frames": int(ok.sum()),
        "median_mm": float(1000 * np.nanmedian(distance)),
        "p90_mm": float(1000 * np.nanpercentile(distance, 90)),
        "static_mm": float(1000 * np.nanmedian(np.linalg.norm(static, axis=-1))),
        "varying_mm": float(1000 * np.nanmedian(np.linalg.norm(varying, axis=-1))),
        "lag1": _autocorrelation(varying, 1),
        "lag10": _autocorrelation(varying, 10),
        "over_100mm": float(np.nanmean(distance[both] > 0.1)),
        "by_group_mm": by_group,
        "b_from_a": np.linalg.inv(fit.target_from_source).tolist(),
    }


def stream_jitter(stream: CameraStream, joints: list[int] | None = None) -> float:
    """Median size of the second difference of tracked joints, mm (motion included)."""
    p = stream.positions[:, :, joints] if joints is not None else stream.positions
    s = stream.states[:, :, joints] if joints is not None else stream.states
    second = p[2:] - 2 * p[1:-1] + p[:-2]
    tracked = (s[2:] == 2) & (s[1:-1] == 2) & (s[:-2] == 2)
    values = np.linalg.norm(second, axis=-1)[tracked]
    return float(1000 * np.median(values)) if values.size else float("nan")
