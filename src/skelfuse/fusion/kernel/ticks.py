"""The compiled tick loop: every stage of fusion, one tick after another, batched over people
and joints (numba).

:func:`fuse_ticks` advances the fusion state over ``K`` ticks of prepared observations
(:class:`~skelfuse.fusion.observe.Observations`). Online, ``Fuser.step`` calls it with one
tick; offline, ``Fuser.chunks`` calls it with a chunk of ticks at a time: the same compiled
computation, so online and offline agree to the last bit.

Per tick: :func:`~.predict.predict_people`, :func:`~.associate.associate`; per person:
:func:`~.labels.relabel` (each camera's left/right labels), then per joint
:func:`~.reports.camera_reports`, :func:`~.reports.choose_reports` (the rule's pick),
:func:`~.gate.gate_reports`, :func:`~.combine.combine`, :func:`~.update.measure_joint`; then
the particle clouds (:func:`~skelfuse.fusion.particles.advance_person`),
:func:`~.constrain.constrain_person`, :func:`~.mirror.check_mirrored` and
:func:`~.emit.emit`.

Per joint the state is ``(position, velocity)``, 6 numbers, with a 6×6 covariance; a
zero-velocity model keeps the velocity at zero. Formulas: the Kalman filter of thesis §2.6.1
with the constant-velocity model of §2.4.2 (continuous white-noise acceleration, Bar-Shalom
et al. 2001, §6.2); information-weighted fusion of independent measurements (the
inverse-covariance form of thesis §2.8.1).

Two entry points share this one loop: with ``clouds`` None (the Kalman filter, or none) numba
prunes every particle branch at compile time, so a Kalman user never compiles particle code;
with a :class:`~.types.Clouds` tuple the particle filter runs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..particles import advance_person, follow_moves, swap_clouds
from .associate import associate
from .borrow import borrowed
from .combine import combine
from .constrain import constrain_person
from .copies import copy_joint_states
from .emit import emit, emit_absent
from .facing import label_facing
from .gate import gate_reports
from .labels import best_per_side, relabel
from .mirror import check_mirrored, mirror_held
from .predict import predict_people
from .reports import camera_reports, choose_reports
from .types import RULE_EXTENDED_BEST
from .update import measure_joint, teach_offsets

__all__ = ["fuse_ticks"]


@njit(cache=True)
def _best_camera(scores, body_of):
    """The person's best camera: the one whose body tracks the most joints (-1: none);
    ``scores`` ``(C, B)`` the tick's, ``body_of`` ``(C,)`` the person's bodies."""
    best_cam, best_score = -1, -1.0
    for c in range(body_of.shape[0]):
        b = body_of[c]
        if b >= 0 and scores[c, b] > best_score:
            best_score = scores[c, b]
            best_cam = c
    return best_cam


@njit(cache=True, no_cpython_wrapper=True)
def _facing(x, init, topology):
    """The person's facing direction on the floor from the hips' and shoulders' labels:
    ``(fx, fz, known)``."""
    fx, fz, known = label_facing(x, topology.landmarks)
    for i in range(4):
        if not init[topology.landmarks[i]]:
            known = False
    return fx, fz, known


@njit(cache=True, no_cpython_wrapper=True)
def _offset_share(dt, params):
    """How far each camera's offsets move this tick (-1: offsets off)."""
    if params.offset_time <= 0.0:
        return -1.0
    if dt <= 0.0:
        return 0.0
    return 1.0 - np.exp(-dt / params.offset_time)


