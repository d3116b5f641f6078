"""The output tick grid: where the ticks of a session lie on the world clock.

Ticks are ``start + period * k`` for ``k = 0, 1, ...``: ``start`` is the earliest frame of
any camera on the world clock (its own time plus the calibration's ``time_offset``), and the
grid runs to the latest frame, rounded to the nearest tick. Offline (:func:`tick_grid`) and
live (:class:`~skelfuse.sync.synchroniser.Synchroniser`) build their ticks with the same two
functions, :func:`tick_count` and :func:`grid_ticks`, so both put every tick at the same
float64 seconds, to the last bit.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InputError
from ..model.recording import NOMINAL_RATE_HZ
from .match import median_period

__all__ = ["grid_period", "grid_ticks", "tick_count", "tick_grid"]


def grid_period(streams: Sequence, rate: float) -> float:
    """Seconds between output ticks: ``1 / rate``, or for ``rate`` 0 the fastest camera's
    median frame period (:func:`~skelfuse.sync.match.median_period` of each stream's
    ``(T,)`` timestamps, seconds)."""
    return 1.0 / rate if rate else min(median_period(s.timestamps) for s in streams)


def tick_count(start: float, end: float, period: float) -> int:
    """How many ticks, ``period`` seconds apart from ``start``, cover frames up to ``end``
    (both seconds, world clock): the last tick is the one nearest to ``end``, half way
    rounding up, so the final frame always has a tick within half a period."""
    return int(np.floor((end - start) / period + 0.5)) + 1


def grid_ticks(start: float, period: float, first: int, stop: int) -> np.ndarray:
    """``(stop - first,)`` float64 seconds, world clock: ticks ``first`` to ``stop``
    (exclusive) of the grid. Tick ``k`` is always the same number, whichever range it is
    computed in: ``start + period * k``, never a running sum (which would drift)."""
    return start + period * np.arange(first, stop)


def tick_grid(streams: Sequence, offsets: Sequence[float], rate: float) -> np.ndarray:
    """``(K,)`` output ticks, seconds on the world clock, covering every camera.

    ``streams`` are camera streams or :class:`~skelfuse.io.source.StreamSource` objects
    (only their timestamps are used); ``offsets`` their clock offsets (s); ``rate`` the
    output rate in Hz, 0 for the fastest camera's.
    """
    if all(s.timestamps_nominal for s in streams) and not any(offsets):
        # synchronised files without timestamps: output frame k is input frame k (offline
        # only: a live camera always stamps its frames)
        return np.arange(max(s.n_frames for s in streams)) / NOMINAL_RATE_HZ
    period = grid_period(streams, rate)
    start = min(s.timestamps[0] + o for s, o in zip(streams, offsets, strict=True))
    end = max(s.timestamps[-1] + o for s, o in zip(streams, offsets, strict=True))
    count = tick_count(start, end, period)
    frames = sum(s.n_frames for s in streams)
    if count > 4 * frames + 1000:
        raise InputError(
            f"the cameras' clocks, after their time_offset, span {end - start:.0f} s but hold "
            f"only {frames} frames: check the calibration's time_offset values")
    return grid_ticks(start, period, 0, count)
