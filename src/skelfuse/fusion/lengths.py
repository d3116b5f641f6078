"""Offline bone lengths: each person's, learned from the whole recording, held from frame 0.

Online, a person's bone lengths are learned as the recording goes: the kernel keeps a
histogram of each bone's measured length (frames with both ends tracked) and holds the
estimate to its median (:mod:`.kernel.bones`). The first seconds are then fused with lengths
that are not known yet, or still settling: the Azure Kinect's tracker reports the whole body
up to a fifth small for its first seconds, and the fused skeleton grew with it.

Offline nothing forces that. With ``constraints.lengths = "recording"`` (the default),
:meth:`~skelfuse.fusion.fuser.Fuser.chunks` fuses the whole recording once, keeping each
person's learned lengths as they stand when the person is last seen (the median of every
frame of theirs), and then holds every frame's estimate to them with the kernel's own
correction (:func:`~.kernel.bones.constrain_bones`: a bone outside the tolerance brought
inside, then pulled ``stiffness`` of the rest of the way; the two ends of a bone move in
proportion to their variances where the estimates carry them). A person's bones have one
set of lengths for the whole recording.

The first pass's estimates are kept in memory while they fit in :data:`KEEP_BYTES`; a longer
recording is fused twice, the second time only to be corrected: the tick loop is
deterministic, so both passes see the same people under the same ids.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
from numba import njit

from ..model.frames import FusedChunk
from ..model.skeletons import SkeletonDefinition
from .kernel.bones import constrain_bones

__all__ = ["KEEP_BYTES", "RecordingLengths", "hold_to_recording_lengths", "recording_lengths_pass"]

#: The first pass's estimates are kept in memory up to this size, counted over the person
#: slots in use (about three hours of one person of 25 joints at 30 Hz, half an hour of
#: six); past it, the recording is fused twice.
KEEP_BYTES = 256 * 2**20


class RecordingLengths:
    """Each person's bone lengths as the tick loop learned them over the whole recording.

    :meth:`see` is called with the kernel state after each chunk of ticks: every person slot
    that holds an id gives its learned lengths ``(N,)`` and how many samples they rest on,
    and a person's best-founded (most samples) lengths are kept. A slot keeps its person's
    learning until another person takes it, so a person is seen at their end unless the slot
    was taken again within the same chunk (then their lengths from an earlier chunk are used,
    or, if they lived within one chunk, their estimates are left as the tick loop made
    them).
    """

    def __init__(self) -> None:
        self._lengths: dict[int, np.ndarray] = {}
        self._samples: dict[int, int] = {}

    def see(self, kernel_state) -> None:
        """Take the learned lengths of every person in ``kernel_state``'s slots."""
        ids = kernel_state.people.person_ids
        bones = kernel_state.bones
        for p in np.flatnonzero(ids >= 0):
            person = int(ids[p])
            samples = int(bones.count[p].sum())
            if samples > self._samples.get(person, 0):
                self._samples[person] = samples
                self._lengths[person] = bones.learned[p].copy()

    def lengths(self) -> dict[int, np.ndarray]:
        """Person id -> ``(N,)`` metres (0 for a bone never learned)."""
        return dict(self._lengths)


#: Metres added to the bound on a bone not yet learned, so short bones (a hand's tip, a few
#: centimetres) keep room for trackers that place them differently.
UNLEARNED_SLACK = 0.05


def unlearned_bounds(skeleton: SkeletonDefinition, constraints) -> np.ndarray:
    """``(N,)`` metres: the longest each bone (``skeleton.bones`` order) may be before its
    length is learned: ``constraints.unlearned_bound`` times its typical adult length, plus
    :data:`UNLEARNED_SLACK`."""
    return (float(constraints.unlearned_bound) * skeleton.bone_lengths
            + UNLEARNED_SLACK).astype(np.float64)


def hold_to_recording_lengths(chunk: FusedChunk, lengths: dict[int, np.ndarray],
                              skeleton: SkeletonDefinition, constraints) -> FusedChunk:
    """``chunk``'s estimates, each person's held to their ``lengths`` (``(N,)`` metres per
    id) with :func:`~.kernel.bones.constrain_bones` and ``constraints``' tolerance, stiffness
    and sweeps. A joint's variance is its spread squared where the chunk carries spreads
    (a well-seen joint moves less), otherwise both ends of a bone move equally."""
    positions = chunk.positions.copy()
    known = np.array(sorted(lengths), np.int64)
    if known.size == 0 or positions.size == 0:
        return FusedChunk(chunk.times, positions, chunk.ids, chunk.spreads)
    table = np.stack([lengths[int(person)] for person in known])
    rows = np.searchsorted(known, chunk.ids).clip(0, known.size - 1)
    rows = np.where((chunk.ids >= 0) & (known[rows] == chunk.ids), rows, -1)
    spreads = chunk.spreads
    if spreads is None:
        spreads = np.full(positions.shape[:3], np.nan)
    _hold(positions, np.ascontiguousarray(spreads), rows.astype(np.int64), table,
          unlearned_bounds(skeleton, constraints), skeleton.bones.astype(np.int64),
          float(constraints.tolerance), float(constraints.stiffness), int(constraints.sweeps))
    return FusedChunk(chunk.times, positions, chunk.ids, chunk.spreads)


