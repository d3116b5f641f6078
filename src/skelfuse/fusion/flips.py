"""Offline: a person's first ticks in the labels the person settled on.

A person's estimate starts from one tick's reports. When the only camera that sees the
person at first sees their back, its left and right are swapped, and so is the estimate,
until the mirror check (:mod:`.kernel.mirror`) has seen enough evidence (toes pointing
backwards, a walk backwards) and swaps the estimate as a whole. Online, the ticks already
reported stay as they were; the ones still held for the fixed lag are swapped with it
(:func:`~.kernel.mirror.mirror_held`, :class:`~.fixed_lag.DeepLag`).

Offline the whole recording is there. With bone lengths from the whole recording (the
default, :func:`~.lengths.recording_lengths_pass`), the first pass also notes each such
swap, and a swap made while the person was still *settling* (younger than
``labels.settling_frames`` ticks, when the mirror check turns on less evidence because the
labels came from a guess) is taken to mean the estimate was mirrored since the person
appeared: those earlier ticks are swapped too, so the output shows the person in one
labelling throughout, without the jump. A swap later in a person's life is left as it was
made: the estimate may have been right until shortly before.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..model.frames import FusedChunk
from ..model.skeletons import SkeletonDefinition
from .config import FusionConfig

__all__ = ["mirror_before_flips", "reaches_back", "young_flips"]


def reaches_back(ages, config: FusionConfig):
    """Whether a swap made at each of ``ages`` (the tick loop's ``Outputs.flipped``: the
    person's age in ticks, 0 for no swap; a number or an array) was made while the person
    was settling, and so is taken to reach back to the person's start."""
    return (ages > 0) & (ages <= config.labels.settling_frames)


def young_flips(flips: Sequence[tuple[float, int, int]], ticks: np.ndarray,
                config: FusionConfig) -> list[tuple[float, int]]:
    """The swaps that reach back to the person's start, as ``(before, person id)``: every
    tick of that person before ``before`` seconds was reported mirrored.

    ``flips`` are the tick loop's swaps, ``(tick time s, person id, age in ticks)``;
    ``ticks`` ``(T,)`` the recording's tick times. Ticks within the fixed lag of a swap
    were already swapped with it; with ``--smooth`` the smoother's window swaps
    everything before (none is returned)."""
    if config.filter.smooth and config.filter.kind == "kalman":
        return []
    lag = int(config.filter.fixed_lag)
    found = []
    for time, person, age in flips:
        if not reaches_back(age, config):
            continue
        index = int(np.searchsorted(ticks, time)) - lag
        if index > 0:
            found.append((float(ticks[index]), int(person)))
    return found


def mirror_before_flips(flips: Sequence[tuple[float, int]], skeleton: SkeletonDefinition
                        ) -> Callable[[FusedChunk], FusedChunk]:
    """A function that gives a chunk back with each person of ``flips`` (``(before,
    person id)``, :func:`young_flips`) mirrored in the ticks before ``before``: left and
    right joints, and their spreads, trade places."""
    mirror = skeleton.mirror

    def amend(chunk: FusedChunk) -> FusedChunk:
        if not flips:
            return chunk
        positions = chunk.positions
        spreads = chunk.spreads
        copied = False
        for before, person in flips:
            rows = chunk.times < before
            if not rows.any():
                continue
            hits = (chunk.ids == person) & rows[:, None]
            if not hits.any():
                continue
            if not copied:
                positions = positions.copy()
                spreads = None if spreads is None else spreads.copy()
                copied = True
            k, s = np.nonzero(hits)
            positions[k, s] = positions[k, s][:, mirror]
            if spreads is not None:
                spreads[k, s] = spreads[k, s][:, mirror]
        if not copied:
            return chunk
        return FusedChunk(chunk.times, positions, chunk.ids, spreads)

    return amend
