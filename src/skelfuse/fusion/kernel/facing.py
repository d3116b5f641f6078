"""Which way a person faces, from an estimate or one camera's report (numba).

Cues that do not depend on the left/right labels settle whether the labels are mirrored: the
toes point where a person faces, bent knees point forwards, and people walk forwards. The
labels themselves give a facing too: ``up × (right − left)`` of the hips and shoulders.
``pairs4`` holds the indices of HipLeft, HipRight, ShoulderLeft, ShoulderRight, AnkleLeft,
FootLeft, AnkleRight, FootRight, KneeLeft, KneeRight.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["knee_facing", "label_facing", "mirrored_by_feet", "swap_rows", "swap_sides",
           "toe_facing"]


@njit(cache=True)
def label_facing(x, pairs4):
    """Horizontal unit vector the person faces, from the estimate's hips and shoulders."""
    hl, hr, sl, sr = pairs4[0], pairs4[1], pairs4[2], pairs4[3]
    vx = (x[hr, 0] - x[hl, 0]) + (x[sr, 0] - x[sl, 0])
    vz = (x[hr, 2] - x[hl, 2]) + (x[sr, 2] - x[sl, 2])
    # facing = up × (right - left), horizontal part
    fx, fz = vz, -vx
    norm = np.sqrt(fx * fx + fz * fz)
    if not norm > 1e-9:
        return 0.0, 0.0, False
    return fx / norm, fz / norm, True


@njit(cache=True)
def toe_facing(points, pairs4):
    """Horizontal unit vector the toes point along (ankle to foot), whatever the labels say:
    a mirrored skeleton swaps which foot is called left, not where the toes point. Only
    trusted when both feet lie flat enough to point (5 cm horizontally) and agree."""
    ax = points[pairs4[5], 0] - points[pairs4[4], 0]
    az = points[pairs4[5], 2] - points[pairs4[4], 2]
    bx = points[pairs4[7], 0] - points[pairs4[6], 0]
    bz = points[pairs4[7], 2] - points[pairs4[6], 2]
    na, nb = np.sqrt(ax * ax + az * az), np.sqrt(bx * bx + bz * bz)
    if not (na > 0.05 and nb > 0.05):
        return 0.0, 0.0, False
    if (ax * bx + az * bz) / (na * nb) < 0.5:
        return 0.0, 0.0, False
    fx, fz = ax / na + bx / nb, az / na + bz / nb
    norm = np.sqrt(fx * fx + fz * fz)
    return fx / norm, fz / norm, True


@njit(cache=True)
def knee_facing(points, pairs4):
    """Horizontal unit vector a bent knee points along, whatever the labels say: the knee
    sits in front of the line from hip to ankle. Trusted only for knees bent far enough
    (4 cm off that line); two knees must agree."""
    fx, fz, count = 0.0, 0.0, 0
    for hip, knee, ankle in ((pairs4[0], pairs4[8], pairs4[4]),
                             (pairs4[1], pairs4[9], pairs4[6])):
        vx = points[knee, 0] - 0.5 * (points[hip, 0] + points[ankle, 0])
        vz = points[knee, 2] - 0.5 * (points[hip, 2] + points[ankle, 2])
        norm = np.sqrt(vx * vx + vz * vz)
        if not norm > 0.04:  # also False for NaN
            continue
        if count and (fx * vx + fz * vz) < 0.0:
            return 0.0, 0.0, False
        fx += vx / norm
        fz += vz / norm
        count += 1
    if count == 0:
        return 0.0, 0.0, False
    norm = np.sqrt(fx * fx + fz * fz)
    return fx / norm, fz / norm, True


@njit(cache=True)
def mirrored_by_feet(points, pairs4):
    """+1 when the labels face against the toes (or, the feet unsure, the bent knees), -1
    when with them, 0 unknown."""
    lx, lz, ok_labels = label_facing(points, pairs4)
    if not ok_labels:
        return 0
    fx, fz, ok_feet = toe_facing(points, pairs4)
    if not ok_feet:
        fx, fz, ok_feet = knee_facing(points, pairs4)
    if not ok_feet:
        return 0
    cosine = lx * fx + lz * fz
    if cosine < -0.5:
        return 1
    if cosine > 0.5:
        return -1
    return 0


@njit(cache=True, no_cpython_wrapper=True)
def swap_rows(values, mirror):
    """Each left joint's row of ``values`` ``(J, n)`` trades places with its right
    counterpart's (``mirror`` ``(J,)``, each joint's mirror image). A joint's rows of a
    higher-dimensional array are one row of its ``reshape((J, -1))``. (Element by element:
    an array-to-array assignment compiles numba's shape-error path, seconds of every first
    run.)"""
    for j in range(values.shape[0]):
        jm = mirror[j]
        if jm <= j:
            continue
        for a in range(values.shape[1]):
            tmp = values[j, a]
            values[j, a] = values[jm, a]
            values[jm, a] = tmp


@njit(cache=True, no_cpython_wrapper=True)
def swap_sides(x, pc, init, last_obs, offset, ramp, untracked, mirror):
    """Mirror one person's estimate as a whole: every left joint's state ``x`` ``(J, 6)``,
    covariance ``pc`` ``(J, 6, 6)``, flags and times trade places with its right
    counterpart's, and so do the cameras' offsets ``offset`` ``(C, J, 3)`` (the cameras'
    labels flip with it, so each offset stays with the joint it was learned on)."""
    joints = x.shape[0]
    swap_rows(x, mirror)
    swap_rows(pc.reshape((joints, 36)), mirror)
    for c in range(offset.shape[0]):
        swap_rows(offset[c], mirror)
    for j in range(joints):
        jm = mirror[j]
        if jm <= j:
            continue
        flag = init[j]
        init[j] = init[jm]
        init[jm] = flag
        tmp = last_obs[j]
        last_obs[j] = last_obs[jm]
        last_obs[jm] = tmp
        ramp[j] = 0
        ramp[jm] = 0
        count = untracked[j]
        untracked[j] = untracked[jm]
        untracked[jm] = count
