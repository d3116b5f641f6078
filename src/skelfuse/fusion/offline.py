"""What offline fusion adds after the tick loop, a chunk of ticks at a time.

:meth:`~skelfuse.fusion.fuser.Fuser.chunks` runs the compiled tick loop over a recording a
chunk of ticks at a time, its state carried from chunk to chunk, and hands each chunk to a
:class:`PostProcess`, which turns the loop's per-tick output into the estimates ``run``
returns and ``skelfuse fuse`` writes:

- with a one-frame fixed lag, tick k's estimate is the one smoothed at tick k + 1 (the last
  tick of a chunk waits for the next chunk);
- ``--smooth`` runs the Rauch–Tung–Striebel smoother backwards over windows of
  :data:`SMOOTH_WINDOW` ticks, each reaching :data:`SMOOTH_LOOKAHEAD` ticks past what it
  emits (bone lengths are then held to those of the whole recording, :mod:`.lengths`, or
  with ``constraints.lengths = "running"`` to each person's median over the window);
- the ``holt`` and ``one-euro`` baselines smooth each person's unfiltered estimates.

Chunks are :class:`FusedChunk` objects in the tick loop's slot layout; :class:`PoseCollector`
gathers them into a :class:`~skelfuse.model.recording.PoseSequence` with one column per person in
order of first appearance, the layout :func:`~skelfuse.io.fused_csv.FusedCsvWriter` also writes.
Recordings shorter than a smoothing window give exactly what one pass over all ticks gives;
without ``--smooth``, recordings of any length do.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator

import numpy as np
from numba import njit

from ..model.frames import FusedChunk, PersonOrder, PoseCollector
from ..model.skeletons import SkeletonDefinition
from .config import FusionConfig
from .fixed_lag import MIRRORED_STATES, DeepLag
from .flips import reaches_back
from .kernel.kalman import cholesky
from .lengths import hold_to_recording_lengths
from .observe import drop_impossible

__all__ = ["SMOOTH_LOOKAHEAD", "SMOOTH_WINDOW", "FusedChunk", "PersonOrder", "PoseCollector",
           "PostProcess"]

#: Ticks the RTS smoother emits per window (a minute at 30 Hz): a recording up to this plus
#: the look-ahead is smoothed in one pass, exactly as a whole.
SMOOTH_WINDOW = 1800
#: Ticks past the end of what it emits that each window reaches: the smoother's gain decays
#: within a few frames, so 10 s leaves the emitted estimates as a whole pass would have them.
SMOOTH_LOOKAHEAD = 300


class PostProcess:
    """Turns the tick loop's chunks into final estimates (see the module docstring)."""

    def __init__(self, config: FusionConfig, skeleton: SkeletonDefinition, *,
                 smooth: bool | None = None) -> None:
        self.config = config
        self.skeleton = skeleton
        kind = config.filter.kind
        # online (Fuser.step) there is no future to smooth with: smooth=False
        self.smooth = config.filter.smooth and kind == "kalman" and smooth is not False
        frames = 0 if self.smooth else int(config.filter.fixed_lag)
        self.lag = frames == 1  # the tick loop's own one-frame lag
        # a lag of several frames: smoothed here, over the filter's states of those frames
        self.deep = None if frames < 2 else DeepLag(
            frames, skeleton, config.constraints, config.observation.body_radius,
            config.filter.motion == "zero-velocity")
        self.baseline = _PersonSmoother(kind) if kind in ("holt", "one-euro") else None
        self._held: FusedChunk | None = None  # the last tick, waiting for its lagged estimate
        self._window: list = []  # RTS: (chunk, stored) not yet emitted

    @property
    def needs_states(self) -> bool:
        """Whether :meth:`push` needs the filter's states of every tick (``stored``): for
        the RTS smoother and a lag of several frames."""
        return self.smooth or self.deep is not None

    @property
    def tick_by_tick(self) -> bool:
        """Whether the tick loop must run one tick per call (and :meth:`push` be given the
        lengths learned after each): for a lag of several frames."""
        return self.deep is not None

    def push(self, times, out, out_ids, lagged, lagged_ids, stored, spreads=None,
             lagged_spreads=None, learned=None, flipped=None) -> Iterator[FusedChunk]:
        """One chunk of the tick loop's output; yields the chunks now final. ``spreads``
        and ``lagged_spreads`` ``(K, S, J)`` go with ``out`` and ``lagged`` (the smoother's
        output has none); ``learned`` ``(S, N)`` are the bone lengths after the chunk (for
        a lag of several frames); ``flipped`` ``(K, S)`` the estimates swapped as a whole
        at each tick: the ticks still held before it are swapped with them."""
        if self.deep is not None:
            for chunk in self.deep.push(times, out, out_ids, stored, learned, flipped):
                yield self._finish(chunk)
            return
        if self.smooth:
            yield from self._smooth(FusedChunk(times, out, out_ids), stored, final=False,
                                    flipped=flipped)
            return
        if not self.lag:
            yield self._finish(FusedChunk(times, out, out_ids, spreads))
            return
        # tick k's estimate is the one smoothed at tick k + 1, where the slot holds the same
        # person; the last tick waits for the next chunk's first
        same = lagged_ids[1:] == out_ids[:-1]
        positions = _with_lag(out, lagged, same)
        spread = None if spreads is None else _with_lag(spreads, lagged_spreads, same)
        current = FusedChunk(times, positions, out_ids, spread)
        if self._held is not None:
            held = self._held
            keep = lagged_ids[0] == held.ids[0]
            held.positions[0][keep] = lagged[0][keep]
            if held.spreads is not None and lagged_spreads is not None:
                held.spreads[0][keep] = lagged_spreads[0][keep]
            yield self._finish(held)
        # (copies: online, the loop's output buffers are reused by the next step)
        self._held = FusedChunk(times[-1:], out[-1:], out_ids[-1:],
                                None if spreads is None else spreads[-1:]).copy()
        if len(current) > 1:
            yield self._finish(FusedChunk(times[:-1], positions[:-1], out_ids[:-1],
                                          None if spread is None else spread[:-1]))

    def flush(self) -> Iterator[FusedChunk]:
        """What is still waiting once the last chunk is in."""
        if self.deep is not None:
            for chunk in self.deep.flush():
                yield self._finish(chunk)
        if self.smooth and self._window:
            yield from self._smooth(None, None, final=True)
        if self._held is not None:
            held, self._held = self._held, None
            yield self._finish(held)

    def copy(self) -> PostProcess:
        """An independent copy (the tick held for the lag and the baselines' state
        included), to go back to later."""
        twin = copy.copy(self)
        held = self._held
        twin._held = None if held is None else held.copy()
        twin._window = list(self._window)
        if self.deep is not None:
            twin.deep = self.deep.copy()
        if self.baseline is not None:  # its state is replaced at each step, never changed
            twin.baseline = copy.copy(self.baseline)
            twin.baseline.order = copy.deepcopy(self.baseline.order)
        return twin

    def _mirror_window(self, flipped: np.ndarray) -> None:
        """In place: each estimate swapped as a whole while its person was settling, at a
        tick of the window's last chunk (``flipped`` ``(K, S)``, the person's age), is
        swapped in the window's ticks before that, back to where its slot held someone
        else (positions, and the filter states the window keeps per used slot): as
        :mod:`.flips` does without the smoother. A later swap is left where it happened."""
        mirror = self.skeleton.mirror
        for k, slot in zip(*np.nonzero(reaches_back(flipped, self.config)), strict=True):
            person = self._window[-1][0].ids[k, slot]
            for index in range(len(self._window) - 1, -1, -1):
                chunk, states, used = self._window[index]
                end = int(k) if index == len(self._window) - 1 else len(chunk)
                start = end
                while start > 0 and chunk.ids[start - 1, slot] == person:
                    start -= 1
                rows = slice(start, end)
                chunk.positions[rows, slot] = chunk.positions[rows, slot][:, mirror]
                column = np.flatnonzero(used == slot)
                for key in MIRRORED_STATES if column.size else ():
                    states[key][rows, column[0]] = states[key][rows, column[0]][:, mirror]
                if start > 0:  # someone else held the slot before
                    break

    def _finish(self, chunk: FusedChunk) -> FusedChunk:
        if self.baseline is not None:
            chunk.positions = self.baseline.step(chunk)
        return chunk

    def _smooth(self, chunk: FusedChunk | None, stored, final: bool, flipped=None
                ) -> Iterator[FusedChunk]:
        """RTS over the window of ticks waiting; emits all but the look-ahead once the window
        is full (or everything, at the end). The filter's states are kept for the slots
        that hold someone only: a window of a minute of one person is some 35 MB. An
        estimate swapped as a whole while settling (``flipped``) is swapped in the window's
        ticks before it too, so that the smoother runs over one labelling."""
        if chunk is not None:
            used = np.flatnonzero((chunk.ids >= 0).any(axis=0))
            self._window.append((chunk, {k: v[:, used] for k, v in stored.items()}, used))
            if flipped is not None and flipped.any():
                self._mirror_window(flipped)
        waiting = sum(len(c) for c, _, _ in self._window)
        if not self._window or (not final and waiting <= SMOOTH_WINDOW + SMOOTH_LOOKAHEAD):
            return
        slots = np.unique(np.concatenate([used for _, _, used in self._window]))
        times = np.concatenate([c.times for c, _, _ in self._window])
        out = np.concatenate([c.positions[:, slots] for c, _, _ in self._window])
        ids = np.concatenate([c.ids[:, slots] for c, _, _ in self._window])
        kept = {}
        for key, value in self._window[0][1].items():
            full = np.zeros((waiting, slots.size, *value.shape[2:]))
            start = 0
            for c, part, used in self._window:
                full[start:start + len(c), np.searchsorted(slots, used)] = part[key]
                start += len(c)
            kept[key] = full
        smoothed, smoothed_spreads = rts_smooth(out, ids, kept,
                                                self.config.filter.motion == "zero-velocity")
        drop_impossible(smoothed, self.config.observation.body_radius, self.skeleton)
        emit = waiting if final else waiting - SMOOTH_LOOKAHEAD
        result = smoothed[:emit]
        constraints = self.config.constraints
        if constraints.enabled and constraints.lengths == "running":
            # (with lengths from the whole recording, they are held to those afterwards)
            result = constrain_sequence(result, ids[:emit], self.skeleton, constraints)
        template = self._window[0][0]
        positions = np.full((emit, *template.positions.shape[1:]), np.nan)
        positions[:, slots] = result
        spreads = np.full(positions.shape[:3], np.nan)
        spreads[:, slots] = np.where(np.isfinite(result[..., 0]), smoothed_spreads[:emit], np.nan)
        all_ids = np.full((emit, template.ids.shape[1]), -1, np.int64)
        all_ids[:, slots] = ids[:emit]
        # the look-ahead ticks wait, unsmoothed, for the next window
        self._window = []
        if not final:
            rest = slice(emit, None)
            tail = FusedChunk(times[rest], np.full((waiting - emit,
                                                    *template.positions.shape[1:]), np.nan),
                              np.full((waiting - emit, template.ids.shape[1]), -1, np.int64))
            tail.positions[:, slots] = out[rest]
            tail.ids[:, slots] = ids[rest]
            self._window = [(tail, {key: value[rest] for key, value in kept.items()}, slots)]
        yield FusedChunk(times[:emit], positions, all_ids, spreads)


