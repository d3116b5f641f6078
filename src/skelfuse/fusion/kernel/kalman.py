"""Kalman filter arithmetic for one joint, compiled with numba (used by the fusion kernel).

State ``x`` ``(6,)``: position and velocity, metres and m/s, world frame; covariance ``p``
``(6, 6)``. Measurements are positions with a ``(3, 3)`` covariance. The constant-velocity
model is thesis §2.4.2 with continuous white-noise acceleration (Bar-Shalom et al. 2001,
§6.2); the update is the standard Kalman filter of thesis §2.6.1, written out for
``H = [I 0]`` so nothing is allocated per joint.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["cholesky", "inverse3", "inverse3_at", "mahalanobis2", "predict", "smooth_previous",
           "update"]


@njit(cache=True, inline="always")
def _inverse(a00, a01, a02, a10, a11, a12, a20, a21, a22, out):
    """Inverse of the 3×3 matrix of these entries into ``out``; False when singular."""
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if abs(det) < 1e-300:
        return False
    inv = 1.0 / det
    out[0, 0] = c00 * inv
    out[1, 0] = c01 * inv
    out[2, 0] = c02 * inv
    out[0, 1] = (a02 * a21 - a01 * a22) * inv
    out[1, 1] = (a00 * a22 - a02 * a20) * inv
    out[2, 1] = (a01 * a20 - a00 * a21) * inv
    out[0, 2] = (a01 * a12 - a02 * a11) * inv
    out[1, 2] = (a02 * a10 - a00 * a12) * inv
    out[2, 2] = (a00 * a11 - a01 * a10) * inv
    return True


@njit(cache=True)
def inverse3(a, out):
    """Inverse of a 3×3 matrix into ``out``; returns False when singular."""
    return _inverse(a[0, 0], a[0, 1], a[0, 2], a[1, 0], a[1, 1], a[1, 2], a[2, 0], a[2, 1],
                    a[2, 2], out)


@njit(cache=True)
def inverse3_at(stack, n, out):
    """Inverse of the 3×3 matrix ``stack[n]`` (``stack`` ``(N, 3, 3)``) into ``out``;
    returns False when singular (indexed, not sliced: see :func:`mahalanobis2`)."""
    return _inverse(stack[n, 0, 0], stack[n, 0, 1], stack[n, 0, 2], stack[n, 1, 0],
                    stack[n, 1, 1], stack[n, 1, 2], stack[n, 2, 0], stack[n, 2, 1],
                    stack[n, 2, 2], out)


@njit(cache=True)
def cholesky(m, low, floor, share, hold):
    """The lower Cholesky factor of the symmetric ``m``'s leading ``n × n`` block into
    ``low`` ``(n, n)``, n = ``low.shape[0]``. Every pivot (a diagonal entry of ``low``,
    squared) must exceed both ``floor`` and ``share`` times its diagonal entry of ``m``;
    where one does not, ``hold`` sets it to that bound and goes on, else the factorisation
    stops there. Returns whether every pivot passed: ``m`` is positive definite (with that
    margin)."""
    n = low.shape[0]
    low[:, :] = 0.0
    passed = True
    for i in range(n):
        for j in range(i + 1):
            total = m[i, j]
            for k in range(j):
                total -= low[i, k] * low[j, k]
            if i != j:
                low[i, j] = total / low[j, j]
                continue
            bound = max(floor, share * m[i, i])
            if not total > bound:
                if not hold:
                    return False
                passed = False
                total = bound
            low[i, i] = np.sqrt(total)
    return passed


@njit(cache=True)
def predict(x, p, dt, q, zero_velocity):
    """Advance one joint's state ``x`` (6,) and covariance ``p`` (6, 6) by ``dt`` seconds."""
    if zero_velocity:
        for i in range(3):
            x[3 + i] = 0.0
            p[i, i] += q * dt
        return
    # x = F x with F = [[I, dt I], [0, I]]
    for i in range(3):
        x[i] += dt * x[3 + i]
    # P = F P F^T, block-wise
    for i in range(3):
        for j in range(6):
            p[i, j] += dt * p[3 + i, j]
    for i in range(6):
        for j in range(3):
            p[i, j] += dt * p[i, 3 + j]
    q11, q12, q22 = q * dt**3 / 3.0, q * dt**2 / 2.0, q * dt
    for i in range(3):
        p[i, i] += q11
        p[i, 3 + i] += q12
        p[3 + i, i] += q12
        p[3 + i, 3 + i] += q22


