"""The sequential core of fusion, compiled with numba: associate, label, gate, fuse, filter,
constrain — one tick after another, batched over people and joints.

:func:`fuse_ticks` advances the filter state over ``K`` ticks of prepared observations
(:class:`~skelfuse.fusion.observe.Observations`). Online, ``Fuser.step`` calls it with one
tick; offline, ``Fuser.chunks`` calls it with a chunk of ticks at a time: the same compiled
computation, so online and offline agree to the last bit.

Per joint the state is ``(position, velocity)``, 6 numbers, with a 6×6 covariance; a
zero-velocity model keeps the velocity at zero. Measurements are positions with a full 3×3
covariance: wider along the camera's viewing ray than across it. Formulas: the Kalman filter
of thesis §2.6.1 with the constant-velocity model of §2.4.2 (continuous white-noise
acceleration, Bar-Shalom et al. 2001, §6.2); information-weighted fusion of independent
measurements (the inverse-covariance form of thesis §2.8.1).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..config import RULES
from ..particles import advance_person, follow_moves, swap_clouds
from .bones import constrain_bones, learn_bone_lengths
from .facing import label_facing, mirrored_by_feet, swap_sides
from .glitches import far_joints
from .kalman import inverse3, mahalanobis2, predict, smooth_previous, update
from .labels import best_per_side, relabel

# indices into the float parameter vector
F_MARGIN, F_GATE_ON, F_MAX_PRED, F_ASSOC_GATE, F_TIMEOUT, F_ANGLE_GAIN = 0, 1, 2, 3, 4, 5
F_RAY, F_BEST_W, F_OTHER_W, F_TOL, F_CONSTRAIN, F_ZERO_VEL, F_AUTO_LABEL = 6, 7, 8, 9, 10, 11, 12
F_VEL_VAR, F_STIFFNESS, F_MAX_VAR, F_SOFT, F_ROBUST = 13, 14, 15, 16, 17
F_OFFSET_TIME, F_OFFSET_LIMIT, F_RELATIVE, F_BODY_RADIUS = 18, 19, 20, 21
N_FLOAT = 22
# indices into the integer parameter vector
I_RULE, I_HYST, I_FORCE, I_MIN_SAMPLES, I_UPDATE_EVERY, I_SWEEPS, I_FLIP_AFTER, I_RAMP = range(8)
I_PARTICLE = 8
N_INT = 9

#: Update rule name -> the code the kernel branches on (0 covariance ... 5 extended best).
RULE_CODES = {name: code for code, name in enumerate(RULES)}


@njit(cache=True)
def _keep_best_scored(used, scores_k, body_of_p):
    """Keep only the used camera whose body scores highest (tracks the most joints)."""
    chosen, chosen_score = -1, -1.0
    for c in range(used.shape[0]):
        if used[c] and scores_k[c, body_of_p[c]] > chosen_score:
            chosen_score = scores_k[c, body_of_p[c]]
            chosen = c
    for c in range(used.shape[0]):
        used[c] = c == chosen


@njit(cache=True)
def _follow_offsets(offset_j, teach, zraw, consensus, restart, alpha, limit):
    """Move each camera's offset ``offset_j`` ``(C, 3)`` for one joint the share ``alpha``
    of the way towards its raw report ``zraw`` minus the raw ``consensus`` (the cameras whose
    tracked report was kept this tick, ``teach``, when two or more were) and let the others
    fade; deviations are clipped to ``limit`` metres so a spike that passed the gate cannot
    bend a camera's offset."""
    n_cams = offset_j.shape[0]
    if alpha < 0.0 or restart:  # off, or the joint starts afresh
        offset_j[:, :] = 0.0
        return
    if alpha == 0.0:
        return
    n_teach = 0
    for c in range(n_cams):
        if teach[c]:
            n_teach += 1
    for c in range(n_cams):
        if teach[c] and n_teach >= 2:
            d0 = zraw[c, 0] - consensus[0]
            d1 = zraw[c, 1] - consensus[1]
            d2 = zraw[c, 2] - consensus[2]
            norm = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if norm > limit:
                scale = limit / norm
                d0, d1, d2 = d0 * scale, d1 * scale, d2 * scale
            offset_j[c, 0] += alpha * (d0 - offset_j[c, 0])
            offset_j[c, 1] += alpha * (d1 - offset_j[c, 1])
            offset_j[c, 2] += alpha * (d2 - offset_j[c, 2])
        else:
            for a in range(3):
                offset_j[c, a] *= 1.0 - alpha


