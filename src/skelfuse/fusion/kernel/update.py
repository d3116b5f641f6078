"""Stage 6 of a tick, per joint: the measurement updates the joint's estimate.

A joint not yet estimated (or restarting) starts at the measurement, still, with the
measurement's covariance and ``velocity_variance`` on its velocity. Otherwise the Kalman
filter updates it (``sequential``: once per kept camera, thesis §2.8.1), or the particle
cloud is weighed with the fused measurement (:mod:`skelfuse.fusion.particles`, after the
joint loop), or, with no filter, the measurement is the estimate. A joint re-acquired after
a gap (or restarted) moves to its reports over ``reacquire_frames`` frames, not in one jump.
Each camera's offset then follows its report (:mod:`.offsets`).
"""

from __future__ import annotations

from numba import njit

from .kalman import inverse3, update
from .offsets import follow_offsets
from .types import FILTER_NONE, FILTER_PARTICLE, RULE_SEQUENTIAL

__all__ = ["measure_joint", "start_joint", "teach_offsets"]


@njit(cache=True)
def start_joint(x, pc, z, r, params):
    """A joint's state ``x`` ``(6,)`` and covariance ``pc`` ``(6, 6)`` start at the
    measurement ``z`` ``(3,)`` m, covariance ``r`` ``(3, 3)``, at rest."""
    for a in range(6):
        x[a] = z[a] if a < 3 else 0.0
        for b in range(6):
            pc[a, b] = 0.0
    for a in range(3):
        for b in range(3):
            pc[a, b] = r[a, b]
        if not params.zero_velocity:
            pc[3 + a, 3 + a] = params.velocity_variance


@njit(cache=True)
def _ramp(x, pc, x_old, ramp, j, restart, particle, share, old):
    """Re-acquisition: take only a share of the move this tick."""
    part = 1.0 / ramp[j]
    if particle:  # once the clouds have moved
        share[j] = part
        for a in range(6):
            old[j, a] = x_old[a]
    else:
        for a in range(3):
            moved = x[a] - x_old[a]
            x[a] = x_old[a] + part * moved
            if restart:
                # a restart starts afresh: its velocity stays zero (the old one was wrong),
                # and its covariance covers the part of the move not yet taken; else the
                # next update reads that part as a surprise, swings the velocity, and with
                # precise reports the gate lets the joint run away
                pc[a, a] += ((1.0 - part) * moved) ** 2
            else:
                x[3 + a] = x_old[3 + a] + part * (x[3 + a] - x_old[3 + a])
    ramp[j] -= 1


@njit(cache=True)
def _update(x, pc, z, r, params, first, keep, z_cam, r_cam, work3, inv3, gain, j, mode,
            cloud_z, cloud_info):
    """The joint's state ``x`` ``(6,)``, ``pc`` ``(6, 6)`` after the measurement ``z``, ``r``:
    started afresh (``first``), left to its particle cloud, or a Kalman update."""
    if first or params.filter == FILTER_NONE:
        start_joint(x, pc, z, r, params)
        mode[j] = 3
    elif params.filter == FILTER_PARTICLE:  # the cloud weighs it, after the joint loop
        mode[j] = 2
        for a in range(3):
            cloud_z[j, a] = z[a]
        inverse3(r, cloud_info[j])
    elif params.rule == RULE_SEQUENTIAL:
        for c in range(keep.shape[0]):
            if keep[c]:
                update(x, pc, z_cam[c], r_cam[c], work3, inv3, gain)
    else:
        update(x, pc, z, r, work3, inv3, gain)


@njit(cache=True)
def measure_joint(t, j, x, pc, init, ramp, last_obs, untracked, tracked_now, measured, params,
                  restart, any_tracked, tracked_kept, gap, z, r, x_old, keep, z_cam, r_cam,
                  work3, inv3, gain, mode, cloud_z, cloud_info, share, old):
    """Update one person's joint ``j`` with the fused measurement ``z`` ``(3,)`` m, ``r``
    ``(3, 3)`` at ``t`` seconds. ``x`` ``(J, 6)``, ``pc`` ``(J, 6, 6)``, ``init``,
    ``ramp``, ``last_obs``, ``untracked``, ``tracked_now`` ``(J,)``, ``measured``
    ``(J, 3)`` are the person's; ``gap`` the frames since a tracked report was last taken;
    ``mode``, ``cloud_z``, ``cloud_info`` tell the particle clouds what to do, ``share``,
    ``old`` a re-acquisition's move (particles)."""
    for a in range(3):
        measured[j, a] = z[a]
    was_init = init[j]
    if was_init:
        for a in range(6):
            x_old[a] = x[j, a]
    _update(x[j], pc[j], z, r, params, not was_init or restart, keep, z_cam, r_cam, work3,
            inv3, gain, j, mode, cloud_z, cloud_info)
    init[j] = True
    if was_init and params.reacquire_frames > 1:
        if ramp[j] == 0 and (restart or (any_tracked and tracked_kept and gap >= 2)):
            ramp[j] = params.reacquire_frames
        if ramp[j] > 0:
            _ramp(x[j], pc[j], x_old, ramp, j, restart, params.filter == FILTER_PARTICLE,
                  share, old)
    last_obs[j] = t
    if any_tracked and (tracked_kept or restart):
        untracked[j] = 0
        tracked_now[j] = True


@njit(cache=True)
def teach_offsets(offset_j, restart, alpha, keep, used, tracked, teach, z_raw, raw_z, limit):
    """Each camera's offset of the joint (``offset_j`` ``(C, 3)``) follows its report; only
    tracked reports that passed teach (an inferred guess errs anyhow)."""
    for c in range(keep.shape[0]):
        teach[c] = keep[c] and used[c] and tracked[c]
    follow_offsets(offset_j, teach, z_raw, raw_z, restart, alpha, limit)