@njit(cache=True)
def _hold(positions, spreads, rows, table, bound, bones, tolerance, stiffness, sweeps):
    """Every tick and slot of ``positions`` ``(K, S, J, 3)`` with a row of ``table``
    (``rows`` ``(K, S)``, -1 none) constrained to its lengths, in place; the variances are
    ``spreads`` ``(K, S, J)`` squared when every joint estimated has one, else equal."""
    joints = positions.shape[2]
    covariance = np.zeros((joints, 6, 6))
    ok = np.zeros(joints, np.bool_)
    for k in range(positions.shape[0]):
        for s in range(positions.shape[1]):
            row = rows[k, s]
            if row < 0:
                continue
            weighted = True
            for j in range(joints):
                ok[j] = not (np.isnan(positions[k, s, j, 0]) or np.isnan(positions[k, s, j, 1])
                             or np.isnan(positions[k, s, j, 2]))
                if ok[j] and np.isnan(spreads[k, s, j]):
                    weighted = False
            for j in range(joints):
                variance = spreads[k, s, j] ** 2 if weighted and ok[j] else 1.0
                for a in range(3):
                    covariance[j, a, a] = variance
            constrain_bones(positions[k, s], covariance, ok, table[row], bound, bones,
                            tolerance, stiffness, sweeps)


def recording_lengths_pass(fuse_pass: Callable[[Callable | None], Iterator[FusedChunk]],
                           kernel_state: Callable[[], object], ticks: int,
                           skeleton: SkeletonDefinition, constraints,
                           progress=None,
                           amend: Callable[[], Callable[[FusedChunk], FusedChunk]] | None
                           = None) -> Iterator[FusedChunk]:
    """Fuse with lengths from the whole recording: ``fuse_pass(progress)`` runs the tick
    loop over the recording from the start (a fresh state each call), yielding its final
    chunks; ``kernel_state()`` is the state it advances (over ``ticks`` ticks). The first
    pass learns, the kept (or, once they pass :data:`KEEP_BYTES`, re-fused) estimates are
    held to what it learned. ``progress(done, total)`` counts the ticks of both passes when
    there are two (its total doubles when the first pass finds it cannot keep them).
    ``amend()``, called once the first pass is over, gives a correction each chunk goes
    through before its lengths are held (:func:`~.flips.mirror_before_flips`)."""
    keep, size = True, 0  # False once the first pass's estimates pass KEEP_BYTES

    def counted(offset: int):
        if progress is None:
            return None
        return lambda done, total: progress(offset + done, (1 if keep else 2) * total)

    learned = RecordingLengths()
    kept: list[FusedChunk] = []
    for chunk in fuse_pass(counted(0)):
        learned.see(kernel_state())
        if keep:
            slim = _slots_in_use(chunk)
            size += slim.positions.nbytes + (0 if slim.spreads is None else slim.spreads.nbytes)
            if size <= KEEP_BYTES:
                kept.append(slim)
            else:  # too much to keep: fused a second time, only to be corrected
                keep, kept = False, []
    learned.see(kernel_state())
    lengths = learned.lengths()
    fix = amend() if amend is not None else None
    second = kept if keep else fuse_pass(counted(ticks))
    for chunk in second:
        if fix is not None:
            chunk = fix(chunk)
        yield hold_to_recording_lengths(chunk, lengths, skeleton, constraints)


def _slots_in_use(chunk: FusedChunk) -> FusedChunk:
    """A copy of ``chunk`` (a one-tick block's output buffers are reused) with only the
    person slots someone holds in it: the tick loop has a slot for every person it could
    follow (``association.max_people``), and one person in six slots would keep six times
    the memory. Sinks and collectors go by person id, so the slots' numbering is free."""
    used = np.flatnonzero((chunk.ids >= 0).any(axis=0))
    return FusedChunk(chunk.times.copy(), chunk.positions[:, used], chunk.ids[:, used],
                      None if chunk.spreads is None else chunk.spreads[:, used])

