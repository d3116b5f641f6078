"""Stage 1 of a tick: forget people nobody has seen for too long, and predict everyone
else's joints to the tick's time (thesis §2.6.1, the constant-velocity model of §2.4.2)."""

from __future__ import annotations

from numba import njit

from .copies import copy_joint_states
from .kalman import predict
from .types import FILTER_NONE

__all__ = ["predict_people"]


@njit(cache=True, no_cpython_wrapper=True)
def predict_people(k, t, tracks, people, topology, params, outputs, work):
    """Advance every live person slot to tick ``k`` at ``t`` seconds.

    A person unseen for ``params.timeout`` seconds is dropped. Each estimated joint's state
    and covariance are predicted over the time since the person's last tick
    (``work.dt[p]``, seconds); the predicted positions go to ``work.predicted_x``/``_pc`` for
    the one-frame fixed-lag smoother, and, when the offline smoother asked for them, to
    ``outputs.predicted_*``. With no filter there is nothing to predict: each tick's
    estimate is that tick's measurements alone."""
    x = tracks.x
    init = tracks.init
    pc = tracks.pc
    assoc = people.assoc
    alive = people.alive
    last_seen = people.last_seen
    last_time = people.last_time
    store = outputs.store
    dts = outputs.dts
    outputs_predicted_x = outputs.predicted_x
    outputs_predicted_pc = outputs.predicted_pc
    work_dt = work.dt
    work_predicted_x = work.predicted_x
    work_predicted_pc = work.predicted_pc
    process_noise = topology.process_noise
    n_cams = assoc.shape[1]
    n_joints = x.shape[1]
    for p in range(alive.shape[0]):
        if not alive[p]:
            continue
        if t - last_seen[p] > params.timeout:
            alive[p] = False
            for c in range(n_cams):
                assoc[p, c] = -1
            continue
        dt = t - last_time[p]
        work_dt[p] = dt
        if store:
            dts[k, p] = dt
        if dt > 0:
            if params.filter != FILTER_NONE:
                for j in range(n_joints):
                    if init[p, j]:
                        predict(x[p, j], pc[p, j], dt,
                                process_noise[j], params.zero_velocity)
            last_time[p] = t
        for j in range(n_joints):
            for a in range(3):
                work_predicted_x[p, j, a] = x[p, j, a]
                for b in range(3):
                    work_predicted_pc[p, j, a, b] = pc[p, j, a, b]
        if store:
            copy_joint_states(outputs_predicted_x[k, p], outputs_predicted_pc[k, p], x[p], pc[p])
