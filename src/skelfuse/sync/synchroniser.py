"""The incremental synchroniser: camera frames in one at a time, framesets out on a deadline.

Live, each camera's frames arrive on their own, late, sometimes out of order, sometimes not at
all. :class:`Synchroniser` holds them and hands out one *frameset* (camera name -> the frame
that stands for the tick, or None) per output tick, in tick order, each tick once:

- **Ticks** lie on the grid of :mod:`skelfuse.sync.grid`: from the earliest frame's world time
  (camera time plus the calibration's ``time_offset``), one ``period`` apart, computed by the
  same functions as offline.
- **Which frame** stands for a tick is :func:`~skelfuse.sync.match.match_frames` over the
  frames held: the nearest within the camera's tolerance, ties to the earlier. Offline
  (:func:`~skelfuse.sync.framesets.frames_for_ticks`) calls the same function over whole
  streams, so fed the same frames both choose the same ones.
- **When** a tick is handed out: as soon as every live camera has delivered a frame at or past
  it (no later frame of that camera can be nearer, so a healthy rig waits for nobody), and at
  the latest ``deadline`` seconds after the tick's time, whoever is missing (so a slow or dead
  camera never holds the output back longer than that).

A frame that arrives after every tick it could stand for was handed out is *late*: dropped and
counted, never a reason to hand a tick out again. The counters (:class:`SyncCounts`) are what a
status line shows. See ``docs/sync.md`` for the trade-offs.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.frames import CameraFrame
from .grid import grid_ticks, tick_count
from .match import NO_FRAME, default_tolerance, match_frames

__all__ = ["DEADLINE", "DEAD_AFTER", "MAX_FRAMES", "CameraCounts", "Frameset", "SyncCounts",
           "Synchroniser"]

#: Default seconds after a tick's time at which it is handed out whoever is missing: three
#: frames at 30 Hz, room for a camera's network delay plus half a frame of matching tolerance.
DEADLINE = 0.1
#: Default seconds of silence (world clock, since a camera's newest frame) after which a camera
#: no longer holds ticks back until their deadline: it is taken for dead.
DEAD_AFTER = 1.0
#: Default bound on the frames held per camera; a camera flooding past it loses its oldest.
MAX_FRAMES = 256
#: A learned tolerance is half the median step of this many of the camera's latest frames.
LEARN_FRAMES = 300

#: Camera name -> the frame that stands for a tick, or None when the camera has none.
Frameset = dict[str, CameraFrame | None]


@dataclass(frozen=True)
class CameraCounts:
    """What became of one camera's frames so far.

    Attributes
    ----------
    received:
        Frames pushed.
    late:
        Frames that arrived after every tick they could stand for had been handed out.
    backwards:
        Frames more than the deadline older than the camera's newest (its clock was reset).
    duplicate:
        Frames with the time of a frame already held.
    overflow:
        Frames pushed out of a full buffer (the camera sends faster than ticks are taken).
    filled:
        Ticks handed out with a frame of this camera.
    newest:
        World time (seconds) of the camera's newest frame (held or late); None before its
        first.
    """

    received: int
    late: int
    backwards: int
    duplicate: int
    overflow: int
    filled: int
    newest: float | None

    @property
    def dropped(self) -> int:
        """Frames discarded for a reason other than lateness (clock reset, duplicate, flood)."""
        return self.backwards + self.duplicate + self.overflow


@dataclass(frozen=True)
class SyncCounts:
    """Counters of a :class:`Synchroniser`: ticks handed out (``early``: before their
    deadline, because every live camera had delivered past them) and each camera's
    :class:`CameraCounts`, in camera order."""

    ticks: int
    early: int
    cameras: dict[str, CameraCounts]


class _Camera:
    """One camera's held frames (ascending camera time, no two alike) and counters."""

    def __init__(self, name: str, offset: float, tolerance: float | None,
                 fallback: float, spacing: float = 0.0) -> None:
        self.name = name
        self.spacing = spacing
        self.offset = offset
        self.fixed = tolerance
        self.fallback = fallback  # learned tolerance before two frames: half a tick period
        self.times: list[float] = []
        self.frames: list[CameraFrame] = []
        self.recent: deque[float] = deque(maxlen=LEARN_FRAMES)
        self.learned: float | None = None
        self.newest = -math.inf
        self.received = self.late = self.backwards = self.duplicate = 0
        self.overflow = self.filled = 0

    def world(self, time: float) -> float:
        # the same addition as match_frames' camera_times + time_offset, bit for bit
        return time + self.offset

    @property
    def tolerance(self) -> float:
        if self.fixed is not None:
            return self.fixed
        if self.learned is None:
            self.learned = (default_tolerance(np.sort(np.array(self.recent)))
                            if len(self.recent) >= 2 else self.fallback)
        return self.learned

    def insert(self, time: float, frame: CameraFrame, limit: int) -> bool:
        """Hold ``frame``; False (and counted) when a frame of that time is held already."""
        i = bisect_left(self.times, time)
        if i < len(self.times) and self.times[i] == time:
            self.duplicate += 1
            return False
        self.times.insert(i, time)
        self.frames.insert(i, frame)
        if self.fixed is None:
            self.recent.append(time)
            self.learned = None
        if len(self.times) > limit:
            del self.times[0], self.frames[0]
            self.overflow += 1
        return True

    def reach(self, now: float, reorder: float, dead_after: float | None, start: float
              ) -> float:
        """World time up to which this camera has delivered everything a tick could need:
        ticks at or before it take no later frame of this camera. ``inf`` for a camera
        silent (since its newest frame, or since ``start`` if it never sent one) for more
        than ``dead_after`` seconds: dead, it holds nothing back."""
        heard = self.newest if self.newest > -math.inf else start
        if dead_after is not None and heard < now - dead_after:
            return math.inf
        # frames captured more than `reorder` before the newest have all arrived; the
        # latest held frame before that horizon is at or past every tick up to its time
        horizon = self.newest - reorder
        i = bisect_right(self.times, horizon, key=self.world)
        reach = self.world(self.times[i - 1]) if i else -math.inf
        if self.spacing and not reorder:
            # the next frame comes at least `spacing` after the newest: a tick up to half
            # that past the newest is no nearer to it (ties go to the earlier frame)
            reach = max(reach, self.newest + 0.5 * self.spacing)
        return reach

    def take(self, ticks: np.ndarray) -> list[CameraFrame | None]:
        """The frame standing for each of ``ticks`` (``(K,)`` s, world), by the shared rule."""
        if not self.times:
            return [None] * ticks.size
        if ticks.size == 1:  # live, one tick at a time: the same rule without numpy's overhead
            index = [self._nearest(float(ticks[0]))]
            self.filled += index[0] != NO_FRAME
            return [self.frames[index[0]] if index[0] != NO_FRAME else None]
        index = match_frames(np.array(self.times), ticks, self.offset, self.tolerance)
        self.filled += int((index != NO_FRAME).sum())
        return [self.frames[i] if i != NO_FRAME else None for i in index.tolist()]

    def _nearest(self, tick: float) -> int:
        """:func:`~skelfuse.sync.match.match_frames` for one tick (world time, seconds),
        step for step: the held frame nearest to it, ties to the earlier, or NO_FRAME when
        none lies within the tolerance."""
        last = len(self.times) - 1
        after = bisect_left(self.times, tick, key=self.world)  # first frame at or after it
        before = min(max(after - 1, 0), last)
        after = min(after, last)
        gap_before = abs(tick - self.world(self.times[before]))
        gap_after = abs(self.world(self.times[after]) - tick)
        nearest, gap = (after, gap_after) if gap_after < gap_before else (before, gap_before)
        return nearest if gap <= self.tolerance else NO_FRAME

    def trim(self, next_tick: float) -> None:
        """Forget frames no tick from ``next_tick`` (s, world) on can take."""
        tolerance = self.tolerance
        keep = 0
        while keep < len(self.times) and next_tick - self.world(self.times[keep]) > tolerance:
            keep += 1
        del self.times[:keep], self.frames[:keep]

    def counts(self) -> CameraCounts:
        return CameraCounts(self.received, self.late, self.backwards, self.duplicate,
                            self.overflow, self.filled,
                            self.newest if self.newest > -math.inf else None)


