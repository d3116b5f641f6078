"""Left/right labels of every camera against the estimate (thesis §2.8.3, method 2), numba.

A Kinect assumes the person faces it, so a camera that sees the back reports the skeleton
mirrored. Each camera's labels are compared with the current estimate, all of the camera's
left/right pairs deciding together (a tracker mirrors a whole skeleton), and a swap must win
by a margin on ``hysteresis`` frames running. A person not yet estimated takes the labels of
the best camera whose labels agree with where its toes point.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .facing import mirrored_by_feet

__all__ = ["best_per_side", "relabel"]


@njit(cache=True)
def relabel(obs, states, scores, body_of, flags, pending, offset, x, init, best_cam, pairs4,
            pair_of, pair_index, margin, hysteresis):
    """Update one person's per-camera label flags ``flags`` ``(C, pairs)`` (True: swapped)
    and hysteresis counts ``pending`` at one tick. ``obs`` ``(C, B, J, 3)`` world positions,
    ``states`` ``(C, B, J)``, ``scores`` ``(C, B)`` are the tick's reports, ``body_of`` ``(C,)``
    which body of each camera is this person (-1: none); ``x`` ``(J, 6)`` and ``init`` the
    estimate; a camera whose labels flip forgets its offsets ``offset`` ``(C, J, 3)`` of
    left/right joints."""
    fresh = True
    for j in range(x.shape[0]):
        if init[j]:
            fresh = False
            break
    reference = best_cam
    if fresh:
        # prefer the best camera whose labels agree with its toes (it sees the
        # front); a camera behind the person reports it mirrored
        reference, reference_score, reference_mirrored = -1, -1.0, False
        for c in range(body_of.shape[0]):
            b = body_of[c]
            if b < 0:
                continue
            verdict = mirrored_by_feet(obs[c, b], pairs4)
            score = scores[c, b] + (1.0 if verdict < 0 else 0.0)
            if score > reference_score:
                reference, reference_score = c, score
                reference_mirrored = verdict > 0
        for i in range(pair_of.shape[0]):
            flags[reference, i] = reference_mirrored
            pending[reference, i] = 0
    bb = body_of[reference]
    for c in range(body_of.shape[0]):
        b = body_of[c]
        if b < 0 or (fresh and c == reference):
            continue
        total_straight, total_crossed = 0.0, 0.0
        n_compared = 0
        for i in range(pair_of.shape[0]):
            left = pair_of[i, 0]
            right = pair_of[i, 1]
            if states[c, b, left] == 0 or states[c, b, right] == 0:
                continue
            if fresh:
                if states[reference, bb, left] == 0 or \
                        states[reference, bb, right] == 0:
                    continue
                swap = flags[reference, i]
                rl = obs[reference, bb, right if swap else left]
                rr = obs[reference, bb, left if swap else right]
            elif init[left] and init[right]:
                rl = x[left, :3]
                rr = x[right, :3]
            else:
                continue
            ol = obs[c, b, left]
            orr = obs[c, b, right]
            straight = (np.sqrt(((ol - rl) ** 2).sum())
                        + np.sqrt(((orr - rr) ** 2).sum()))
            crossed = (np.sqrt(((ol - rr) ** 2).sum())
                       + np.sqrt(((orr - rl) ** 2).sum()))
            total_straight += straight
            total_crossed += crossed
            n_compared += 1
        if fresh:
            mirrored = total_crossed < total_straight
            for i in range(pair_of.shape[0]):
                flags[c, i] = mirrored
                pending[c, i] = 0
        elif n_compared > 0:
            # a tracker mirrors a whole skeleton: the camera's pairs decide
            # together, which no single noisy pair can sway
            if flags[c, 0]:
                current, other = total_crossed, total_straight
            else:
                current, other = total_straight, total_crossed
            if other < current - margin * np.sqrt(n_compared):
                pending[c, 0] += 1
                if pending[c, 0] >= hysteresis:
                    flipped = not flags[c, 0]
                    for i in range(pair_of.shape[0]):
                        flags[c, i] = flipped
                    pending[c, 0] = 0
                    # what it learned of the relabelled joints no longer holds
                    for jj in range(x.shape[0]):
                        if pair_index[jj] >= 0:
                            offset[c, jj] = 0.0
            else:
                pending[c, 0] = 0


@njit(cache=True)
def best_per_side(states, body_of, flags, sides, pair_index, mirror):
    """The thesis's extended best-camera rule: for one person, the camera tracking the most
    left joints and the one tracking the most right joints, each camera's labels read as
    fixed by ``flags`` ``(C, pairs)``. ``states`` ``(C, B, J)`` this tick's tracking states,
    ``body_of`` ``(C,)`` the person's body in each camera (-1: none), ``sides`` ``(J,)``
    0 centre, 1 left, 2 right. Returns (left camera, right camera), -1 where none."""
    best_left, best_right = -1, -1
    most_left, most_right = -1, -1
    for c in range(states.shape[0]):
        b = body_of[c]
        if b < 0:
            continue
        n_left, n_right = 0, 0
        for j in range(states.shape[2]):
            src = j
            if pair_index[j] >= 0 and flags[c, pair_index[j]]:
                src = mirror[j]
            if states[c, b, src] == 2:
                if sides[j] == 1:
                    n_left += 1
                elif sides[j] == 2:
                    n_right += 1
        if n_left > most_left:
            most_left = n_left
            best_left = c
        if n_right > most_right:
            most_right = n_right
            best_right = c
    return best_left, best_right
