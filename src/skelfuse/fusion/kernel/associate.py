"""Stage 2 of a tick: which body of each camera is which person.

A camera keeps the body id it was matched to; a new body id goes to the nearest person
(pelvis on the floor, within ``association_gate`` metres) the camera does not see yet, else
starts a new person. A camera newly matched to a person it sees from behind expects that
person mirrored (a Kinect assumes it is faced), so its left/right flags start swapped.

Two people whose estimates coincide (:data:`DUPLICATE_DISTANCE`) and whom no camera tells
apart are one person followed twice (a camera's body whose first reports were beyond the
association gate started a person of its own): the newer is folded into the older.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .facing import label_facing

__all__ = ["DUPLICATE_DISTANCE", "DUPLICATE_JOINTS", "associate", "start_person"]

#: Two people are one followed twice when the mean distance between their estimates of the
#: joints both have is under this, metres (two bodies that close would overlap), ...
DUPLICATE_DISTANCE = 0.15
#: ... over at least this many joints, and no camera reports both.
DUPLICATE_JOINTS = 8


@njit(cache=True, no_cpython_wrapper=True)
def _anchor_people(t, tracks, people, topology, params, work):
    """Where each person is looked for: the pelvis estimate, or (after a short dropout)
    where it was last estimated."""
    init = tracks.init
    x = tracks.x
    people_alive = people.alive
    root_seen_time = people.root_seen_time
    root_seen = people.root_seen
    anchored = work.anchored
    anchor = work.anchor
    root = topology.root
    for p in range(people_alive.shape[0]):
        alive = people_alive[p]
        anchored[p] = alive and (init[p, root]
                                      or t - root_seen_time[p] <= params.timeout)
        if alive and init[p, root]:
            anchor[p, 0] = x[p, root, 0]
            anchor[p, 1] = x[p, root, 2]
        elif anchored[p]:
            anchor[p, 0] = root_seen[p, 0]
            anchor[p, 1] = root_seen[p, 1]


@njit(cache=True)
def _body_centre(positions, states):
    """Mean ``(x, z)`` of a body's reported joints ``(J, 3)``; ok False when none is."""
    cx, cz, n = 0.0, 0.0, 0
    for j in range(positions.shape[0]):
        if states[j] > 0:
            cx += positions[j, 0]
            cz += positions[j, 2]
            n += 1
    if n == 0:
        return 0.0, 0.0, False
    return cx / n, cz / n, True


@njit(cache=True, no_cpython_wrapper=True)
def _nearest_person(cx, cz, people, params, work):
    """The nearest anchored person not yet matched to this camera, within the gate; -1."""
    alive = people.alive
    taken = work.taken
    anchored = work.anchored
    anchor = work.anchor
    chosen = -1
    best = params.association_gate
    for p in range(alive.shape[0]):
        if not alive[p] or taken[p] or not anchored[p]:
            continue
        dx = cx - anchor[p, 0]
        dz = cz - anchor[p, 1]
        d = np.sqrt(dx * dx + dz * dz)
        if d < best:
            best = d
            chosen = p
    return chosen


@njit(cache=True, no_cpython_wrapper=True)
def _expect_labels(p, c, obs, tracks, labels, topology, params):
    """A camera just matched to person ``p``: its labels start swapped when it sees the
    person from behind."""
    x = tracks.x
    flags = labels.flags
    pending = labels.pending
    camera_positions = obs.camera_positions
    landmarks = topology.landmarks
    root = topology.root
    fx, fz, ok = label_facing(x[p], landmarks)
    behind = False
    if ok:
        vx = camera_positions[c, 0] - x[p, root, 0]
        vz = camera_positions[c, 2] - x[p, root, 2]
        behind = fx * vx + fz * vz < 0.0
    for i in range(flags.shape[2]):
        flags[p, c, i] = behind and params.auto_labels
        pending[p, c, i] = 0


@njit(cache=True, no_cpython_wrapper=True)
def start_person(p, t, tracks, people, labels, bones):
    """Person slot ``p`` becomes a new person at ``t``: a fresh id, nothing estimated."""
    init = tracks.init
    reject = tracks.reject
    offset = tracks.offset
    ramp = tracks.ramp
    untracked = tracks.untracked
    alive = people.alive
    person_ids = people.person_ids
    next_id = people.next_id
    root_seen = people.root_seen
    root_seen_time = people.root_seen_time
    frames = people.frames
    last_time = people.last_time
    assoc = people.assoc
    against = labels.against
    walk_velocity = labels.walk_velocity
    walk_from = labels.walk_from
    walk_started = labels.walk_started
    count = bones.count
    learned = bones.learned
    median_bin = bones.median_bin
    below_median = bones.below_median
    hist = bones.hist
    alive[p] = True
    person_ids[p] = next_id[0]
    next_id[0] += 1
    root_seen[p, 0] = 0.0
    root_seen[p, 1] = 0.0
    root_seen_time[p] = -1e300  # never estimated yet
    frames[p] = 0
    last_time[p] = t
    assoc[p, :] = -1
    against[p] = 0
    walk_velocity[p, :] = 0.0
    walk_from[p, :] = 0.0
    walk_started[p] = False
    init[p, :] = False
    reject[p, :] = 0
    offset[p] = 0.0
    ramp[p, :] = 0
    untracked[p, :] = 0
    count[p, :] = 0
    learned[p, :] = 0.0
    median_bin[p, :] = 0
    below_median[p, :] = 0.0
    hist[p] = 0.0


