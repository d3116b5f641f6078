"""Stage 8 of a tick, per person: is the estimate as a whole mirrored?

An estimate that locked onto a camera seeing the person's back has its left and right
swapped throughout. Evidence against the labels: the toes (or bent knees) point backwards
(:func:`~.facing.mirrored_by_feet`), or the person walks briskly backwards (people walk
forwards). A leaky count adds evidence against and takes away evidence for; at
``flip_after`` the estimate, its clouds and every camera's label flags are swapped. A young
estimate took its labels from one frame's guess, so it turns on less evidence.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .facing import label_facing, mirrored_by_feet, swap_rows, swap_sides

__all__ = ["check_mirrored", "follow_walk", "mirror_held"]

#: Ticks over which a young person's smoothed walk is scaled back up for its start from
#: rest; past them the weight its ticks have had differs from 1 by under 1e-5 (at the
#: default walk_smoothing, 0.2), so the correction is left out.
YOUNG_WALK_TICKS = 60


@njit(cache=True, no_cpython_wrapper=True)
def follow_walk(p, tracks, labels, topology, params, dt):
    """Smooth the pelvis's velocity on the floor into ``labels.walk_velocity[p]`` (m/s)."""
    init = tracks.init
    x = tracks.x
    walk_started = labels.walk_started
    walk_velocity = labels.walk_velocity
    walk_from = labels.walk_from
    root = topology.root
    if not init[p, root]:
        return
    if walk_started[p] and dt > 0.0:
        gain = params.walk_smoothing / dt
        keep = 1.0 - params.walk_smoothing
        walk_velocity[p, 0] = keep * walk_velocity[p, 0] + gain * (
            x[p, root, 0] - walk_from[p, 0])
        walk_velocity[p, 1] = keep * walk_velocity[p, 1] + gain * (
            x[p, root, 2] - walk_from[p, 1])
    walk_started[p] = True
    walk_from[p, 0] = x[p, root, 0]
    walk_from[p, 1] = x[p, root, 2]


@njit(cache=True, no_cpython_wrapper=True)
def _evidence(p, tracks, people, labels, topology, params):
    """+1 per sign that the estimate is mirrored, -1 per sign that it is not."""
    init = tracks.init
    x = tracks.x
    walk_velocity = labels.walk_velocity
    landmarks = topology.landmarks
    marks = landmarks
    # the toes and knees need the legs estimated; the walk only the hips and shoulders,
    # whose labels give the facing it is held against
    torso = True
    for i in range(4):
        if not init[p, marks[i]]:
            torso = False
    complete = torso
    for i in range(4, 10):
        if not init[p, marks[i]]:
            complete = False
    verdict = mirrored_by_feet(x[p], marks) if complete else 0
    vx, vz = walk_velocity[p, 0], walk_velocity[p, 1]
    # the smoothed walk starts from rest: over a young person's first ticks it is scaled
    # back up by the weight its ticks have had so far (as a running mean would)
    updates = people.frames[p] - 1
    if 0 < updates < YOUNG_WALK_TICKS:
        weight = 1.0 - (1.0 - params.walk_smoothing) ** updates
        vx, vz = vx / weight, vz / weight
    speed = np.sqrt(vx * vx + vz * vz)
    lx, lz, ok_labels = label_facing(x[p], marks)
    if torso and ok_labels and speed > params.walk_speed:
        cosine = (lx * vx + lz * vz) / speed
        if cosine < -params.walk_cosine:
            verdict += 1
        elif cosine > params.walk_cosine:
            verdict -= 1
    return verdict


@njit(cache=True, no_cpython_wrapper=True)
def check_mirrored(p, tracks, people, labels, topology, params, dt):
    """Weigh this tick's evidence that person ``p``'s estimate is mirrored, and swap it
    when the count reaches its threshold (returns whether it did: the particle clouds are
    then swapped too). ``dt`` seconds since the person's last tick."""
    x = tracks.x
    pc = tracks.pc
    init = tracks.init
    last_obs = tracks.last_obs
    offset = tracks.offset
    ramp = tracks.ramp
    untracked = tracks.untracked
    frames = people.frames
    against = labels.against
    flags = labels.flags
    pending = labels.pending
    mirror = topology.mirror
    follow_walk(p, tracks, labels, topology, params, dt)
    against[p] = max(0, against[p] + _evidence(p, tracks, people, labels, topology,
                                                             params))
    needed = params.flip_after
    if frames[p] < params.young_frames:  # its first frames: every mirrored one shows
        needed = min(needed, 2)
    elif frames[p] < params.settling_frames:
        needed = max(3, needed // 3)
    if against[p] < needed:
        return False
    against[p] = 0
    swap_sides(x[p], pc[p], init[p], last_obs[p], offset[p],
               ramp[p], untracked[p], mirror)
    for c in range(flags.shape[1]):
        for i in range(flags.shape[2]):
            flags[p, c, i] = not flags[p, c, i]
            pending[p, c, i] = 0
    return True


@njit(cache=True, no_cpython_wrapper=True)
def mirror_held(k, p, lag, outputs, tick, mirror, same):
    """Person ``p``'s estimate was just swapped as a whole at tick ``k``: what the tick
    still holds of the estimate before the swap is swapped with it, so that it is all in
    the new labels. That is the previous tick kept for the one-frame lag (it was mirrored
    too: smoothed with the swapped tick as it was, it came out as neither), this tick's
    prediction from it, and, for the smoother, the filtered and predicted states stored
    at this tick. ``same``: the tick kept for the lag is of this person (not of one who
    held the slot before)."""
    joints = lag.x.shape[1]
    if same:
        swap_rows(lag.x[p], mirror)
        swap_rows(lag.pc[p].reshape((joints, 36)), mirror)
        ok = lag.ok[p]
        for j in range(joints):
            jm = mirror[j]
            if jm > j:
                flag = ok[j]
                ok[j] = ok[jm]
                ok[jm] = flag
    swap_rows(tick.predicted_x[p], mirror)
    swap_rows(tick.predicted_pc[p].reshape((joints, 9)), mirror)
    if outputs.store:
        swap_rows(outputs.filtered_x[k, p], mirror)
        swap_rows(outputs.filtered_pc[k, p].reshape((joints, 36)), mirror)
        swap_rows(outputs.predicted_x[k, p], mirror)
        swap_rows(outputs.predicted_pc[k, p].reshape((joints, 36)), mirror)
