"""What calibration works on: each camera's main person, then every camera on one time grid.

A :class:`Track` is the person a camera tracks best in each frame, in that camera's frame and
on its own clock. :func:`on_grid` samples every track at the same world times (given each
camera's clock offset), interpolating linearly between a camera's frames, so corresponding
points from cameras that do not capture at the same instants still describe the same moment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.recording import STATE_TRACKED, CameraStream
from ..model.skeletons import SkeletonDefinition
from ..sync.match import median_period

__all__ = ["Grid", "Track", "main_track", "on_grid"]


@dataclass
class Track:
    """One camera's best-tracked person.

    Attributes
    ----------
    name:
        Camera name.
    skeleton:
        The camera's skeleton.
    times:
        ``(T,)`` float64 seconds on the camera's clock.
    positions:
        ``(T, J, 3)`` float64 metres, camera frame; NaN where the joint is not tracked
        (inferred joints are left out: calibration wants only what the camera saw).
    nominal:
        The timestamps are frame numbers at a nominal rate (the format has none), so a clock
        offset is a whole number of frames.
    """

    name: str
    skeleton: SkeletonDefinition
    times: np.ndarray
    positions: np.ndarray
    nominal: bool

    @property
    def period(self) -> float:
        return median_period(self.times)


def main_track(stream: CameraStream) -> Track:
    """The body with the most tracked joints in each frame of ``stream``, as a :class:`Track`."""
    tracked = (stream.states == STATE_TRACKED) & np.isfinite(stream.positions).all(axis=-1)
    count = np.where(stream.present, tracked.sum(axis=-1), -1)  # (T, B)
    frames = stream.n_frames
    positions = np.full((frames, stream.n_joints, 3), np.nan)
    if stream.n_bodies:
        slot = np.argmax(count, axis=1)
        rows = np.arange(frames)
        chosen = stream.positions[rows, slot]
        keep = tracked[rows, slot] & (count[rows, slot] > 0)[:, None]
        positions[keep] = chosen[keep]
    return Track(stream.name, stream.skeleton, np.asarray(stream.timestamps, np.float64),
                 positions, bool(stream.timestamps_nominal))


@dataclass
class Grid:
    """Every camera sampled at the same world times.

    Attributes
    ----------
    times:
        ``(K,)`` float64 seconds, world clock.
    positions:
        ``(C, K, J, 3)`` float64 metres, each camera's own frame; NaN where the camera has no
        tracked joint within one frame period of the tick on both sides.
    """

    times: np.ndarray
    positions: np.ndarray

    @property
    def tracked(self) -> np.ndarray:
        """``(C, K, J)`` bool: the joint has a sample."""
        return np.isfinite(self.positions[..., 0])


def sample(track: Track, world_times: np.ndarray, offset: float) -> np.ndarray:
    """``(K, J, 3)`` positions of ``track`` at ``world_times`` (seconds, world clock).

    Linear interpolation between the two camera frames around each time, when both have the
    joint and are at most 1.5 frame periods apart; NaN otherwise.
    """
    local = np.asarray(world_times, np.float64) - offset
    times = track.times
    out = np.full((local.size, track.positions.shape[1], 3), np.nan)
    if times.size < 2:
        return out
    after = np.clip(np.searchsorted(times, local, side="right"), 1, times.size - 1)
    before = after - 1
    span = times[after] - times[before]
    inside = (local >= times[before] - 1e-9) & (local <= times[after] + 1e-9) & (
        span <= 1.5 * track.period)
    w = np.where(span > 0, (local - times[before]) / np.where(span > 0, span, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0)[:, None, None]
    value = (1 - w) * track.positions[before] + w * track.positions[after]
    out[inside] = value[inside]
    return out


def on_grid(tracks: list[Track], offsets: list[float], rate: float | None = None) -> Grid:
    """Sample every track on one world-clock grid at ``rate`` Hz (default: the fastest
    camera's), spanning the time any camera covers."""
    periods = [t.period for t in tracks]
    step = 1.0 / rate if rate else min(periods)
    starts = [t.times[0] + o for t, o in zip(tracks, offsets, strict=True) if t.times.size]
    ends = [t.times[-1] + o for t, o in zip(tracks, offsets, strict=True) if t.times.size]
    if not starts:
        return Grid(np.zeros(0), np.full((len(tracks), 0, 1, 3), np.nan))
    start = min(starts)
    count = int(np.floor((max(ends) - start) / step + 1e-6)) + 1
    times = start + step * np.arange(count)
    positions = np.stack([sample(t, times, o) for t, o in zip(tracks, offsets, strict=True)])
    return Grid(times, positions)