class Synchroniser:
    """Groups camera frames, pushed one at a time, into one frameset per output tick.

    Parameters
    ----------
    cameras:
        Camera names, in the order framesets list them.
    period, rate:
        Seconds between ticks, or ticks per second (Hz): exactly one of the two.
    offsets:
        Camera name -> seconds added to its frames' times to put them on the world clock (the
        calibration's ``time_offset``); 0 for a camera not named.
    tolerances:
        Camera name -> the furthest (seconds) a frame may lie from a tick it stands for.
    periods:
        Camera name -> its nominal frame period (seconds, e.g. an LSL stream's nominal rate);
        its tolerance is half of it. A camera in neither mapping *learns* its tolerance: half
        the median step of its latest 300 frames (half a tick period before its second frame).
        Offline, each camera's tolerance is half its median period over the whole stream; pass
        that here and the two choose the same frames.
    deadline:
        Seconds after a tick's time (world clock) at which it is handed out whether or not
        every camera has delivered: the most latency a slow or dead camera can add. For a tick
        to see every frame that belongs to it, the deadline must exceed a camera's delay plus
        its tolerance; a frame arriving later is dropped as late.
    spacing:
        Camera name -> seconds its consecutive frames are at least apart (half its frame
        period is safe for a camera that keeps its rate); with frames in order (``reorder``
        0) a tick up to half that past a camera's newest frame needs no later frame of it,
        so it is handed out without waiting for the next (a rig whose cameras capture near
        the tick times then waits for nobody). 0 or absent: wait for a frame at or past
        the tick.
    reorder:
        Seconds by which a camera's own frames may arrive out of capture order (0: each
        camera's frames arrive in order, as over one LSL stream). A tick is handed out early
        only once every camera has delivered frames this much past it; at most ``deadline``.
    dead_after:
        Seconds of silence (world clock) after which a camera is taken for dead and no longer
        holds ticks until their deadline; None: never (every tick a silent camera misses waits
        for its deadline). At least ``deadline``.
    max_frames:
        Most frames held per camera (frames waiting for their ticks); past it the oldest goes,
        counted as overflow. Memory is bounded by ``cameras x max_frames`` frames.

    Frames are pushed with :meth:`push`; :meth:`due` hands out the ticks ready by a given
    world time, :meth:`flush` the rest at the end. One owner calls these (not thread-safe).
    """

    def __init__(
        self,
        cameras: Sequence[str],
        *,
        period: float | None = None,
        rate: float | None = None,
        offsets: Mapping[str, float] | None = None,
        tolerances: Mapping[str, float] | None = None,
        periods: Mapping[str, float] | None = None,
        spacing: Mapping[str, float] | None = None,
        deadline: float = DEADLINE,
        reorder: float = 0.0,
        dead_after: float | None = DEAD_AFTER,
        max_frames: int = MAX_FRAMES,
    ) -> None:
        names = [str(c) for c in cameras]
        if not names or len(set(names)) != len(names):
            raise InputError(f"the synchroniser needs distinct camera names, got {names}")
        if (period is None) == (rate is None):
            raise InputError("give the synchroniser one of period (seconds) or rate (Hz)")
        self.period = (_positive("period", period) if period is not None
                       else 1.0 / _positive("rate", rate))
        self.deadline = _positive("deadline", deadline)
        self.reorder = _at_least("reorder", reorder, 0.0)
        if self.reorder > self.deadline:
            raise InputError(f"reorder ({reorder!r} s) must not exceed the deadline "
                             f"({deadline!r} s): frames that far out of order are late")
        self.dead_after = (None if dead_after is None
                           else _at_least("dead_after", dead_after, self.deadline))
        if not isinstance(max_frames, int | np.integer) or max_frames < 1:
            raise InputError(f"max_frames must be a whole number, 1 or more, got {max_frames!r}")
        self.max_frames = int(max_frames)
        self.cameras = names
        offsets = self._per_camera("offsets", offsets, lambda k, v: _finite(k, v))
        tolerances = self._per_camera("tolerances", tolerances,
                                      lambda k, v: _at_least(k, v, 0.0))
        periods = self._per_camera("periods", periods, _positive)
        spacing = self._per_camera("spacing", spacing, lambda k, v: _at_least(k, v, 0.0))
        self._state = {}
        for name in names:
            tolerance = tolerances.get(name)
            if tolerance is None and name in periods:
                tolerance = 0.5 * periods[name]
            self._state[name] = _Camera(name, offsets.get(name, 0.0), tolerance,
                                        0.5 * self.period, spacing.get(name, 0.0))
        self._first = math.inf  # world time of the earliest frame pushed
        self._start: float | None = None  # fixed when the first tick is handed out
        self._next = 0  # index of the next tick to hand out ...
        self._next_time = -math.inf  # ... and its time, once the grid has started
        self._ticks = self._early = 0

    @classmethod
    def from_calibration(cls, cameras: Sequence[str], calibration, **kwargs
                         ) -> Synchroniser:
        """A synchroniser whose clock offsets are ``calibration``'s ``time_offset`` values
        (a :class:`~skelfuse.model.calibration.Calibration`); other arguments as the
        constructor's."""
        offsets = {name: calibration.camera(name).time_offset for name in cameras}
        return cls(cameras, offsets=offsets, **kwargs)

    # ----- in ---------------------------------------------------------------------------
    def push(self, camera: str, frame: CameraFrame) -> None:
        """Hold one frame of ``camera``; ``frame.time`` is its capture time in seconds on the
        camera's own clock. A frame that can no longer stand for any tick is counted and
        dropped (see :class:`CameraCounts`)."""
        state = self._camera(camera)
        if not isinstance(frame, CameraFrame):
            raise InputError(f"camera {camera!r}: expected a CameraFrame, got "
                             f"{type(frame).__name__}")
        try:
            time = float(frame.time)
        except (TypeError, ValueError):
            time = math.nan
        if not math.isfinite(time):
            raise InputError(f"camera {camera!r}: frame time is {frame.time!r}; expected "
                             "finite seconds on the camera's clock")
        state.received += 1
        world = state.world(time)
        if world < state.newest - self.deadline:
            state.backwards += 1
            return
        state.newest = max(state.newest, world)
        if self._next_time - world > state.tolerance:
            state.late += 1
            return
        if state.insert(time, frame, self.max_frames):
            self._first = min(self._first, world)

    # ----- out --------------------------------------------------------------------------
    def due(self, now: float) -> list[tuple[float, Frameset]]:
        """The ticks ready by world time ``now`` (seconds), in order, each once: those every
        live camera has delivered past, and those whose deadline has passed. Each is
        ``(tick_time, frameset)``, ``tick_time`` in seconds on the world clock; the ``k``-th
        pair handed out (counting from 0, over :meth:`due` and :meth:`flush`) is tick ``k``."""
        now = _finite("now", now)
        start = self._grid_start()
        if start is None:
            return []
        reach = min(s.reach(now, self.reorder, self.dead_after, start)
                    for s in self._state.values())
        bound = max(now - self.deadline, reach)
        if bound < start:
            return []
        stop = self._count()
        if math.isfinite(bound):  # ticks past `bound` are not ready; + 2 absorbs rounding
            stop = min(stop, int((bound - start) / self.period) + 2)
        ticks = grid_ticks(start, self.period, self._next, max(stop, self._next))
        on_deadline = ticks + self.deadline <= now
        ready = on_deadline | (ticks <= reach)  # both hold for a prefix of the ticks
        ticks = ticks[:int(ready.sum())]
        self._early += int(ticks.size - on_deadline[:ticks.size].sum())
        return self._hand_out(start, ticks)

    def flush(self) -> list[tuple[float, Frameset]]:
        """Every tick not yet handed out, up to the newest frame's, with what is held: the
        end of a session. Frames pushed afterwards start on the ticks that follow."""
        start = self._grid_start()
        if start is None:
            return []
        return self._hand_out(start, grid_ticks(start, self.period, self._next,
                                                max(self._count(), self._next)))

    # ----- status -----------------------------------------------------------------------
    @property
    def counts(self) -> SyncCounts:
        """Counters so far (a snapshot)."""
        return SyncCounts(self._ticks, self._early,
                          {name: s.counts() for name, s in self._state.items()})

    @property
    def next_deadline(self) -> float:
        """World time (seconds) by which :meth:`due` hands out the next tick whatever
        arrives: its time plus the deadline; -inf before the first tick is handed out (the
        grid has not started). Frames pushed may make it due sooner."""
        return self._next_time + self.deadline

    @property
    def held(self) -> int:
        """Frames held over all cameras, waiting for their ticks (at most
        ``len(cameras) * max_frames``)."""
        return sum(len(s.times) for s in self._state.values())

    def tolerance(self, camera: str) -> float:
        """``camera``'s matching tolerance now, seconds (given, or learned so far)."""
        return self._camera(camera).tolerance

    def status(self, now: float | None = None) -> str:
        """One line for a status display: ticks handed out, then per camera frames received,
        late and dropped, and (given world time ``now``) how old the newest frame of a camera
        taken for dead is."""
        counts = self.counts
        parts = [f"{counts.ticks} ticks ({counts.early} early)"]
        for name, c in counts.cameras.items():
            text = f"{name}: {c.received} received, {c.late} late, {c.dropped} dropped"
            if c.backwards:
                text += f" ({c.backwards} clock reset)"
            if now is not None and self.dead_after is not None:
                heard = c.newest if c.newest is not None else self._first
                if math.isfinite(heard) and now - heard > self.dead_after:
                    text += f", newest frame {now - heard:.1f} s old"
            parts.append(text)
        return "; ".join(parts)

    # ----- inside -----------------------------------------------------------------------
    def _camera(self, name: str) -> _Camera:
        state = self._state.get(name)
        if state is None:
            raise InputError(f"unknown camera {name!r}; the synchroniser's cameras are "
                             f"{', '.join(self.cameras)}")
        return state

    def _per_camera(self, what: str, values: Mapping[str, float] | None, check
                    ) -> dict[str, float]:
        values = dict(values or {})
        unknown = sorted(set(values) - set(self.cameras))
        if unknown:
            raise InputError(f"{what} names camera {unknown[0]!r}, which is not one of the "
                             f"synchroniser's cameras ({', '.join(self.cameras)})")
        return {k: check(f"{what}[{k!r}]", v) for k, v in values.items()}

    def _grid_start(self) -> float | None:
        """The first tick's time: fixed once a tick is handed out, until then the earliest
        frame pushed; None before any frame."""
        if self._start is not None:
            return self._start
        return self._first if math.isfinite(self._first) else None

    def _count(self) -> int:
        """Ticks the grid holds up to the newest frame of any camera (as offline)."""
        start = self._grid_start()
        end = max(s.newest for s in self._state.values())
        return tick_count(start, end, self.period) if math.isfinite(end) else 0

    def _hand_out(self, start: float, ticks: np.ndarray) -> list[tuple[float, Frameset]]:
        if ticks.size == 0:
            return []
        self._start = start
        chosen = {name: s.take(ticks) for name, s in self._state.items()}
        out = [(float(t), {name: chosen[name][k] for name in self.cameras})
               for k, t in enumerate(ticks.tolist())]
        self._next += ticks.size
        self._ticks += ticks.size
        self._next_time = float(grid_ticks(start, self.period, self._next, self._next + 1)[0])
        for s in self._state.values():
            s.trim(self._next_time)
        return out


def _finite(what: str, value) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not math.isfinite(number):
        raise InputError(f"{what} must be finite seconds, got {value!r}")
    return number


def _at_least(what: str, value, low: float) -> float:
    number = _finite(what, value)
    if number < low:
        raise InputError(f"{what} must be at least {low:g}, got {value!r}")
    return number


def _positive(what: str, value) -> float:
    number = _finite(what, value)
    if number <= 0:
        raise InputError(f"{what} must be more than 0, got {value!r}")
    return number
