"""The sync stage: which frame of a camera stands for each output tick.

Pure functions on arrays. A camera's timestamps are on its own clock; ``time_offset`` (seconds,
from the calibration, INTERFACES.md) is added to put them on the world clock, where the output
ticks live. Each tick takes the camera frame nearest to it in time, or none (``-1``) when the
nearest is further than a tolerance away, so a dropped frame leaves its tick empty instead of
repeating a neighbour, and a camera that died contributes nothing rather than stale frames.

:func:`match_frames` is *the* rule: offline (:func:`~skelfuse.sync.framesets.frames_for_ticks`,
a chunk of ticks against a whole stream) and live
(:class:`~skelfuse.sync.synchroniser.Synchroniser`, the ticks that are due against the frames
it holds) both call it, so they cannot choose different frames.
"""

from __future__ import annotations

import numpy as np

from ..model.recording import NOMINAL_RATE_HZ

__all__ = ["NO_FRAME", "default_tolerance", "match_frames", "median_period", "take_frames"]

#: Frame index meaning "no frame within the tolerance".
NO_FRAME = -1


def median_period(times: np.ndarray) -> float:
    """Median step of ``(T,)`` timestamps in seconds; ``1 / 30`` s for fewer than two frames.

    The median, not the mean, so dropped frames and jitter barely move it.
    """
    times = np.asarray(times, dtype=np.float64)
    if times.shape[0] < 2:
        return 1.0 / NOMINAL_RATE_HZ
    return float(np.median(np.diff(times)))


def default_tolerance(times: np.ndarray) -> float:
    """Seconds: half the median period of a camera's ``(T,)`` timestamps (seconds), the
    matching tolerance of :func:`match_frames` unless one is given. Half a period is the
    widest that never lets one frame stand for the tick of a dropped neighbour."""
    return 0.5 * median_period(times)


def match_frames(
    camera_times: np.ndarray,
    tick_times: np.ndarray,
    time_offset: float = 0.0,
    tolerance: float | None = None,
) -> np.ndarray:
    """For each tick, the index of the camera frame nearest in time, or ``-1``.

    Parameters
    ----------
    camera_times:
        ``(T_c,)`` float64 seconds on the camera's own clock, strictly increasing.
    tick_times:
        ``(K,)`` float64 seconds on the world clock, any order.
    time_offset:
        Seconds added to ``camera_times`` to put them on the world clock (the calibration's
        ``time_offset``).
    tolerance:
        Largest distance in seconds between a tick and the frame that stands for it. Default:
        half the camera's median frame period (:func:`default_tolerance`), so every tick of a
        camera running at the tick rate finds its own frame and a dropped frame's tick finds
        none. Ties between two frames go to the earlier one.

    Returns
    -------
    ``(K,)`` intp frame indices into ``camera_times``; ``-1`` where no frame is within
    ``tolerance``.
    """
    camera_times = np.asarray(camera_times, dtype=np.float64)
    tick_times = np.asarray(tick_times, dtype=np.float64)
    if camera_times.ndim != 1:
        raise ValueError(f"camera_times: expected (T,), got {camera_times.shape}")
    if tick_times.ndim != 1:
        raise ValueError(f"tick_times: expected (K,), got {tick_times.shape}")
    if tolerance is None:
        tolerance = default_tolerance(camera_times)
    if tolerance < 0 or not np.isfinite(tolerance):
        raise ValueError(f"tolerance must be a finite number >= 0, got {tolerance!r}")
    out = np.full(tick_times.shape, NO_FRAME, dtype=np.intp)
    if camera_times.size == 0:
        return out
    world = camera_times + time_offset
    after = np.searchsorted(world, tick_times, side="left")  # first frame at or after the tick
    before = np.clip(after - 1, 0, world.size - 1)
    after = np.clip(after, 0, world.size - 1)
    gap_before = np.abs(tick_times - world[before])
    gap_after = np.abs(world[after] - tick_times)
    nearest = np.where(gap_after < gap_before, after, before)
    gap = np.minimum(gap_before, gap_after)
    within = gap <= tolerance  # NaN ticks compare False and stay -1
    out[within] = nearest[within]
    return out


def take_frames(values: np.ndarray, index: np.ndarray, fill: float | int = np.nan) -> np.ndarray:
    """Gather frames ``values[index]`` along the first axis, ``fill`` where ``index`` is -1.

    Parameters
    ----------
    values:
        ``(T, ...)`` any per-frame array (positions ``(T, B, J, 3)`` metres, states
        ``(T, B, J)``, ...).
    index:
        ``(K,)`` frame indices from :func:`match_frames`, ``-1`` for none.
    fill:
        Value of the frames that have none: NaN for positions, 0 (not tracked) for states.

    Returns
    -------
    ``(K, ...)`` array of ``values``' dtype.
    """
    index = np.asarray(index, dtype=np.intp)
    missing = index < 0
    if values.shape[0] == 0:
        return np.full((index.shape[0], *values.shape[1:]), fill, dtype=values.dtype)
    out = values[np.where(missing, 0, index)]
    out[missing] = fill
    return out
