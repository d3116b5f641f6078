"""Stage 7 of a tick, per person: forget impossible joints, learn bone lengths, constrain.

A joint estimated where no body reaches (further than ``body_radius`` from the torso: a
filter that lost its way under extreme settings) is forgotten before it can drag its bones;
the next report starts it afresh. Bone lengths are learned from frames with both ends
tracked (the fused measurements, not the constrained estimate, which would only confirm
itself) and the estimate is corrected towards them (:mod:`.bones`). With particles, each
cloud follows its corrected estimate.
"""

from __future__ import annotations

from numba import njit

from .bones import constrain_bones, learn_bone_lengths
from .glitches import far_joints

__all__ = ["constrain_person"]


@njit(cache=True, no_cpython_wrapper=True)
def _forget_far_joints(p, tracks, topology, params, cloud):
    x = tracks.x
    init = tracks.init
    far = cloud.far
    core = topology.core
    far[:, :] = False
    # the positions in a contiguous (1, J, 3) copy, as emit hands far_joints its poses:
    # one compiled signature instead of two (cloud.moved is scratch until
    # constrain_person resets it, right after)
    pose = cloud.moved
    for j in range(init.shape[1]):
        for a in range(3):
            pose[j, a] = x[p, j, a]
    far_joints(pose.reshape((1, pose.shape[0], 3)), init[p:p + 1], core, params.body_radius,
               far)
    for j in range(init.shape[1]):
        if far[0, j]:
            init[p, j] = False


@njit(cache=True, no_cpython_wrapper=True)
def constrain_person(p, tracks, people, bones, topology, params, tick, cloud):
    """Person ``p``'s estimate after this tick's updates: impossible joints forgotten,
    bones learned and constrained (in place in ``tracks``); ``cloud.moved`` ``(J, 3)``
    receives how far the constraints moved each joint (the particle clouds follow)."""
    x = tracks.x
    frames = people.frames
    moved = cloud.moved
    _forget_far_joints(p, tracks, topology, params, cloud)
    moved[:, :] = 0.0
    frames[p] += 1  # (the mirror check's young and settling estimates count it too)
    if not params.constrain:
        return
    learn_bone_lengths(bones.hist[p], bones.count[p], bones.median_bin[p],
                       bones.below_median[p], bones.learned[p], tick.measured[p],
                       tick.tracked_now[p], topology.bones, frames[p],
                       params.min_samples, params.update_every)
    for j in range(x.shape[1]):  # the positions before, then what the constraints changed
        for a in range(3):
            moved[j, a] = x[p, j, a]
    constrain_bones(x[p], tracks.pc[p], tracks.init[p], bones.learned[p], topology.bone_bound,
                    topology.bones, params.tolerance, params.stiffness, params.sweeps)
    for j in range(x.shape[1]):
        for a in range(3):
            moved[j, a] = x[p, j, a] - moved[j, a]