@njit(cache=True, no_cpython_wrapper=True)
def _fuse_joints(k, t, p, obs, tracks, labels, topology, params, best, work):
    """Every joint of person ``p`` at tick ``k``: reports, the rule's pick, gate, combine,
    update, offsets.

    The per-joint stages take plain arrays, sliced here once per person: a named tuple
    handed to a function inside the joint loop costs an atomic reference count per field
    per call, which made the loop twice as slow."""
    tick, rep, lin, cloud = work.tick, work.reports, work.linear, work.cloud
    states, positions, sigmas = obs.states[k], obs.positions[k], obs.sigmas[k]
    scores, cameras = obs.scores[k], obs.camera_positions
    body_of, flags = tick.body_of[p], labels.flags[p]
    x, pc, init, reject = tracks.x[p], tracks.pc[p], tracks.init[p], tracks.reject[p]
    untracked, ramp, offset = tracks.untracked[p], tracks.ramp[p], tracks.offset[p]
    last_obs, measured, tracked_now = tracks.last_obs[p], tick.measured[p], tick.tracked_now[p]
    used, keep, source, tracked, teach = rep.used, rep.keep, rep.source, rep.tracked, rep.teach
    z_raw, z_cam, r_cam, d2 = rep.z_raw, rep.z_cam, rep.r_cam, rep.d2
    z, raw_z, r, x_old = lin.z, lin.raw_z, lin.r, lin.x_old
    info, info_z, work3, inv3, gain = lin.info, lin.info_z, lin.work3, lin.inv3, lin.gain
    mode, cloud_z, cloud_info = cloud.mode, cloud.z, cloud.info
    share, old = cloud.share, cloud.old
    gate, sides, pair_index, mirror = topology.gate, topology.sides, topology.pair_index, \
        topology.mirror
    root = topology.root
    facing = _facing(x, init, topology)
    alpha = _offset_share(tick.dt[p], params)
    for j in range(x.shape[0]):
        gap = untracked[j]  # frames since a tracked report was last taken
        untracked[j] += 1
        gating = params.gating and ramp[j] == 0
        any_tracked = camera_reports(j, pair_index[j], mirror[j], root, states, positions,
                                     sigmas, cameras, body_of, flags, offset, x, params,
                                     facing, used, source, tracked, z_raw, z_cam, r_cam)
        if choose_reports(sides[j], states, scores, body_of, params, any_tracked, best, used,
                          source) == 0:
            continue
        measure, restart, tracked_kept = gate_reports(
            x[j], pc[j], init[j], reject, j, states, body_of, gate[j], params, any_tracked,
            gating, used, keep, source, z_cam, r_cam, d2, work3, inv3)
        if not measure or not combine(best[0], params, keep, z_cam, z_raw, r_cam, z, raw_z, r,
                                      info, info_z, inv3):
            continue
        measure_joint(t, j, x, pc, init, ramp, last_obs, untracked, tracked_now, measured,
                      params, restart, any_tracked, tracked_kept, gap, z, r, x_old, keep, z_cam,
                      r_cam, work3, inv3, gain, mode, cloud_z, cloud_info, share, old)
        teach_offsets(offset[:, j], restart, alpha, keep, used, tracked, teach, z_raw, raw_z,
                      params.offset_limit)


@njit(cache=True, no_cpython_wrapper=True)
def _measure_person(k, t, p, obs, tracks, labels, topology, params, work):
    """One person slot's tick after association: each camera's labels, then every joint
    measured and updated."""
    tick = work.tick
    best_cam = _best_camera(obs.scores[k], tick.body_of[p])
    if params.auto_labels and best_cam >= 0:
        relabel(obs.positions[k], obs.states[k], obs.scores[k], tick.body_of[p], labels.flags[p],
                labels.pending[p], tracks.offset[p], tracks.x[p], tracks.init[p], best_cam,
                topology.landmarks, topology.pairs, topology.pair_index, params.label_margin,
                params.label_frames)
    best_left, best_right = best_cam, best_cam
    if params.rule == RULE_EXTENDED_BEST:
        best_left, best_right = best_per_side(obs.states[k], tick.body_of[p], labels.flags[p],
                                              topology.sides, topology.pair_index,
                                              topology.mirror)
    _fuse_joints(k, t, p, obs, tracks, labels, topology, params,
                 (best_cam, best_left, best_right), work)


@njit(cache=True, no_cpython_wrapper=True)
def _finish_person(k, t, p, tracks, people, labels, bones, lag, topology, params, outputs,
                   work):
    """One person slot's tick after its joints: constraints, the mirror check, the output.
    Returns whether the estimate was swapped as a whole."""
    tick = work.tick
    if outputs.store:  # the smoother works on the filter's own states, before constraints
        copy_joint_states(outputs.filtered_x[k, p], outputs.filtered_pc[k, p], tracks.x[p],
                          tracks.pc[p])
    constrain_person(p, tracks, people, bones, topology, params, tick, work.cloud)
    swapped = False
    if params.auto_labels:
        swapped = check_mirrored(p, tracks, people, labels, topology, params, tick.dt[p])
        if swapped:
            mirror_held(k, p, lag, outputs, tick, topology.mirror,
                        lag.person_ids[p] == people.person_ids[p])
    outputs.flipped[k, p] = people.frames[p] if swapped else 0  # (counted this tick: 1 or more)
    emit(k, t, p, tracks, people, bones, lag, topology, params, outputs, tick, work.linear,
         work.cloud)
    return swapped