def _with_lag(now: np.ndarray, lagged: np.ndarray, same: np.ndarray) -> np.ndarray:
    """Each tick's values ``(K, S, ...)`` as the next tick smoothed them (``lagged``),
    where that tick's slot holds the same person (``same`` ``(K - 1, S)``); the last tick's
    as they are, until the next chunk."""
    out = now.copy()
    out[:-1] = lagged[1:]
    out[:-1][~same] = now[:-1][~same]
    return out


class _PersonSmoother:
    """A baseline smoother (Holt, One Euro) over every person seen so far, each person's
    joints stepped every tick from the person's first tick (NaN while absent), as
    :func:`~skelfuse.fusion.smoothers.smooth_pose_sequence` steps one column per person."""

    def __init__(self, kind: str) -> None:
        from .smoothers import (
            HOLT_PRESETS,
            OneEuroParameters,
            holt_initial_state,
            holt_step,
            one_euro_initial_state,
            one_euro_step,
        )

        self.kind = kind
        self.order = PersonOrder()
        if kind == "holt":
            params = HOLT_PRESETS["default"]
            self._initial = holt_initial_state
            self._step = lambda state, frame, time: holt_step(state, frame, params)
        else:
            params = OneEuroParameters()
            self._initial = one_euro_initial_state
            self._step = lambda state, frame, time: one_euro_step(state, frame, time, params)
        self.state = None

    def _grow(self, joints: int) -> None:
        count = len(self.order.rank)
        if self.state is None:
            self.state = self._initial((count, joints))
            return
        have = self.state[0].shape[0]
        if count == have:
            return
        extra = self._initial((count - have, joints))
        self.state = type(self.state)(*(
            np.concatenate([old, new]) if isinstance(old, np.ndarray) else old
            for old, new in zip(self.state, extra, strict=True)))

    def step(self, chunk: FusedChunk) -> np.ndarray:
        joints = chunk.positions.shape[2]
        out = np.full_like(chunk.positions, np.nan)
        for k in range(len(chunk)):
            self.order.update(chunk.ids[k])
            self._grow(joints)
            slots = np.flatnonzero(chunk.ids[k] >= 0)
            rows = np.array([self.order.rank[int(i)] for i in chunk.ids[k, slots]], np.intp)
            frame = np.full((len(self.order.rank), joints, 3), np.nan)
            frame[rows] = chunk.positions[k, slots]
            self.state, smoothed = self._step(self.state, frame, float(chunk.times[k]))
            out[k, slots] = smoothed[rows]
        return out


