"""Stage 3 of a tick, per joint: each camera's report with its noise, and the reports the
update rule counts.

A report is the camera's joint (its left/right label fixed), its slowly varying offset taken
out, with a 3×3 covariance: σ across the viewing ray from the noise model, widened for a
camera that sees the person from behind, and ``ray_factor`` times that along the ray (depth
errs most). Where any camera tracks the joint only tracked reports count, else the best
camera's inferred one (thesis §3.2.5); the best-camera rules then keep one camera.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .types import RULE_BEST, RULE_COVARIANCE, RULE_EXTENDED_BEST, SIDE_LEFT, SIDE_RIGHT

__all__ = ["camera_reports", "choose_reports", "keep_best_scored"]


@njit(cache=True)
def keep_best_scored(used, scores_k, body_of_p):
    """Keep only the used camera whose body scores highest (tracks the most joints)."""
    chosen, chosen_score = -1, -1.0
    for c in range(used.shape[0]):
        if used[c] and scores_k[c, body_of_p[c]] > chosen_score:
            chosen_score = scores_k[c, body_of_p[c]]
            chosen = c
    for c in range(used.shape[0]):
        used[c] = c == chosen


@njit(cache=True)
def _report_covariance(r_cam, c, sigma, u0, u1, u2, ray_factor):
    """``r_cam[c]`` ``(3, 3)``: variance ``sigma²`` across the unit viewing ray
    ``(u0, u1, u2)`` and ``(ray_factor · sigma)²`` along it."""
    lat = sigma * sigma
    extra = lat * (ray_factor * ray_factor - 1.0)
    r_cam[c, 0, 0] = lat + extra * u0 * u0
    r_cam[c, 1, 1] = lat + extra * u1 * u1
    r_cam[c, 2, 2] = lat + extra * u2 * u2
    r_cam[c, 0, 1] = r_cam[c, 1, 0] = extra * u0 * u1
    r_cam[c, 0, 2] = r_cam[c, 2, 0] = extra * u0 * u2
    r_cam[c, 1, 2] = r_cam[c, 2, 1] = extra * u1 * u2


@njit(cache=True)
def camera_reports(j, pair, mirrored, root, states, positions, sigmas, cameras, body_of, flags,
                   offset, x, params, facing, used, source, tracked, z_raw, z_cam, r_cam):
    """Every camera's report of one person's joint ``j`` at one tick (``pair`` its
    left/right pair, -1 none; ``mirrored`` its mirror image; ``root`` the pelvis).

    Inputs (the tick's, the person's): ``states`` ``(C, B, J)``, ``positions``
    ``(C, B, J, 3)`` m world frame, ``sigmas`` ``(C, B, J)`` m, ``cameras`` ``(C, 3)`` m;
    ``body_of`` ``(C,)`` each camera's body slot of the person (-1 none), ``flags``
    ``(C, M)`` its swapped pairs, ``offset`` ``(C, J, 3)`` m its offsets, ``x`` ``(J, 6)``
    the estimate; ``facing`` ``(fx, fz, known)`` the person's facing on the floor.

    Fills, per camera: ``used`` (it reports the joint), ``source`` (its joint that stands
    for ``j``), ``tracked``, ``z_raw`` ``(C, 3)`` the report, ``z_cam`` the report less the
    camera's offset, ``r_cam`` ``(C, 3, 3)`` its covariance. Returns whether any camera
    tracks the joint."""
    fx, fz, have_facing = facing
    any_tracked = False
    for c in range(used.shape[0]):
        used[c] = False
        b = body_of[c]
        if b < 0:
            continue
        src = j
        if pair >= 0 and flags[c, pair]:
            src = mirrored
        source[c] = src
        s = states[c, b, src]
        tracked[c] = s == 2
        if s == 0:
            continue
        used[c] = True
        if s == 2:
            any_tracked = True
        sigma = sigmas[c, b, src]
        if have_facing:  # a camera behind the person sees the joint through the body
            vx = cameras[c, 0] - x[root, 0]
            vz = cameras[c, 2] - x[root, 2]
            nv = np.sqrt(vx * vx + vz * vz)
            if nv > 1e-9:
                cosine = (fx * vx + fz * vz) / nv
                sigma *= 1.0 + params.angle_gain * (1.0 - cosine) / 2.0
        ux = positions[c, b, src, 0] - cameras[c, 0]
        uy = positions[c, b, src, 1] - cameras[c, 1]
        uz = positions[c, b, src, 2] - cameras[c, 2]
        nu = np.sqrt(ux * ux + uy * uy + uz * uz)
        for a in range(3):
            z_raw[c, a] = positions[c, b, src, a]
            z_cam[c, a] = z_raw[c, a] - offset[c, j, a]
        _report_covariance(r_cam, c, sigma, ux / nu, uy / nu, uz / nu, params.ray_factor)
    return any_tracked


@njit(cache=True)
def choose_reports(side, states, scores, body_of, params, any_tracked, best, used, source):
    """Narrow ``used`` ``(C,)`` to the reports the rule counts; returns how many.
    ``states`` ``(C, B, J)`` and ``scores`` ``(C, B)`` are the tick's, ``body_of`` ``(C,)``
    the person's bodies, ``side`` the joint's side (SIDE_*), ``best`` ``(best camera, best
    for left joints, best for right joints)``."""
    rule = params.rule
    if any_tracked and not (rule == RULE_COVARIANCE and params.soft_inferred):
        for c in range(used.shape[0]):
            if used[c] and states[c, body_of[c], source[c]] != 2:
                used[c] = False
    elif not any_tracked:
        keep_best_scored(used, scores, body_of)
    if rule == RULE_BEST or rule == RULE_EXTENDED_BEST:  # noqa: SIM109 (numba: plain ints)
        want = best[0]
        if rule == RULE_EXTENDED_BEST:
            if side == SIDE_LEFT:
                want = best[1]
            elif side == SIDE_RIGHT:
                want = best[2]
        if want >= 0 and used[want]:
            for c in range(used.shape[0]):
                used[c] = c == want
        else:
            keep_best_scored(used, scores, body_of)
    n_used = 0
    for c in range(used.shape[0]):
        if used[c]:
            n_used += 1
    return n_used