@njit(cache=True, no_cpython_wrapper=True)
def _advance_clouds(p, tracks, topology, params, clouds, work, stage):
    """The particle filter's part of a person's tick: ``stage`` 0, after the joints, weighs
    and moves the clouds; ``stage`` 1, after the constraints, moves them by what the
    constraints moved (and mirrors them with a mirrored estimate, ``stage`` 2)."""
    cloud, clouds = work.cloud, borrowed(clouds)
    if stage == 0:
        advance_person(clouds.parts[p], clouds.logw[p], clouds.states[p], clouds.shift[p],
                       clouds.uniform[p], clouds.tally[p], cloud.mode, cloud.z, cloud.info,
                       tracks.x[p], tracks.pc[p], work.tick.dt[p], topology.process_noise,
                       tracks.init[p], clouds.params_f, clouds.params_i, clouds.noises,
                       clouds.counts, clouds.dead, clouds.weights, clouds.hist)
        follow_moves(tracks.x[p], clouds.shift[p], cloud.share, cloud.old)
        return
    if params.constrain:  # the clouds follow the corrected estimates
        for j in range(tracks.x.shape[1]):
            for a in range(3):
                clouds.shift[p, j, a] += cloud.moved[j, a]
    if stage == 2:
        swap_clouds(clouds.parts[p], clouds.logw[p], clouds.states[p], clouds.shift[p],
                    clouds.uniform[p], topology.mirror)


@njit(cache=True)
def fuse_ticks(obs, topology, params, tracks, people, labels, bones, lag, outputs, clouds,
               work):
    """Advance the fusion state over the ``K`` ticks of ``obs`` (:class:`~.types.Observed`).

    Fills ``outputs`` (:class:`~.types.Outputs`): each tick's filtered estimate per person
    slot, the person id in each slot (-1 where none), and the tick before smoothed with this
    one (the one-frame fixed lag). Every state tuple (``tracks``, ``people``, ``labels``,
    ``bones``, ``lag``, ``clouds``) is updated in place; ``clouds`` is None unless the
    particle filter runs, and only this function (and the particle code) sees it, so the
    particle filter's entry compiles little beyond the Kalman one. ``work`` is scratch
    (:class:`~.types.Work`).

    Every array given is borrowed for the call (:mod:`~.borrow`): the caller owns them all,
    so the loop counts no references to them."""
    # clouds is borrowed in _advance_clouds: numba prunes "clouds is not None" only for
    # the argument as given
    obs, topology, tracks, people, labels, bones, lag, outputs, work = borrowed(
        (obs, topology, tracks, people, labels, bones, lag, outputs, work))
    tick = work.tick
    for k in range(obs.tick_times.shape[0]):
        t = obs.tick_times[k]
        predict_people(k, t, tracks, people, topology, params, outputs, tick)
        associate(k, t, obs, tracks, people, labels, bones, topology, params, tick)
        tick.tracked_now[:, :] = False
        for p in range(people.alive.shape[0]):
            if not people.alive[p]:
                emit_absent(k, p, lag, outputs, topology, params, work.cloud)
                outputs.flipped[k, p] = 0
                continue
            outputs.person_ids[k, p] = people.person_ids[p]
            _measure_person(k, t, p, obs, tracks, labels, topology, params, work)
            if clouds is not None:  # (an int64 0: a literal 0 would compile it twice)
                _advance_clouds(p, tracks, topology, params, clouds, work, np.int64(0))
            swapped = _finish_person(k, t, p, tracks, people, labels, bones, lag, topology,
                                     params, outputs, work)
            if clouds is not None:
                _advance_clouds(p, tracks, topology, params, clouds, work, 2 if swapped else 1)