@njit(cache=True)
def fuse_ticks(
    tick_times, obs, states, ids, scores, sigmas, cam_pos,
    sides, pair_of, pair_index, mirror, bones, pairs4, root, q_joint, gate_joint, core,
    fpar, ipar,
    x, pc, alive, init, last_obs, last_time, reject, person_ids, counters, assoc, last_seen,
    flags, pending, against_feet, walk, seen, hist, hist_count, learned, median_bin,
    below_median, offset,
    ramp, untracked,
    prev_x, prev_pc, prev_ok, prev_id,
    parts, logw, pstates, pshift, puniform, ptally, ppar_f, ppar_i,
    noises, counts, dead, wbuf, phist,
    out, out_ids, lagged, lagged_ids, store, xs_f, ps_f, xs_p, ps_p, dts,
):
    """Advance the fusion state over ``K`` ticks.

    Fills ``out`` ``(K, P, J, 3)`` with each tick's filtered estimate and ``out_ids``
    ``(K, P)`` with the person id in each slot (-1 where none); ``lagged[k]`` holds the
    estimate of the tick *before* tick k, smoothed with tick k's measurements (a one-frame
    fixed-lag smoother), under ``lagged_ids[k]``. All state arrays are updated in place.
    ``store`` keeps filtered and predicted states for the offline RTS smoother.

    ``offset`` ``(P, C, J, 3)`` metres is each camera's slowly varying error in each joint
    relative to the cameras' consensus (an exponential average of its report minus the
    fused measurement of the raw reports, over ``F_OFFSET_TIME`` seconds); it is taken out of
    the camera's reports, so a camera that stops or starts reporting a joint (occlusion, an
    inferred flicker, a gated spike) moves the estimate by its noise, not by its bias.

    With ``ipar[I_PARTICLE]`` set, each joint's ``x``, ``pc`` are the Gaussian summary of a
    particle cloud (``parts`` ... ``puniform``, see :mod:`~skelfuse.fusion.particles`): the
    fused measurement goes to the cloud instead of a Kalman update, and every move the
    kernel makes to an estimate (re-acquisition, bone constraints, a left/right swap) moves
    the cloud with it."""
    n_ticks, n_cams, n_slots, n_joints = states.shape
    n_people = x.shape[0]
    n_pairs = flags.shape[2]
    n_bones = bones.shape[0]
    rule = ipar[I_RULE]
    zero_velocity = fpar[F_ZERO_VEL] > 0.5
    work3 = np.empty((3, 3))
    inv3 = np.empty((3, 3))
    gain = np.empty((6, 3))
    r = np.empty((3, 3))
    z = np.empty(3)
    info = np.empty((3, 3))
    info_z = np.empty(3)
    body_of = np.full((n_people, n_cams), -1, np.int64)
    taken = np.zeros(n_people, np.bool_)
    zk = np.empty((n_cams, 3))
    zraw = np.empty((n_cams, 3))
    x_old = np.empty(6)
    d2c = np.empty(n_cams)
    raw_z = np.empty(3)
    rk = np.empty((n_cams, 3, 3))
    keep = np.zeros(n_cams, np.bool_)
    used = np.zeros(n_cams, np.bool_)
    tracked_c = np.zeros(n_cams, np.bool_)
    teach = np.zeros(n_cams, np.bool_)
    source = np.zeros(n_cams, np.int64)
    tracked_now = np.zeros((n_people, n_joints), np.bool_)
    pred_x = np.zeros((n_people, n_joints, 3))
    pred_pp = np.zeros((n_people, n_joints, 3, 3))
    cross = np.empty((3, 3))
    gain3 = np.empty((3, 3))
    measured = np.zeros((n_people, n_joints, 3))
    dt_person = np.zeros(n_people)
    anchor = np.zeros((n_people, 2))
    anchored = np.zeros(n_people, np.bool_)
    particle = ipar[I_PARTICLE] == 1
    pmode = np.zeros(n_joints, np.int64)  # per joint: what its cloud does this tick
    pz = np.zeros((n_joints, 3))
    pinfo = np.zeros((n_joints, 3, 3))
    pshare = np.ones(n_joints)  # re-acquisition: the share of the move taken this tick
    pold = np.zeros((n_joints, 6))
    before = np.zeros((n_joints, 3))  # positions before the bone constraints
    far = np.zeros((1, n_joints), np.bool_)
    for k in range(n_ticks):
        t = tick_times[k]
        # ---- predict, drop people nobody has seen for too long
        for p in range(n_people):
            if not alive[p]:
                continue
            if t - last_seen[p] > fpar[F_TIMEOUT]:
                alive[p] = False
                for c in range(n_cams):
                    assoc[p, c] = -1
                continue
            dt = t - last_time[p]
            dt_person[p] = dt
            if store:
                dts[k, p] = dt
            if dt > 0:
                for j in range(n_joints):
                    if init[p, j]:
                        predict(x[p, j], pc[p, j], dt, q_joint[j], zero_velocity)
                last_time[p] = t
            for j in range(n_joints):
                for a in range(3):
                    pred_x[p, j, a] = x[p, j, a]
                    for bb in range(3):
                        pred_pp[p, j, a, bb] = pc[p, j, a, bb]
            if store:
                xs_p[k, p] = x[p]
                ps_p[k, p] = pc[p]
        # ---- associate each camera's bodies with people
        body_of[:, :] = -1
        for p in range(n_people):
            # where the person was last estimated: a short dropout keeps the person findable
            anchored[p] = alive[p] and (init[p, root] or t - seen[p, 2] <= fpar[F_TIMEOUT])
            if alive[p] and init[p, root]:
                anchor[p, 0] = x[p, root, 0]
                anchor[p, 1] = x[p, root, 2]
            elif anchored[p]:
                anchor[p, 0] = seen[p, 0]
                anchor[p, 1] = seen[p, 1]
        for c in range(n_cams):
            taken[:] = False
            for b in range(n_slots):
                body = ids[k, c, b]
                if body < 0:
                    continue
                cx, cy, cz, n = 0.0, 0.0, 0.0, 0
                for j in range(n_joints):
                    if states[k, c, b, j] > 0:
                        cx += obs[k, c, b, j, 0]
                        cy += obs[k, c, b, j, 1]
                        cz += obs[k, c, b, j, 2]
                        n += 1
                if n == 0:
                    continue
                cx, cy, cz = cx / n, cy / n, cz / n
                chosen = -1
                for p in range(n_people):
                    if alive[p] and assoc[p, c] == body and not taken[p]:
                        chosen = p
                        break
                if chosen < 0:
                    best = fpar[F_ASSOC_GATE]
                    for p in range(n_people):
                        if not alive[p] or taken[p] or not anchored[p]:
                            continue
                        dx = cx - anchor[p, 0]
                        dz = cz - anchor[p, 1]
                        d = np.sqrt(dx * dx + dz * dz)
                        if d < best:
                            best = d
                            chosen = p
                    if chosen >= 0:
                        assoc[chosen, c] = body
                        offset[chosen, c] = 0.0
                        # a camera behind the person is expected to see it mirrored
                        fx, fz, ok = label_facing(x[chosen], pairs4)
                        behind = False
                        if ok:
                            vx = cam_pos[c, 0] - x[chosen, root, 0]
                            vz = cam_pos[c, 2] - x[chosen, root, 2]
                            behind = fx * vx + fz * vz < 0.0
                        for i in range(n_pairs):
                            flags[chosen, c, i] = behind and fpar[F_AUTO_LABEL] > 0.5
                            pending[chosen, c, i] = 0
                if chosen < 0:
                    for p in range(n_people):
                        if not alive[p]:
                            chosen = p
                            alive[p] = True
                            person_ids[p] = counters[0]
                            counters[0] += 1
                            against_feet[p] = 0
                            for a in range(4):
                                seen[p, a] = 0.0
                            seen[p, 2] = -1e300  # never estimated yet
                            for a in range(5):
                                walk[p, a] = 0.0
                            for j in range(n_joints):
                                init[p, j] = False
                                reject[p, j] = 0
                            for cc in range(n_cams):
                                assoc[p, cc] = -1
                            offset[p] = 0.0
                            ramp[p] = 0
                            untracked[p] = 0
                            for i in range(n_bones):
                                hist_count[p, i] = 0
                                learned[p, i] = 0.0
                                median_bin[p, i] = 0
                                below_median[p, i] = 0.0
                                for bb in range(hist.shape[2]):
                                    hist[p, i, bb] = 0.0
                            last_time[p] = t
                            assoc[p, c] = body
                            for i in range(n_pairs):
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
        # ---- per person: labels, then per joint: select, gate, fuse, update
        tracked_now[:, :] = False
        for p in range(n_people):
            if not alive[p]:
                out_ids[k, p] = -1
                lagged_ids[k, p] = prev_id[p]
                for j in range(n_joints):
                    for a in range(3):
                        out[k, p, j, a] = np.nan
                        lagged[k, p, j, a] = prev_x[p, j, a] if prev_ok[p, j] else np.nan
                    prev_ok[p, j] = False
                prev_id[p] = -1
                continue
            out_ids[k, p] = person_ids[p]
            best_cam, best_score = -1, -1.0
            for c in range(n_cams):
                b = body_of[p, c]
                if b >= 0 and scores[k, c, b] > best_score:
                    best_score = scores[k, c, b]
                    best_cam = c
            fx, fz, have_facing = label_facing(x[p], pairs4)
            if not (init[p, pairs4[0]] and init[p, pairs4[1]] and init[p, pairs4[2]]
                    and init[p, pairs4[3]]):
                have_facing = False
            # left/right labels of every camera against the estimate; a person not yet
            # estimated takes the best camera's labels, each camera agreeing as a whole
            if fpar[F_AUTO_LABEL] > 0.5 and best_cam >= 0:
                relabel(obs[k], states[k], scores[k], body_of[p], flags[p], pending[p],
                        offset[p], x[p], init[p], best_cam, pairs4, pair_of, pair_index,
                        fpar[F_MARGIN], ipar[I_HYST])
            # best camera per side for the extended best-camera rule
            best_left, best_right = best_cam, best_cam
            if rule == 5:
                best_left, best_right = best_per_side(states[k], body_of[p], flags[p], sides,
                                                      pair_index, mirror)
            # how far each camera's offsets move this tick (-1: offsets off)
            alpha = -1.0
            if fpar[F_OFFSET_TIME] > 0.0:
                alpha = 0.0
                if dt_person[p] > 0.0:
                    alpha = 1.0 - np.exp(-dt_person[p] / fpar[F_OFFSET_TIME])
            for j in range(n_joints):
                # frames since a tracked report of the joint was last taken
                gap = untracked[p, j]
                untracked[p, j] += 1
                gating = fpar[F_GATE_ON] > 0.5 and ramp[p, j] == 0
                # each camera's report of joint j, its labels fixed
                any_tracked = False
                for c in range(n_cams):
                    used[c] = False
                    b = body_of[p, c]
                    if b < 0:
                        continue
                    src = j
                    if pair_index[j] >= 0 and flags[p, c, pair_index[j]]:
                        src = mirror[j]
                    source[c] = src
                    s = states[k, c, b, src]
                    tracked_c[c] = s == 2
                    if s == 0:
                        continue
                    used[c] = True
                    if s == 2:
                        any_tracked = True
                    sigma = sigmas[k, c, b, src]
                    if have_facing:
                        vx = cam_pos[c, 0] - x[p, root, 0]
                        vz = cam_pos[c, 2] - x[p, root, 2]
                        nv = np.sqrt(vx * vx + vz * vz)
                        if nv > 1e-9:
                            cosine = (fx * vx + fz * vz) / nv
                            sigma *= 1.0 + fpar[F_ANGLE_GAIN] * (1.0 - cosine) / 2.0
                    ux = obs[k, c, b, src, 0] - cam_pos[c, 0]
                    uy = obs[k, c, b, src, 1] - cam_pos[c, 1]
                    uz = obs[k, c, b, src, 2] - cam_pos[c, 2]
                    nu = np.sqrt(ux * ux + uy * uy + uz * uz)
                    u0, u1, u2 = ux / nu, uy / nu, uz / nu
                    lat = sigma * sigma
                    extra = lat * (fpar[F_RAY] * fpar[F_RAY] - 1.0)
                    for a in range(3):
                        zraw[c, a] = obs[k, c, b, src, a]
                        zk[c, a] = zraw[c, a] - offset[p, c, j, a]
                    rk[c, 0, 0] = lat + extra * u0 * u0
                    rk[c, 1, 1] = lat + extra * u1 * u1
                    rk[c, 2, 2] = lat + extra * u2 * u2
                    rk[c, 0, 1] = rk[c, 1, 0] = extra * u0 * u1
                    rk[c, 0, 2] = rk[c, 2, 0] = extra * u0 * u2
                    rk[c, 1, 2] = rk[c, 2, 1] = extra * u1 * u2
                # tracked reports only where any camera tracks the joint; else the best
                # camera's inferred one (thesis §3.2.5)
                if any_tracked and not (rule == 0 and fpar[F_SOFT] > 0.5):
                    for c in range(n_cams):
                        if used[c] and states[k, c, body_of[p, c], source[c]] != 2:
                            used[c] = False
                elif not any_tracked:
                    _keep_best_scored(used, scores[k], body_of[p])
                # the rule picks which reports count
                if rule == 4 or rule == 5:
                    want = best_cam
                    if rule == 5:
                        if sides[j] == 1:
                            want = best_left
                        elif sides[j] == 2:
                            want = best_right
                    if want >= 0 and used[want]:
                        for c in range(n_cams):
                            used[c] = c == want
                    else:
                        _keep_best_scored(used, scores[k], body_of[p])
                n_used = 0
                for c in range(n_cams):
                    if used[c]:
                        n_used += 1
                if n_used == 0:
                    continue
                # gate each report against the prediction; force acceptance after a while
                n_keep = 0
                # the soft gate counts from the report that agrees best with the prediction,
                # so when every report is surprised (a fast move) none is singled out
                soft = fpar[F_ROBUST]
                if init[p, j] and gating:
                    least = 1e300
                    for c in range(n_cams):
                        if used[c]:
                            d2c[c] = mahalanobis2(x[p, j], pc[p, j], zk[c], rk[c], work3, inv3)
                            least = min(least, d2c[c])
                    if fpar[F_RELATIVE] > 0.5:
                        soft = max(soft, least)
                for c in range(n_cams):
                    keep[c] = used[c]
                    if used[c] and init[p, j] and gating:
                        d2 = d2c[c]
                        if d2 > gate_joint[j]:
                            keep[c] = False
                        elif d2 > soft:
                            # a surprising report is trusted less the more surprising it is
                            # (a Cauchy-like weight), so a spike inside the gate cannot
                            # outweigh the others
                            inflate = d2 / soft
                            for a in range(3):
                                for bb in range(3):
                                    rk[c, a, bb] *= inflate
                    if keep[c]:
                        n_keep += 1
                restart = False
                if n_keep == 0 and any_tracked and init[p, j]:
                    # every tracked report failed the gate: the inferred ones may still hold
                    # (a tracked spike must not leave the joint to a stale prediction)
                    for c in range(n_cams):
                        b = body_of[p, c]
                        if b >= 0 and states[k, c, b, source[c]] == 1 and not used[c]:
                            d2 = mahalanobis2(x[p, j], pc[p, j], zk[c], rk[c], work3, inv3)
                            if d2 <= gate_joint[j]:
                                keep[c] = True
                                n_keep += 1
                    if n_keep > 0:
                        reject[p, j] += 1  # the tracked reports still count as rejected
                        if reject[p, j] >= ipar[I_FORCE]:
                            for c in range(n_cams):
                                keep[c] = used[c]
                            restart = True
                if n_keep == 0:
                    reject[p, j] += 1
                    if reject[p, j] < ipar[I_FORCE]:
                        continue
                    for c in range(n_cams):
                        keep[c] = used[c]
                    restart = True
                tracked_kept = False
                for c in range(n_cams):
                    if keep[c] and used[c]:
                        tracked_kept = True
                if restart or tracked_kept:
                    reject[p, j] = 0
                # combine the kept reports into one measurement (also what bones learn from)
                # (and the same of the raw reports, the consensus the offsets are against)
                if rule == 0 or rule == 1:  # information-weighted
                    info[:, :] = 0.0
                    info_z[:] = 0.0
                    raw_z[:] = 0.0
                    for c in range(n_cams):
                        if keep[c]:
                            inverse3(rk[c], inv3)
                            for a in range(3):
                                for bb in range(3):
                                    info[a, bb] += inv3[a, bb]
                                    info_z[a] += inv3[a, bb] * zk[c, bb]
                                    raw_z[a] += inv3[a, bb] * zraw[c, bb]
                    inverse3(info, r)
                    for a in range(3):
                        z[a] = r[a, 0] * info_z[0] + r[a, 1] * info_z[1] + r[a, 2] * info_z[2]
                    r0, r1, r2 = raw_z[0], raw_z[1], raw_z[2]
                    for a in range(3):
                        raw_z[a] = r[a, 0] * r0 + r[a, 1] * r1 + r[a, 2] * r2
                else:
                    total = 0.0
                    z[:] = 0.0
                    raw_z[:] = 0.0
                    r[:, :] = 0.0
                    for c in range(n_cams):
                        if keep[c]:
                            w = 1.0
                            if rule == 3:
                                w = fpar[F_BEST_W] if c == best_cam else fpar[F_OTHER_W]
                            total += w
                            for a in range(3):
                                z[a] += w * zk[c, a]
                                raw_z[a] += w * zraw[c, a]
                                for bb in range(3):
                                    r[a, bb] += w * w * rk[c, a, bb]
                    if total <= 0.0:
                        continue
                    for a in range(3):
                        z[a] /= total
                        raw_z[a] /= total
                        for bb in range(3):
                            r[a, bb] /= total * total
                for a in range(3):
                    measured[p, j, a] = z[a]
                was_init = init[p, j]
                if was_init:
                    for a in range(6):
                        x_old[a] = x[p, j, a]
                if not init[p, j] or restart:
                    for a in range(6):
                        x[p, j, a] = z[a] if a < 3 else 0.0
                        for bb in range(6):
                            pc[p, j, a, bb] = 0.0
                    for a in range(3):
                        for bb in range(3):
                            pc[p, j, a, bb] = r[a, bb]
                        if not zero_velocity:
                            pc[p, j, 3 + a, 3 + a] = fpar[F_VEL_VAR]
                    init[p, j] = True
                    pmode[j] = 3
                elif particle:  # the clouds weigh with the fused likelihood, below
                    pmode[j] = 2
                    for a in range(3):
                        pz[j, a] = z[a]
                    inverse3(r, pinfo[j])
                elif rule == 1:  # sequential: one update per camera
                    for c in range(n_cams):
                        if keep[c]:
                            update(x[p, j], pc[p, j], zk[c], rk[c], work3, inv3, gain)
                else:
                    update(x[p, j], pc[p, j], z, r, work3, inv3, gain)
                # a joint tracked again after two frames or more without (or restarted)
                # moves to its new measurements over a few frames, not in one jump
                if was_init and ipar[I_RAMP] > 1:
                    if ramp[p, j] == 0 and (restart or (any_tracked and tracked_kept
                                                        and gap >= 2)):
                        ramp[p, j] = ipar[I_RAMP]
                    if ramp[p, j] > 0:
                        share = 1.0 / ramp[p, j]
                        if particle:  # once the clouds have moved
                            pshare[j] = share
                            pold[j] = x_old
                        else:
                            for a in range(3):
                                moved = x[p, j, a] - x_old[a]
                                x[p, j, a] = x_old[a] + share * moved
                                if restart:
                                    # a restart starts afresh: its velocity stays zero (the
                                    # old one was wrong), and its covariance covers the part
                                    # of the move not yet taken; else the next update reads
                                    # that part as a surprise, swings the velocity, and with
                                    # precise reports the gate lets the joint run away
                                    pc[p, j, a, a] += ((1.0 - share) * moved) ** 2
                                else:
                                    x[p, j, 3 + a] = x_old[3 + a] + share * (
                                        x[p, j, 3 + a] - x_old[3 + a])
                        ramp[p, j] -= 1
                last_obs[p, j] = t
                if any_tracked and (tracked_kept or restart):
                    untracked[p, j] = 0
                    tracked_now[p, j] = True
                for c in range(n_cams):
                    # only tracked reports teach an offset (an inferred guess errs anyhow)
                    teach[c] = keep[c] and used[c] and tracked_c[c]
                _follow_offsets(offset[p, :, j], teach, zraw, raw_z, restart, alpha,
                                fpar[F_OFFSET_LIMIT])
            if particle:
                advance_person(parts[p], logw[p], pstates[p], pshift[p], puniform[p],
                               ptally[p], pmode, pz, pinfo, x[p], pc[p], dt_person[p], q_joint,
                               init[p], ppar_f, ppar_i, noises, counts, dead, wbuf, phist)
                follow_moves(x[p], pshift[p], pshare, pold)
            if store:  # the smoother works on the filter's own states, before constraints
                xs_f[k, p] = x[p]
                ps_f[k, p] = pc[p]
            # ---- a joint estimated where no body reaches (a filter that lost its way under
            # extreme settings) is forgotten before it can drag its bones: the next report
            # starts it afresh
            far[:, :] = False
            far_joints(x[p:p + 1, :, :3], init[p:p + 1], core, fpar[F_BODY_RADIUS], far)
            for j in range(n_joints):
                if far[0, j]:
                    init[p, j] = False
            # ---- bone lengths: learn from frames with both ends tracked, then constrain
            if fpar[F_CONSTRAIN] > 0.5:
                seen[p, 3] += 1.0  # this person's own frame count
                learn_bone_lengths(hist[p], hist_count[p], median_bin[p], below_median[p],
                                   learned[p], measured[p], tracked_now[p], bones,
                                   int(seen[p, 3]), ipar[I_MIN_SAMPLES], ipar[I_UPDATE_EVERY])
                if particle:
                    before[:, :] = x[p, :, :3]
                constrain_bones(x[p], pc[p], init[p], learned[p], bones, fpar[F_TOL],
                                fpar[F_STIFFNESS], ipar[I_SWEEPS])
                if particle:  # the clouds follow the corrected estimates
                    for j in range(n_joints):
                        for a in range(3):
                            pshift[p, j, a] += x[p, j, a] - before[j, a]
            # ---- an estimate whose labels face against its toes (or bent knees) for a while
            # is mirrored as a whole (it locked onto a camera that saw the back): swap it
            if fpar[F_AUTO_LABEL] > 0.5:
                # the toes and knees need the legs estimated; the walk only the hips and
                # shoulders, whose labels give the facing it is held against
                torso = True
                for i in range(4):
                    if not init[p, pairs4[i]]:
                        torso = False
                complete = torso
                for i in range(4, 10):
                    if not init[p, pairs4[i]]:
                        complete = False
                verdict = mirrored_by_feet(x[p], pairs4) if complete else 0
                # people walk forwards: labels facing against a brisk walk are mirrored
                # (the walk is the pelvis's smoothed displacement, so it serves both models)
                if init[p, root]:
                    if walk[p, 2] > 0.0 and dt_person[p] > 0.0:
                        step = 0.2 / dt_person[p]
                        walk[p, 0] = 0.8 * walk[p, 0] + step * (x[p, root, 0] - walk[p, 3])
                        walk[p, 1] = 0.8 * walk[p, 1] + step * (x[p, root, 2] - walk[p, 4])
                    walk[p, 2] = 1.0
                    walk[p, 3] = x[p, root, 0]
                    walk[p, 4] = x[p, root, 2]
                vx, vz = walk[p, 0], walk[p, 1]
                speed = np.sqrt(vx * vx + vz * vz)
                lx, lz, ok_labels = label_facing(x[p], pairs4)
                if torso and ok_labels and speed > 0.6:
                    cosine = (lx * vx + lz * vz) / speed
                    if cosine < -0.7:
                        verdict += 1
                    elif cosine > 0.7:
                        verdict -= 1
                # a leaky count: evidence against adds, evidence for takes away
                against_feet[p] = max(0, against_feet[p] + verdict)
                # a young estimate took its labels from one frame's guess: let it turn sooner
                needed = ipar[I_FLIP_AFTER]
                if seen[p, 3] < 10:  # its first frames: every mirrored one shows
                    needed = min(needed, 2)
                elif seen[p, 3] < 30:
                    needed = max(3, needed // 3)
                if against_feet[p] >= needed:
                    against_feet[p] = 0
                    swap_sides(x[p], pc[p], init[p], last_obs[p], offset[p], ramp[p],
                               untracked[p], mirror)
                    if particle:
                        swap_clouds(parts[p], logw[p], pstates[p], pshift[p], puniform[p],
                                    mirror)
                    for c in range(n_cams):
                        for i in range(n_pairs):
                            flags[p, c, i] = not flags[p, c, i]
                            pending[p, c, i] = 0
            # ---- output: joints observed recently enough
            if init[p, root]:
                seen[p, 0] = x[p, root, 0]
                seen[p, 1] = x[p, root, 2]
                seen[p, 2] = t
            for j in range(n_joints):
                if init[p, j] and t - last_obs[p, j] > fpar[F_MAX_PRED]:
                    init[p, j] = False
                if init[p, j] and t > last_obs[p, j] and (
                        pc[p, j, 0, 0] + pc[p, j, 1, 1] + pc[p, j, 2, 2] > fpar[F_MAX_VAR]):
                    init[p, j] = False
                for a in range(3):
                    out[k, p, j, a] = x[p, j, a] if init[p, j] else np.nan
            # ---- the previous tick, smoothed with this one (one Rauch-Tung-Striebel step)
            lagged_ids[k, p] = prev_id[p]
            smooth_previous(lagged[k, p], prev_x[p], prev_pc[p], prev_ok[p],
                            prev_id[p] == person_ids[p], x[p], init[p], pred_x[p], pred_pp[p],
                            dt_person[p], zero_velocity, cross, inv3, gain3)
            if fpar[F_CONSTRAIN] > 0.5:
                constrain_bones(lagged[k, p], prev_pc[p], prev_ok[p], learned[p], bones,
                                fpar[F_TOL], fpar[F_STIFFNESS], ipar[I_SWEEPS])
            # remember this tick for the next one's smoothing
            prev_id[p] = person_ids[p]
            for j in range(n_joints):
                prev_ok[p, j] = init[p, j]
                for a in range(6):
                    prev_x[p, j, a] = x[p, j, a]
                    for bb in range(6):
                        prev_pc[p, j, a, bb] = pc[p, j, a, bb]
