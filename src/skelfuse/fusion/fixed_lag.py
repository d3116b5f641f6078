"""A fixed lag of several frames: each tick reported N ticks late, smoothed with them.

The tick loop itself reports each tick one frame late, smoothed with the next tick's
measurements (``filter.fixed_lag = 1``). With ``fixed_lag = N`` of 2 or more, tick k is
reported once tick k + N is in: the Rauch–Tung–Striebel smoother runs backwards over the
filter's states of ticks k … k + N (:func:`~skelfuse.fusion.offline.rts_pass`, the pass
``--smooth`` runs), and the smoothed tick k is then held to the bone lengths the kernel had
learned at tick k, as the one-frame lag is. A tracker whose reports jitter from frame to
frame (the Azure Kinect's does not smooth) then jitters much less, for N − 1 more frames
of latency.

:class:`DeepLag` keeps the last N + 1 ticks' states. The tick loop runs one tick per call
here (:meth:`~skelfuse.fusion.fuser.Fuser.chunks` too), so the lengths learned at each tick
are known, and ``Fuser.step`` and ``Fuser.run`` give the same frames.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator

import numpy as np

from ..model.frames import FusedChunk
from ..model.skeletons import SkeletonDefinition
from .observe import drop_impossible

__all__ = ["MIRRORED_STATES", "DeepLag", "mirror_before"]

#: The filter states (``stored`` keys) that hold one row per joint: what a flip mirrors.
MIRRORED_STATES = ("xs_f", "ps_f", "xs_p", "ps_p")


def mirror_before(k: int, column: int, ids: np.ndarray, arrays: list[np.ndarray],
                  mirror: np.ndarray) -> None:
    """The estimate in ``column`` was found mirrored and swapped as a whole at tick ``k``:
    swap left and right (in place) in the ticks before it that are still held, back to
    where the column held someone else. ``ids`` ``(T, S)``; each of ``arrays`` is
    ``(T, S, J, ...)``, its joints along axis 2; ``mirror`` ``(J,)`` each joint's mirror."""
    person = ids[k, column]
    start = k
    while start > 0 and ids[start - 1, column] == person:
        start -= 1
    for values in arrays:
        values[start:k, column] = values[start:k, column][:, mirror]


class DeepLag:
    """The fixed lag of ``lag`` (2 or more) frames over one tick at a time (see the module
    docstring). :meth:`push` takes a tick's output and filter states, and yields the tick
    now ``lag`` ticks old, smoothed; :meth:`flush` the ticks still held at the end, each
    smoothed with those that follow it."""

    def __init__(self, lag: int, skeleton: SkeletonDefinition, constraints, body_radius: float,
                 zero_velocity: bool) -> None:
        self.lag = lag
        self.skeleton = skeleton
        self.constraints = constraints
        self.body_radius = body_radius
        self.zero_velocity = zero_velocity
        self._recent: deque = deque()  # (time, positions, ids, states, learned) per tick

    def copy(self) -> DeepLag:
        """An independent copy (the held ticks are never changed in place)."""
        twin = DeepLag(self.lag, self.skeleton, self.constraints, self.body_radius,
                       self.zero_velocity)
        twin._recent = deque(self._recent)
        return twin

    def push(self, times, out, out_ids, stored, learned, flipped=None) -> Iterator[FusedChunk]:
        """Ticks ``times`` ``(K,)`` of the loop's output (``out`` ``(K, S, J, 3)``,
        ``out_ids`` ``(K, S)``), their filter ``stored`` states and the lengths ``learned``
        ``(S, N)`` after the last of them (one tick per call keeps them exact);
        ``flipped`` ``(K, S)``: the estimates swapped as a whole at each tick (the ticks
        held before it are swapped with them)."""
        # (views: the tick loop fills new output arrays at every call that keeps its states;
        # the learned lengths are its live state, so they are copied)
        for k in range(len(times)):
            if flipped is not None and flipped[k].any() and self._recent:
                self._mirror_held(out_ids[k], np.flatnonzero(flipped[k]))
            states = {key: value[k] for key, value in stored.items()}
            self._recent.append((float(times[k]), out[k], out_ids[k], states,
                                 None if learned is None else learned.copy()))
            if len(self._recent) > self.lag:
                yield self._emit()

    def flush(self) -> Iterator[FusedChunk]:
        while self._recent:
            yield self._emit()

    def _mirror_held(self, ids: np.ndarray, columns: np.ndarray) -> None:
        """Swap left and right in the held ticks of ``columns``' people (``ids`` ``(S,)``,
        this tick's): new arrays, since :meth:`copy` shares the held ones."""
        held = list(self._recent)
        window_ids = np.stack([entry[2] for entry in held] + [ids])
        positions = np.stack([entry[1] for entry in held])
        states = {key: np.stack([entry[3][key] for entry in held]) for key in MIRRORED_STATES}
        for column in columns:
            mirror_before(len(held), int(column), window_ids,
                          [positions, *states.values()], self.skeleton.mirror)
        self._recent = deque(
            (time, positions[i], entry_ids, {**entry_states,
                                             **{key: states[key][i] for key in states}},
             learned)
            for i, (time, _, entry_ids, entry_states, learned) in enumerate(held))

    def _emit(self) -> FusedChunk:
        """The oldest tick held, smoothed with every tick after it, and let go."""
        from .lengths import hold_to_recording_lengths
        from .offline import rts_pass

        window = list(self._recent)
        time, positions, ids, _, learned = window[0]
        used = np.flatnonzero(ids >= 0)
        if used.size == 0:  # nobody at that tick
            self._recent.popleft()
            return FusedChunk(np.array([time]), positions[None].copy(), ids[None].copy(),
                              np.full((1, *positions.shape[:2]), np.nan))
        ok = np.stack([np.isfinite(w[1][used][..., 0]) for w in window])
        window_ids = np.stack([w[2][used] for w in window])
        states = [np.ascontiguousarray(np.stack([w[3][key][used] for w in window]))
                  for key in ("xs_f", "ps_f", "xs_p", "ps_p", "dts")]
        smoothed = np.empty((len(window), used.size, positions.shape[1], 3))
        spreads = np.empty(smoothed.shape[:3])
        rts_pass(*states, window_ids, ok, self.zero_velocity, smoothed, spreads)
        result = np.full_like(positions, np.nan)
        result[used] = np.where(ok[0][..., None], smoothed[0], np.nan)
        drop_impossible(result[None], self.body_radius, self.skeleton)
        spread = np.full(positions.shape[:2], np.nan)
        spread[used] = spreads[0]
        spread[~np.isfinite(result[..., 0])] = np.nan
        chunk = FusedChunk(np.array([time]), result[None], ids[None].copy(), spread[None])
        if learned is not None and self.constraints.enabled and used.size:
            lengths = {int(ids[s]): learned[s] for s in used}
            chunk = hold_to_recording_lengths(chunk, lengths, self.skeleton, self.constraints)
        self._recent.popleft()
        return chunk