def constrain_sequence(positions: np.ndarray, ids: np.ndarray, skeleton: SkeletonDefinition,
                       constraints) -> np.ndarray:
    """Bone constraints on smoothed estimates ``(K, S, J, 3)`` in slots holding person
    ``ids`` ``(K, S)``: each person's bone lengths are the median over these ticks, and every
    frame is held to them as to a whole recording's
    (:func:`~skelfuse.fusion.lengths.hold_to_recording_lengths`, both ends of a bone weighted
    equally)."""
    bones = skeleton.bones.astype(np.int64)
    learned = {}
    for person in np.unique(ids[ids >= 0]):
        k, s = np.nonzero(ids == person)
        lengths = np.linalg.norm(positions[k, s][:, bones[:, 1]]
                                 - positions[k, s][:, bones[:, 0]], axis=-1)
        with np.errstate(all="ignore"), _no_warnings():
            learned[int(person)] = np.nan_to_num(np.nanmedian(lengths, axis=0))  # 0: not learned
    chunk = FusedChunk(np.zeros(len(positions)), positions, ids)
    return hold_to_recording_lengths(chunk, learned, skeleton, constraints).positions


class _no_warnings:
    def __enter__(self):
        import warnings

        self._context = warnings.catch_warnings()
        self._context.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: not learned

    def __exit__(self, *exc):
        return self._context.__exit__(*exc)