@njit(cache=True)
def update(x, p, z, r, work3, inv3, gain):
    """Kalman update of one joint with a position measurement ``z`` (3,), covariance ``r``."""
    for i in range(3):
        for j in range(3):
            work3[i, j] = p[i, j] + r[i, j]
    if not inverse3(work3, inv3):
        return
    for i in range(6):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += p[i, k] * inv3[k, j]
            gain[i, j] = s
    nu0, nu1, nu2 = z[0] - x[0], z[1] - x[1], z[2] - x[2]
    for i in range(6):
        x[i] += gain[i, 0] * nu0 + gain[i, 1] * nu1 + gain[i, 2] * nu2
    # P = P - K P[:3, :]
    old = p[:3, :].copy()
    for i in range(6):
        for j in range(6):
            p[i, j] -= gain[i, 0] * old[0, j] + gain[i, 1] * old[1, j] + gain[i, 2] * old[2, j]
    for i in range(6):
        for j in range(i + 1, 6):
            m = 0.5 * (p[i, j] + p[j, i])
            p[i, j] = m
            p[j, i] = m


@njit(cache=True)
def mahalanobis2(x, p, z, r, c, work3, inv3):
    """Squared Mahalanobis distance of camera ``c``'s report ``z[c]`` ``(C, 3)`` (covariance
    ``r[c]`` ``(C, 3, 3)``) from the prediction ``x`` ``(6,)``, ``p`` ``(6, 6)``; 1e300 when
    the innovation covariance is singular. (Indexed, not sliced: a slice is a new array,
    and each costs a reference count in the joint loop.)"""
    for i in range(3):
        for j in range(3):
            work3[i, j] = p[i, j] + r[c, i, j]
    if not inverse3(work3, inv3):
        return 1e300
    d = 0.0
    for i in range(3):
        for j in range(3):
            d += (z[c, i] - x[i]) * inv3[i, j] * (z[c, j] - x[j])
    return d


@njit(cache=True)
def smooth_previous(out, prev_x, prev_pc, prev_ok, same_person, x, init, pred_x, pred_pp,
                    dt, zero_velocity, cross, inv3, gain):
    """The previous tick's positions smoothed with this tick's measurements, into ``out``
    ``(J, 3)``: one step of the Rauch-Tung-Striebel smoother on positions,
    ``x(k-1|k) = x(k-1|k-1) + C (x(k|k) - x(k|k-1))`` with
    ``C = Cov(x(k-1), x(k) | k-1) P(k|k-1)^-1`` and the cross-covariance ``P_pp + dt P_pv`` of
    the constant-velocity model. ``prev_*`` are the previous tick's filtered state,
    ``pred_*`` this tick's prediction, ``x`` its filtered state; a joint without both is
    the previous estimate unsmoothed (NaN where there was none). ``cross``, ``inv3`` and
    ``gain`` are ``(3, 3)`` work arrays."""
    for j in range(out.shape[0]):
        ok = prev_ok[j] and init[j] and same_person
        if ok:
            for a in range(3):
                for b in range(3):
                    cross[a, b] = prev_pc[j, a, b] + (
                        0.0 if zero_velocity else dt * prev_pc[j, a, 3 + b])
            ok = inverse3(pred_pp[j], inv3)
        if ok:
            for a in range(3):
                for b in range(3):
                    s = 0.0
                    for m in range(3):
                        s += cross[a, m] * inv3[m, b]
                    gain[a, b] = s
            for a in range(3):
                s = prev_x[j, a]
                for b in range(3):
                    s += gain[a, b] * (x[j, b] - pred_x[j, b])
                out[j, a] = s
        else:
            for a in range(3):
                out[j, a] = prev_x[j, a] if prev_ok[j] else np.nan
