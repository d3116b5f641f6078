"""What flows between the stages, frame by frame: a camera's report at one tick, the fused
people of one tick, and fused estimates a chunk of ticks at a time.

Positions are ``float64`` metres; a camera's frame in its own coordinates, fused output in
the world frame (right-handed, y up).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .recording import PoseSequence
from .skeletons import SkeletonDefinition

__all__ = ["CameraFrame", "FusedChunk", "FusedFrame", "PersonOrder", "PoseCollector"]


@dataclass
class CameraFrame:
    """One camera's report of one capture (the live hub hands these to ``Fuser.step``).

    Attributes
    ----------
    positions:
        ``(B, J_c, 3)`` metres in the camera frame, NaN where absent.
    states:
        ``(B, J_c)`` uint8 tracking states.
    body_ids:
        ``(B,)`` int64 body ids, -1 for an empty slot.
    time:
        Capture time in seconds on the camera's own clock (the calibration's
        ``time_offset`` puts it on the world clock); NaN when the frame is already at the
        tick it is given for.
    """

    positions: np.ndarray
    states: np.ndarray
    body_ids: np.ndarray
    time: float = float("nan")


@dataclass
class FusedFrame:
    """The fused skeletons of one tick.

    Attributes
    ----------
    time:
        Seconds, world clock.
    positions:
        ``(N, J, 3)`` metres, world frame, for the N people present; NaN joints not estimated.
    person_ids:
        ``(N,)`` stable person ids.
    spreads:
        ``(N, J)`` metres, each joint's uncertainty (the RMS per-axis standard deviation of
        its position), NaN where none; None where the source gives none.
    """

    time: float
    positions: np.ndarray
    person_ids: np.ndarray
    spreads: np.ndarray | None = None


@dataclass
class FusedChunk:
    """Fused estimates of consecutive ticks, in the tick loop's person slots.

    Attributes
    ----------
    times:
        ``(K,)`` seconds, world clock.
    positions:
        ``(K, S, J, 3)`` metres, world frame; NaN where a joint or slot has no estimate.
    ids:
        ``(K, S)`` int64 person id in each slot, -1 where none.
    spreads:
        ``(K, S, J)`` metres, each joint's uncertainty (the RMS per-axis standard deviation
        of its position), NaN where none; None where the source gives none (a fused CSV).
    """

    times: np.ndarray
    positions: np.ndarray
    ids: np.ndarray
    spreads: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.times.shape[0])

    def copy(self) -> FusedChunk:
        """An independent copy (every array copied)."""
        return FusedChunk(self.times.copy(), self.positions.copy(), self.ids.copy(),
                          None if self.spreads is None else self.spreads.copy())


class PersonOrder:
    """Each person's rank in order of first appearance (ticks in order, slots in order
    within a tick): the column order of the fused output."""

    def __init__(self) -> None:
        self.rank: dict[int, int] = {}

    def update(self, ids: np.ndarray) -> None:
        for person in ids[ids >= 0].tolist():
            if person not in self.rank:
                self.rank[person] = len(self.rank)


class PoseCollector:
    """Gathers chunks into one :class:`PoseSequence` (one column per person)."""

    def __init__(self, skeleton: SkeletonDefinition) -> None:
        self.skeleton = skeleton
        self.chunks: list[FusedChunk] = []
        self.order = PersonOrder()

    def add(self, chunk: FusedChunk) -> None:
        self.order.update(chunk.ids)
        self.chunks.append(chunk)

    def _columns(self, field: str, shape: tuple[int, ...]) -> np.ndarray:
        """The chunks' ``field`` (``(K, S, *shape)`` each), one column per person
        ``(T, P, *shape)``, NaN where a person is absent."""
        ranks = self.order.rank
        out = np.full((sum(len(c) for c in self.chunks), len(ranks), *shape), np.nan)
        start = 0
        for chunk in self.chunks:
            k, s = np.nonzero(chunk.ids >= 0)
            columns = np.array([ranks[int(i)] for i in chunk.ids[k, s]], np.intp)
            out[start + k, columns] = getattr(chunk, field)[k, s]
            start += len(chunk)
        return out

    def spreads(self) -> np.ndarray | None:
        """``(T, P, J)`` metres, the joints' uncertainties in :meth:`sequence`'s layout
        (NaN where none), or None when a chunk carried none."""
        if not self.chunks or any(c.spreads is None for c in self.chunks):
            return None
        return self._columns("spreads", (self.skeleton.n_joints,))

    def sequence(self) -> PoseSequence:
        positions = self._columns("positions", (self.skeleton.n_joints, 3))
        times = (np.concatenate([c.times for c in self.chunks]) if self.chunks
                 else np.zeros(0))
        ids = np.array(list(self.order.rank), np.int64)
        return PoseSequence(times, positions, ids, self.skeleton)