def rts_smooth(out, out_ids, stored, zero_velocity: bool) -> tuple[np.ndarray, np.ndarray]:
    """Rauch–Tung–Striebel smoothing of the filtered states, backwards in time
    (:func:`rts_pass`).

    ``out`` ``(K, S, J, 3)`` metres, ``out_ids`` ``(K, S)``; ``stored`` the filter's states
    (``xs_f``, ``ps_f``, ``xs_p``, ``ps_p``, ``dts``) of the same ticks. The last tick is
    taken as final (the smoother starts from it). Returns the smoothed positions and each
    joint's spread ``(K, S, J)`` metres (the RMS per-axis standard deviation of the
    smoothed position), as the tick loop emits them.
    """
    states = [np.ascontiguousarray(stored[key], dtype=np.float64)
              for key in ("xs_f", "ps_f", "xs_p", "ps_p", "dts")]
    ok = np.isfinite(out[..., 0])
    positions = np.empty(out.shape)
    spreads = np.empty(out.shape[:3])
    rts_pass(*states, np.ascontiguousarray(out_ids, dtype=np.int64), ok, zero_velocity,
             positions, spreads)
    result = out.copy()
    result[ok] = positions[ok]
    return result, spreads


@njit(cache=True)
def rts_pass(xs_f, ps_f, xs_p, ps_p, dts, ids, ok, zero_velocity, positions, spreads):
    """The Rauch–Tung–Striebel smoother backwards over ``W`` ticks, into ``positions``
    ``(W, S, J, 3)`` and ``spreads`` ``(W, S, J)`` (the RMS per-axis σ of each smoothed
    position).

    ``xs_f`` ``(W, S, J, 6)``, ``ps_f`` ``(W, S, J, 6, 6)`` are the filtered states,
    ``xs_p``, ``ps_p`` the predicted ones, ``dts`` ``(W, S)`` the time from the tick before,
    ``ids`` ``(W, S)`` who holds each slot and ``ok`` ``(W, S, J)`` which joints are
    estimated. A step, ``x_s[k] = x_f[k] + C (x_s[k+1] - x_p[k+1])`` with
    ``C = P_f[k] Fᵀ P_p[k+1]⁻¹`` and ``P_s[k] = P_f[k] + C (P_s[k+1] - P_p[k+1]) Cᵀ``, runs
    where the same person holds the slot at both ticks, the joint is estimated at both and
    ``P_p[k+1]`` is positive definite; elsewhere the tick's filtered state stands (a
    covariance that is not one would turn the gain into an amplifier, step after step).
    The last tick is its filtered state."""
    window = xs_f.shape[0]
    low = np.empty((6, 6))  # the Cholesky factor that checks each prediction's covariance
    f = np.eye(6)
    if zero_velocity:
        for a in range(3, 6):
            f[a, a] = 0.0
    for s in range(xs_f.shape[1]):
        for j in range(xs_f.shape[2]):
            x = xs_f[window - 1, s, j].copy()
            p = ps_f[window - 1, s, j].copy()
            _put(positions[window - 1, s, j], spreads[window - 1, s], j, x, p)
            for k in range(window - 2, -1, -1):
                predicted = ps_p[k + 1, s, j]
                if not (ids[k, s] == ids[k + 1, s] and ids[k, s] >= 0 and ok[k, s, j]
                        and ok[k + 1, s, j]) or not cholesky(predicted, low, 1e-300, 0.0,
                                                               False):
                    x = xs_f[k, s, j].copy()
                    p = ps_f[k, s, j].copy()
                else:
                    if not zero_velocity:
                        for a in range(3):
                            f[a, 3 + a] = dts[k + 1, s]
                    gain = ps_f[k, s, j] @ f.T @ np.linalg.inv(predicted)
                    x = xs_f[k, s, j] + gain @ (x - xs_p[k + 1, s, j])
                    p = ps_f[k, s, j] + gain @ (p - predicted) @ gain.T
                _put(positions[k, s, j], spreads[k, s], j, x, p)


@njit(cache=True)
def _put(position, spreads, j, x, p):
    for a in range(3):
        position[a] = x[a]
    spreads[j] = np.sqrt(max(p[0, 0] + p[1, 1] + p[2, 2], 0.0) / 3.0)
