"""Stage 9 of a tick, per person: what the tick outputs, and the one-frame fixed lag.

A joint is output while it was measured within ``max_prediction`` seconds and its position
variance stays under ``max_variance``; else it is forgotten until a report starts it again.
With each estimate goes its spread, the RMS per-axis standard deviation of its position
(the Kalman covariance, the particle cloud's, or with no filter the measurement's).
The previous tick's estimate, smoothed with this tick's (one Rauch–Tung–Striebel step,
:func:`~.kalman.smooth_previous`) and bone-constrained, is the fixed-lag output.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .bones import constrain_bones
from .glitches import far_joints
from .kalman import smooth_previous
from .types import FILTER_NONE

__all__ = ["emit", "emit_absent"]


@njit(cache=True, no_cpython_wrapper=True)
def _drop_impossible(pose, core, radius, seen, far):
    """Joints of ``pose`` ``(1, J, 3)`` further than ``radius`` from the middle of the body
    become NaN: no person has such a joint (a filter lost under extreme settings)."""
    for j in range(pose.shape[1]):
        seen[0, j] = not np.isnan(pose[0, j, 0])
        far[0, j] = False
    far_joints(pose, seen, core, radius, far)
    for j in range(pose.shape[1]):
        if far[0, j]:
            for a in range(3):
                pose[0, j, a] = np.nan


@njit(cache=True, no_cpython_wrapper=True)
def _spread(pc):
    """RMS per-axis standard deviation (m) of a position covariance ``pc[:3, :3]``."""
    return np.sqrt(max(pc[0, 0] + pc[1, 1] + pc[2, 2], 0.0) / 3.0)


@njit(cache=True, no_cpython_wrapper=True)
def _blank_spreads(pose, spreads):
    """No spread where ``pose`` ``(J, 3)`` has no joint (forgotten, or dropped as
    impossible)."""
    for j in range(pose.shape[0]):
        if np.isnan(pose[j, 0]):
            spreads[j] = np.nan


@njit(cache=True, no_cpython_wrapper=True)
def emit_absent(k, p, lag, outputs, topology, params, cloud):
    """Slot ``p`` holds nobody at tick ``k``: no estimate, and the lagged output is the
    previous tick's estimate as it was (nothing follows it to smooth with)."""
    lag_person_ids = lag.person_ids
    ok = lag.ok
    x = lag.x
    outputs_person_ids = outputs.person_ids
    lagged_ids = outputs.lagged_ids
    positions = outputs.positions
    lagged = outputs.lagged
    outputs_person_ids[k, p] = -1
    lagged_ids[k, p] = lag_person_ids[p]
    for j in range(ok.shape[1]):
        for a in range(3):
            positions[k, p, j, a] = np.nan
            lagged[k, p, j, a] = x[p, j, a] if ok[p, j] else np.nan
        outputs.spreads[k, p, j] = np.nan
        outputs.lagged_spreads[k, p, j] = _spread(lag.pc[p, j]) if ok[p, j] else np.nan
        ok[p, j] = False
    _drop_impossible(lagged[k, p:p + 1], topology.core, params.body_radius, cloud.seen,
                     cloud.far)
    _blank_spreads(lagged[k, p], outputs.lagged_spreads[k, p])
    lag_person_ids[p] = -1


@njit(cache=True, no_cpython_wrapper=True)
def _forget_stale(t, p, tracks, params):
    """Drop joints predicted too long, or too uncertain, to be worth showing."""
    init = tracks.init
    last_obs = tracks.last_obs
    tracks_pc = tracks.pc
    for j in range(init.shape[1]):
        if init[p, j] and t - last_obs[p, j] > params.max_prediction:
            init[p, j] = False
        pc = tracks_pc[p, j]
        if init[p, j] and t > last_obs[p, j] and (
                pc[0, 0] + pc[1, 1] + pc[2, 2] > params.max_variance):
            init[p, j] = False


@njit(cache=True, no_cpython_wrapper=True)
def emit(k, t, p, tracks, people, bones, lag, topology, params, outputs, tick, linear, cloud):
    """Write person ``p``'s estimate at tick ``k`` (``t`` seconds) and the previous tick's
    smoothed one to ``outputs``, and remember this tick for the next one's smoothing."""
    init = tracks.init
    tracks_x = tracks.x
    tracks_pc = tracks.pc
    root_seen = people.root_seen
    root_seen_time = people.root_seen_time
    people_person_ids = people.person_ids
    learned = bones.learned
    lag_person_ids = lag.person_ids
    lag_x = lag.x
    lag_pc = lag.pc
    ok = lag.ok
    positions = outputs.positions
    lagged_ids = outputs.lagged_ids
    lagged = outputs.lagged
    predicted_x = tick.predicted_x
    predicted_pc = tick.predicted_pc
    dt = tick.dt
    cross = linear.cross
    inv3 = linear.inv3
    gain3 = linear.gain3
    topology_bones = topology.bones
    root = topology.root
    if init[p, root]:
        root_seen[p, 0] = tracks_x[p, root, 0]
        root_seen[p, 1] = tracks_x[p, root, 2]
        root_seen_time[p] = t
    _forget_stale(t, p, tracks, params)
    spreads = outputs.spreads
    lagged_spreads = outputs.lagged_spreads
    for j in range(init.shape[1]):
        for a in range(3):
            positions[k, p, j, a] = tracks_x[p, j, a] if init[p, j] else np.nan
        spreads[k, p, j] = _spread(tracks_pc[p, j]) if init[p, j] else np.nan
        lagged_spreads[k, p, j] = _spread(lag_pc[p, j]) if ok[p, j] else np.nan
    lagged_ids[k, p] = lag_person_ids[p]
    # with no filter there is no motion model to smooth with: the previous tick as it was
    same = lag_person_ids[p] == people_person_ids[p] and params.filter != FILTER_NONE
    smooth_previous(lagged[k, p], lag_x[p], lag_pc[p], ok[p], same, tracks_x[p],
                    init[p], predicted_x[p], predicted_pc[p], dt[p],
                    params.zero_velocity, cross, inv3, gain3)
    if params.constrain:
        constrain_bones(lagged[k, p], lag_pc[p], ok[p], learned[p], topology.bone_bound,
                        topology_bones, params.tolerance, params.stiffness, params.sweeps)
    _drop_impossible(positions[k, p:p + 1], topology.core, params.body_radius, cloud.seen,
                     cloud.far)
    _drop_impossible(lagged[k, p:p + 1], topology.core, params.body_radius, cloud.seen,
                     cloud.far)
    _blank_spreads(positions[k, p], spreads[k, p])
    _blank_spreads(lagged[k, p], lagged_spreads[k, p])
    lag_person_ids[p] = people_person_ids[p]
    for j in range(init.shape[1]):
        ok[p, j] = init[p, j]
        for a in range(6):
            lag_x[p, j, a] = tracks_x[p, j, a]
            for b in range(6):
                lag_pc[p, j, a, b] = tracks_pc[p, j, a, b]