@njit(cache=True, no_cpython_wrapper=True)
def associate(k, t, obs, tracks, people, labels, bones, topology, params, work):
    """Match every camera's bodies at tick ``k`` to person slots: fills ``work.body_of``
    ``(P, C)`` (each camera's body slot of each person, -1 none) and marks the people seen."""
    offset = tracks.offset
    alive = people.alive
    assoc = people.assoc
    last_seen = people.last_seen
    flags = labels.flags
    pending = labels.pending
    body_of = work.body_of
    taken = work.taken
    anchored = work.anchored
    anchor = work.anchor
    body_ids = obs.body_ids
    positions = obs.positions
    states = obs.states
    body_of[:, :] = -1
    _anchor_people(t, tracks, people, topology, params, work)
    n_slots = body_ids.shape[2]
    for c in range(body_ids.shape[1]):
        taken[:] = False
        for b in range(n_slots):
            body = body_ids[k, c, b]
            if body < 0:
                continue
            cx, cz, ok = _body_centre(positions[k, c, b], states[k, c, b])
            if not ok:
                continue
            chosen = -1
            for p in range(alive.shape[0]):
                if alive[p] and assoc[p, c] == body and not taken[p]:
                    chosen = p
                    break
            if chosen < 0:
                chosen = _nearest_person(cx, cz, people, params, work)
                if chosen >= 0:
                    assoc[chosen, c] = body
                    offset[chosen, c] = 0.0
                    _expect_labels(chosen, c, obs, tracks, labels, topology, params)
            if chosen < 0:
                for p in range(alive.shape[0]):
                    if not alive[p]:
                        chosen = p
                        start_person(p, t, tracks, people, labels, bones)
                        assoc[p, c] = body
                        for i in range(flags.shape[2]):
                            flags[p, c, i] = False
                            pending[p, c, i] = 0
                        break
            if chosen >= 0:
                taken[chosen] = True
                body_of[chosen, c] = b
                last_seen[chosen] = t
                if not anchored[chosen]:
                    anchored[chosen] = True
                    anchor[chosen, 0] = cx
                    anchor[chosen, 1] = cz
    _fold_duplicates(tracks, people, labels, work)


@njit(cache=True, no_cpython_wrapper=True)
def _fold_duplicates(tracks, people, labels, work):
    """Fold each person followed twice into the older of the two (see the module
    docstring): the newer one's cameras, with their body ids, labels and offsets, go to the
    older, and the newer slot is freed."""
    alive = people.alive
    assoc = people.assoc
    body_of = work.body_of
    for q in range(alive.shape[0]):
        if not alive[q]:
            continue
        for p in range(alive.shape[0]):
            if p == q or not alive[p] or people.person_ids[p] > people.person_ids[q]:
                continue
            if _same_person(p, q, tracks, assoc):
                _fold(q, p, tracks, people, labels, body_of)
                break


@njit(cache=True, no_cpython_wrapper=True)
def _same_person(p, q, tracks, assoc):
    """Whether people ``p`` and ``q`` are one: no camera has a body for each, and their
    estimates coincide over enough joints."""
    for c in range(assoc.shape[1]):
        if assoc[p, c] >= 0 and assoc[q, c] >= 0:
            return False  # one camera sees two bodies: two people
    x, init = tracks.x, tracks.init
    total, n = 0.0, 0
    for j in range(x.shape[1]):
        if init[p, j] and init[q, j]:
            dx = x[p, j, 0] - x[q, j, 0]
            dy = x[p, j, 1] - x[q, j, 1]
            dz = x[p, j, 2] - x[q, j, 2]
            total += np.sqrt(dx * dx + dy * dy + dz * dz)
            n += 1
    return n >= DUPLICATE_JOINTS and total < DUPLICATE_DISTANCE * n


@njit(cache=True, no_cpython_wrapper=True)
def _fold(q, p, tracks, people, labels, body_of):
    """Person ``q``'s cameras go to person ``p``; ``q`` is no more."""
    assoc, offset = people.assoc, tracks.offset
    flags, pending = labels.flags, labels.pending
    for c in range(assoc.shape[1]):
        if assoc[q, c] < 0:
            continue
        assoc[p, c] = assoc[q, c]
        body_of[p, c] = body_of[q, c]
        # (element by element: an array-to-array assignment compiles numba's shape-error
        # path, two seconds of every first run)
        for j in range(offset.shape[2]):
            for a in range(3):
                offset[p, c, j, a] = offset[q, c, j, a]
        for i in range(flags.shape[2]):
            flags[p, c, i] = flags[q, c, i]
            pending[p, c, i] = pending[q, c, i]
        assoc[q, c] = -1
        body_of[q, c] = -1
    people.last_seen[p] = max(people.last_seen[p], people.last_seen[q])
    people.alive[q] = False
