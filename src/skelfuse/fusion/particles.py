"""The particle filter (thesis §2.7, §3.2.6): a cloud of particles per joint, batched over
joints and compiled with numba.

The fusion kernel (:func:`~skelfuse.fusion.kernel.ticks.fuse_ticks`) runs the same association,
labels, observation model, update rules and gating for every filter; each tick it hands this
module one fused Gaussian measurement per joint, ``z`` ``(3,)`` metres (world frame) with its
information matrix ``R⁻¹`` ``(3, 3)``: the product of the kept cameras' Gaussian
likelihoods, which is exact for every rule, so the ``sequential`` rule costs one weighting
per particle like the others. :func:`advance_person` then, per joint and in parallel over
joints:

1. moves every particle by the motion model (zero velocity: a random walk; constant
   velocity: the continuous white-noise acceleration model, position and velocity noise
   drawn correlated, as the Kalman filter predicts them), plus any pending shift the kernel
   asked for (bone constraints, re-acquisition, see ``shift``);
2. adds ``-½ (x - z)ᵀ R⁻¹ (x - z)`` to each particle's log weight (weights live in log form,
   normalised each tick so they cannot underflow);
3. resamples when the effective sample size falls below a share of the particle count
   (systematic by default; stratified, residual and multinomial are there to compare);
4. writes the estimate (weighted mean, or the thesis's histogram mode) and the cloud's
   weighted covariance into the kernel's Gaussian summary ``x`` ``(6,)``, ``pc`` ``(6, 6)``,
   which is what gating, bone constraints and the one-frame smoother read.

Steps 1 and 2 are one branch-free pass over the particles that LLVM vectorises, the
weighted sums a second; nothing is allocated per tick. Particles are float32 in a structure
of arrays ``(D, N)``: D = 3 (position) for zero velocity, 6 (position, velocity) for
constant velocity; sums are float64. Random numbers are counter-based (splitmix64 of a
per-joint key and a draw counter), so no particle waits for another's draw; a normal
deviate is the standardised sum of one draw's eight bytes (Irwin–Hall: unit variance, tails
at 4.9 σ), and the exponential of a log weight is a polynomial, so the pass needs no
library call and no table lookup (gathers defeat the vectoriser on this CPU). Every joint
owns its stream, seeded from a :class:`numpy.random.Generator`, so a run repeats exactly
for a seed whatever the thread count.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange, types
from numba.extending import intrinsic

from .config import ESTIMATORS
from .draws import RESAMPLERS, fill_normals, normal, resample, seed_states
from .kernel.facing import swap_rows
from .kernel.kalman import cholesky, inverse3, update

__all__ = ["ESTIMATORS", "RESAMPLERS", "advance_person", "draw_clouds", "follow_moves",
           "seed_states", "swap_clouds"]


# 2^f on [0, 1): a degree-5 polynomial fitted for relative error (1.6e-7)
_E0, _E1, _E2 = np.float32(0.99999993), np.float32(0.69315296), np.float32(0.24015454)
_E3, _E4, _E5 = np.float32(0.05582358), np.float32(0.00899259), np.float32(0.00187623)
_LOG2E = np.float32(1.4426950408889634)
_SUPPRESSED = np.float32(1e30)
#: Histogram of the mode estimator: this many cells per axis around the weighted mean.
HIST_SIDE = 32
HIST_CELLS = HIST_SIDE**3
#: Sums a cloud's pass leaves: Σw, Σw², Σw·d (6), the position block of Σw·d·dᵀ (6), each
#: axis's position-velocity product (3) and velocity square (3).
N_SUMS = 20

# indices into the particle filter's float parameter vector
P_ESS, P_GRID, P_BIN, P_GATE, P_RESCUE = range(5)
N_PFLOAT = 5
# ... and its integer one
P_RESAMPLER, P_ESTIMATOR = range(2)
N_PINT = 2


@intrinsic
def _float_from_bits(typingctx, bits):
    """The float32 whose IEEE bits are the int32 ``bits`` (an LLVM bitcast)."""
    sig = types.float32(types.int32)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.float32))

    return sig, codegen


@njit(cache=True, inline="always")
def _exp_neg(x):
    """exp(x) for float32 x <= 0, from 2^(x·log2 e) split into its integer part (built as
    float bits) and fraction (a polynomial, 1.6e-7): branch free, so loops around it
    vectorise. Relative error under 1e-5 (the float32 argument's own rounding); below about
    -86.6 it returns about 2⁻¹²⁵ (2.4e-38, never a denormal, which costs a microcode
    assist)."""
    t = max(x * _LOG2E, np.float32(-125.0))
    whole = np.floor(t)
    f = t - whole
    p = _E0 + f * (_E1 + f * (_E2 + f * (_E3 + f * (_E4 + f * _E5))))
    return p * _float_from_bits((np.int32(whole) + np.int32(127)) << np.int32(23))


@njit(cache=True, fastmath=True)
def _fast_exp(x):
    """:func:`_exp_neg` over an array ``(N,)`` float32 (to check it)."""
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = _exp_neg(x[i])
    return out


@njit(cache=True, inline="always")
def _weigh(p0, p1, p2, r0, r1, r2, i00, i01, i02, i11, i12, i22, lwi, gate):
    """A particle's new log weight: minus half its squared Mahalanobis distance from the
    measurement ``r`` (information ``i``, off-diagonal terms doubled); beyond ``gate`` it is
    suppressed (thesis §3.2.5: particles that stray too far off the measurement)."""
    d0 = p0 - r0
    d1 = p1 - r1
    d2 = p2 - r2
    m = d0 * (i00 * d0 + i01 * d1 + i02 * d2) + d1 * (i11 * d1 + i12 * d2) + i22 * d2 * d2
    return lwi - np.float32(0.5) * m - _SUPPRESSED * np.float32(m > gate)


@njit(cache=True, inline="always")
def _on_grid(p, grid, inv_grid):
    return np.floor(p * inv_grid + np.float32(0.5)) * grid


@njit(cache=True)
def _draw(pp, lw, x, pc, state):
    """Fill a cloud ``pp`` ``(D, N)`` from the Gaussian ``x`` ``(6,)``, ``pc`` ``(6, 6)``
    (its first D dimensions, correlations included); uniform weights."""
    n, dims = pp.shape[1], pp.shape[0]
    low = np.empty((dims, dims))
    cholesky(pc, low, 1e-12, 0.0, True)  # every pivot held at (1 µm)² or more
    key, base = state[0], state[1]
    deviate = np.empty(dims)
    for i in range(n):
        k = base + np.uint64(dims * i)
        for a in range(dims):
            deviate[a] = normal(key, k + np.uint64(a))
        for a in range(dims):
            value = x[a]
            for b in range(a + 1):
                value += low[a, b] * deviate[b]
            pp[a, i] = value
        lw[i] = 0.0
    state[1] = base + np.uint64(dims * n)


@njit(cache=True, fastmath=True)
def _move_cv(pp, lw, w, noise, shift, dt, q, ref, info, gate, grid):
    """Constant velocity: move every particle of ``pp`` ``(6, N)`` (position, velocity) by
    the pending ``shift`` ``(6,)`` and the motion model over ``dt`` (white-noise
    acceleration of density ``q``; position and velocity noise, correlated, made from the
    normal deviates ``noise`` ``(6, N)``), then weigh it against the measurement ``ref`` of
    information ``info`` (zero: no measurement). Writes log weights to ``lw`` and linear
    ones, ``exp(lw)``, to ``w``."""
    n = pp.shape[1]
    l11 = np.float32(np.sqrt(q * dt**3 / 3.0))
    l21 = np.float32(np.sqrt(3.0 * q * dt) / 2.0)
    l22 = np.float32(np.sqrt(q * dt) / 2.0)
    fdt = np.float32(dt)
    s0, s1, s2 = np.float32(shift[0]), np.float32(shift[1]), np.float32(shift[2])
    s3, s4, s5 = np.float32(shift[3]), np.float32(shift[4]), np.float32(shift[5])
    r0, r1, r2 = np.float32(ref[0]), np.float32(ref[1]), np.float32(ref[2])
    i00, i11, i22 = np.float32(info[0, 0]), np.float32(info[1, 1]), np.float32(info[2, 2])
    i01, i02 = np.float32(2.0 * info[0, 1]), np.float32(2.0 * info[0, 2])
    i12 = np.float32(2.0 * info[1, 2])
    fgate = np.float32(gate)
    rounding = grid > 0.0
    fgrid = np.float32(grid)
    inv_grid = np.float32(1.0 / grid) if rounding else np.float32(0.0)
    for i in range(n):
        a0, a1, a2 = noise[0, i], noise[1, i], noise[2, i]
        a3, a4, a5 = noise[3, i], noise[4, i], noise[5, i]
        v0 = pp[3, i] + s3
        v1 = pp[4, i] + s4
        v2 = pp[5, i] + s5
        p0 = pp[0, i] + s0 + fdt * v0 + l11 * a0
        p1 = pp[1, i] + s1 + fdt * v1 + l11 * a1
        p2 = pp[2, i] + s2 + fdt * v2 + l11 * a2
        if rounding:  # the thesis's grid (§3.2.6): positions rounded to it
            p0 = _on_grid(p0, fgrid, inv_grid)
            p1 = _on_grid(p1, fgrid, inv_grid)
            p2 = _on_grid(p2, fgrid, inv_grid)
        pp[0, i] = p0
        pp[1, i] = p1
        pp[2, i] = p2
        pp[3, i] = v0 + l21 * a0 + l22 * a3
        pp[4, i] = v1 + l21 * a1 + l22 * a4
        pp[5, i] = v2 + l21 * a2 + l22 * a5
        lwi = _weigh(p0, p1, p2, r0, r1, r2, i00, i01, i02, i11, i12, i22, lw[i], fgate)
        lw[i] = lwi
        w[i] = _exp_neg(lwi)


@njit(cache=True, fastmath=True)
def _move_zv(pp, lw, w, noise, shift, dt, q, ref, info, gate, grid):
    """Zero velocity (the thesis's model): :func:`_move_cv` for ``pp`` ``(3, N)``, a random
    walk of density ``q``.

    The set-up and the loop's tail repeat :func:`_move_cv` on purpose: moved into a shared
    helper (a tuple of float32 terms, an inlined tail), LLVM no longer vectorised either
    loop and both ran 7 times slower (measured 2026-12-16)."""
    n = pp.shape[1]
    l11 = np.float32(np.sqrt(q * dt))
    s0, s1, s2 = np.float32(shift[0]), np.float32(shift[1]), np.float32(shift[2])
    r0, r1, r2 = np.float32(ref[0]), np.float32(ref[1]), np.float32(ref[2])
    i00, i11, i22 = np.float32(info[0, 0]), np.float32(info[1, 1]), np.float32(info[2, 2])
    i01, i02 = np.float32(2.0 * info[0, 1]), np.float32(2.0 * info[0, 2])
    i12 = np.float32(2.0 * info[1, 2])
    fgate = np.float32(gate)
    rounding = grid > 0.0
    fgrid = np.float32(grid)
    inv_grid = np.float32(1.0 / grid) if rounding else np.float32(0.0)
    for i in range(n):
        p0 = pp[0, i] + s0 + l11 * noise[0, i]
        p1 = pp[1, i] + s1 + l11 * noise[1, i]
        p2 = pp[2, i] + s2 + l11 * noise[2, i]
        if rounding:
            p0 = _on_grid(p0, fgrid, inv_grid)
            p1 = _on_grid(p1, fgrid, inv_grid)
            p2 = _on_grid(p2, fgrid, inv_grid)
        pp[0, i] = p0
        pp[1, i] = p1
        pp[2, i] = p2
        lwi = _weigh(p0, p1, p2, r0, r1, r2, i00, i01, i02, i11, i12, i22, lw[i], fgate)
        lw[i] = lwi
        w[i] = _exp_neg(lwi)


@njit(cache=True, fastmath=True)
def _sums(pp, w, ref, sums):
    """The weighted sums of a cloud into ``sums`` ``(N_SUMS,)`` float64 (listed at
    :data:`N_SUMS`), offsets taken from ``ref`` ``(3,)`` (velocities from 0)."""
    n = pp.shape[1]
    cv = pp.shape[0] == 6
    r0, r1, r2 = ref[0], ref[1], ref[2]
    t_w = t_w2 = 0.0
    m0 = m1 = m2 = m3 = m4 = m5 = 0.0
    c00 = c01 = c02 = c11 = c12 = c22 = 0.0
    c03 = c14 = c25 = c33 = c44 = c55 = 0.0
    for i in range(n):
        wd = np.float64(w[i])
        d0 = pp[0, i] - r0
        d1 = pp[1, i] - r1
        d2 = pp[2, i] - r2
        t_w += wd
        t_w2 += wd * wd
        e0, e1, e2 = wd * d0, wd * d1, wd * d2
        m0 += e0
        m1 += e1
        m2 += e2
        c00 += e0 * d0
        c01 += e0 * d1
        c02 += e0 * d2
        c11 += e1 * d1
        c12 += e1 * d2
        c22 += e2 * d2
        if cv:
            v0 = np.float64(pp[3, i])
            v1 = np.float64(pp[4, i])
            v2 = np.float64(pp[5, i])
            m3 += wd * v0
            m4 += wd * v1
            m5 += wd * v2
            c03 += e0 * v0
            c14 += e1 * v1
            c25 += e2 * v2
            c33 += wd * v0 * v0
            c44 += wd * v1 * v1
            c55 += wd * v2 * v2
    sums[0] = t_w
    sums[1] = t_w2
    sums[2] = m0
    sums[3] = m1
    sums[4] = m2
    sums[5] = m3
    sums[6] = m4
    sums[7] = m5
    sums[8] = c00
    sums[9] = c01
    sums[10] = c02
    sums[11] = c11
    sums[12] = c12
    sums[13] = c22
    sums[14] = c03
    sums[15] = c14
    sums[16] = c25
    sums[17] = c33
    sums[18] = c44
    sums[19] = c55


@njit(cache=True)
def _reweigh(lw, w):
    """Shift a cloud's log weights ``lw`` so the largest is 0 and recompute the linear ones
    ``w``: for a cloud whose every weight underflowed (a measurement far from all of it). A
    cloud whose every particle was suppressed is weighed alike."""
    top = -np.inf
    for i in range(lw.shape[0]):
        top = max(top, lw[i])
    if top < -1e29:
        lw[:] = 0.0
        top = 0.0
    for i in range(lw.shape[0]):
        lw[i] -= top
        w[i] = _exp_neg(lw[i])


@njit(cache=True)
def _summary(sums, ref, x, pc):
    """Weighted mean and covariance from the sums of :func:`_sums` into ``x`` ``(6,)`` and
    ``pc`` ``(6, 6)`` (velocities of different axes taken as uncorrelated). A cloud that
    resampling collapsed onto one particle has no spread: variances are held to at least
    (10 µm)² and correlations to at most 1, so nothing downstream divides by a variance
    that cancellation made zero or negative."""
    total = sums[0]
    mean = np.empty(6)
    for a in range(6):
        mean[a] = sums[2 + a] / total
    pc[:, :] = 0.0
    k = 8
    for a in range(3):
        for b in range(a, 3):
            pc[a, b] = pc[b, a] = sums[k] / total - mean[a] * mean[b]
            k += 1
    for a in range(3):
        pc[a, 3 + a] = pc[3 + a, a] = sums[14 + a] / total - mean[a] * mean[3 + a]
        pc[3 + a, 3 + a] = sums[17 + a] / total - mean[3 + a] * mean[3 + a]
    for a in range(6):
        pc[a, a] = max(pc[a, a], 1e-10)
    for a in range(6):
        for b in range(a + 1, 6):
            bound = 0.999 * np.sqrt(pc[a, a] * pc[b, b])
            pc[a, b] = pc[b, a] = min(max(pc[a, b], -bound), bound)
    _hold_positive(pc)
    for a in range(3):
        x[a] = ref[a] + mean[a]
        x[3 + a] = mean[3 + a]


@njit(cache=True)
def _hold_positive(pc):
    """Shrink the cross-axis position terms of a summary ``pc`` ``(6, 6)`` until it is
    positive definite. Leaving out the velocities' cross-axis terms (see :func:`_summary`)
    can leave a matrix that is not a covariance at all: a cloud whose positions are
    correlated across axes and whose velocities follow its positions closely (a fast joint,
    much process noise) gave one with a negative eigenvalue, and the fixed-lag smoother
    over several frames amplified that tick by tick to joints 20 m away. With velocities
    of different axes uncorrelated, ``pc`` is positive definite exactly when each velocity
    variance is positive and the positions' block less what each axis's velocity explains
    (its Schur complement) is; the latter's cross-axis terms are halved until it is."""
    s = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            s[a, b] = pc[a, b]
        s[a, a] -= pc[a, 3 + a] * pc[a, 3 + a] / pc[3 + a, 3 + a]
    low = np.empty((3, 3))
    scale = 1.0
    # each pivot at least a millionth of its variance: positive definite, with a margin
    while scale > 0.0 and not cholesky(s, low, 0.0, 1e-6, False):
        scale = 0.5 * scale if scale > 2e-3 else 0.0
        for a in range(3):
            for b in range(3):
                if a != b:
                    s[a, b] = pc[a, b] * scale
    if scale == 1.0:
        return
    for a in range(3):
        for b in range(3):
            if a != b:
                pc[a, b] *= scale


@njit(cache=True)
def _mode(pp, w, uniform, x, grid, width, hist, out):
    """The thesis's histogram estimate into ``out`` ``(3,)``: the cell (of side ``grid``
    where the state is on a grid, else ``width``) holding the most particle weight, within
    ``HIST_SIDE`` cells around the mean ``x``; on a grid its centre, else the weighted mean
    of the particles in it."""
    n = pp.shape[1]
    side = grid if grid > 0.0 else width
    half_side = HIST_SIDE // 2
    centre = np.empty(3, np.int64)
    for a in range(3):
        centre[a] = int(np.floor(x[a] / side + 0.5))
    hist[:] = 0.0
    for i in range(n):
        cell = 0
        inside = True
        for a in range(3):
            c = int(np.floor(pp[a, i] / side + 0.5)) - centre[a] + half_side
            if c < 0 or c >= HIST_SIDE:
                inside = False
            cell = cell * HIST_SIDE + c
        if inside:
            hist[cell] += 1.0 if uniform else w[i]
    best = 0
    for cell in range(HIST_CELLS):
        if hist[cell] > hist[best]:
            best = cell
    cells = np.empty(3, np.int64)
    rest = best
    for a in range(2, -1, -1):
        cells[a] = rest % HIST_SIDE + centre[a] - half_side
        rest //= HIST_SIDE
    if grid > 0.0 or hist[best] <= 0.0:
        for a in range(3):
            out[a] = cells[a] * side if hist[best] > 0.0 else x[a]
        return
    total = 0.0
    acc = np.zeros(3)
    for i in range(n):
        here = True
        for a in range(3):
            if int(np.floor(pp[a, i] / side + 0.5)) != cells[a]:
                here = False
        if here:
            wi = 1.0 if uniform else w[i]
            total += wi
            for a in range(3):
                acc[a] += wi * pp[a, i]
    for a in range(3):
        out[a] = acc[a] / total


@njit(cache=True, parallel=True)
def advance_person(parts, logw, states, shift, uniform, tally, mode, z, info, x, pc, dt,
                   q_joint, init, pf, pi, noises, counts, dead, wbuf, hist):
    """One tick of one person's particle filters, in parallel over joints.

    Per joint ``j``: ``mode[j]`` 0 predicts only where the joint is estimated (``init[j]``;
    no measurement: the cloud spreads) and else leaves it; 2 predicts and weighs with the
    measurement ``z[j]`` ``(3,)`` of information ``info[j]`` ``(3, 3)``; 3 starts the cloud
    afresh from the Gaussian ``x[j]``, ``pc[j]``.

    The person's clouds: ``parts`` ``(J, D, N)`` float32, ``logw`` ``(J, N)`` float32,
    ``states`` ``(J, 2)`` uint64 (stream key and draw counter), ``shift`` ``(J, 6)``
    (pending moves, applied and cleared here) and ``uniform`` ``(J,)`` (weights all
    equal); ``tally`` ``(J, 2)`` counts each joint's measured ticks and rescued ones.
    ``x`` ``(J, 6)`` and ``pc`` ``(J, 6, 6)`` receive the estimate and the cloud's
    covariance. ``dt`` seconds since the last tick; ``q_joint`` ``(J,)`` process noise.
    ``noises`` ``(T, D, N)``, ``counts``, ``dead``, ``wbuf`` and ``hist`` are
    scratch, one row per thread."""
    n_joints = parts.shape[0]
    cv = parts.shape[1] == 6
    for j in prange(n_joints):
        todo = mode[j]
        mode[j] = 0
        if todo == 0 and not init[j]:
            continue
        tid = numba.get_thread_id()
        pp, lw, w, state = parts[j], logw[j], wbuf[tid], states[j]
        if todo == 3:
            _draw(pp, lw, x[j], pc[j], state)
            uniform[j] = True
            shift[j, :] = 0.0
            continue
        measured = todo == 2
        ref = np.empty(3)
        nothing = np.zeros((3, 3))
        for a in range(3):
            ref[a] = z[j, a] if measured else x[j, a]
        gate = pf[P_GATE] if pf[P_GATE] > 0.0 and measured else 3.0e38
        weigh = info[j] if measured else nothing
        noise = noises[tid]
        fill_normals(noise.reshape(-1), state[0], state[1])
        state[1] += np.uint64(noise.size)
        if cv:
            _move_cv(pp, lw, w, noise, shift[j], dt, q_joint[j], ref, weigh, gate, pf[P_GRID])
        else:
            _move_zv(pp, lw, w, noise, shift[j], dt, q_joint[j], ref, weigh, gate, pf[P_GRID])
        shift[j, :] = 0.0
        sums = np.empty(N_SUMS)
        _sums(pp, w, ref, sums)
        if not sums[0] > 1e-30:
            _reweigh(lw, w)
            _sums(pp, w, ref, sums)
        total = sums[0]
        ess = total * total / sums[1]
        if measured:
            tally[j, 0] += 1
        if measured and ess < pf[P_RESCUE] * pp.shape[1]:
            # the measurement fell in the cloud's tail (a sudden stop or turn the motion
            # model did not foresee): the few particles near it would leave a cloud with
            # no spread, and the next measurements would look like outliers. Redraw it from
            # the Gaussian posterior of its own prediction and the measurement instead
            # (x[j], pc[j] still hold the prediction: a Kalman update turns them into it)
            r, work3, inv3, gain = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), \
                np.empty((6, 3))
            if inverse3(info[j], r):
                update(x[j], pc[j], z[j], r, work3, inv3, gain)
                _draw(pp, lw, x[j], pc[j], state)
                uniform[j] = True
                tally[j, 1] += 1
                continue
        _summary(sums, ref, x[j], pc[j])
        if measured:
            uniform[j] = False
            log_total = np.float32(np.log(total))
            for i in range(lw.shape[0]):
                lw[i] -= log_total
        if pi[P_ESTIMATOR] == 1:  # the mode of the weighted cloud (before any resampling)
            _mode(pp, w, uniform[j], x[j], pf[P_GRID], pf[P_BIN], hist[tid], x[j, :3])
        if measured and ess < pf[P_ESS] * pp.shape[1]:
            resample(pp, lw, w, total, pi[P_RESAMPLER], state, counts[tid], dead[tid])
            uniform[j] = True


@njit(cache=True)
def follow_moves(x, shift, share, old):
    """Re-acquisition: move each joint's estimate ``x[j]`` ``(J, 6)`` to
    ``old[j] + share[j]·(x[j] - old[j])`` where ``share[j] < 1`` (the share of the move taken
    this tick), and its cloud by the same amount (a pending ``shift``, applied with the next
    tick's motion); every share returns to 1."""
    for j in range(x.shape[0]):
        if share[j] < 1.0:
            for a in range(6):
                target = old[j, a] + share[j] * (x[j, a] - old[j, a])
                shift[j, a] += target - x[j, a]
                x[j, a] = target
            share[j] = 1.0


@njit(cache=True, no_cpython_wrapper=True)
def swap_clouds(parts, logw, states, shift, uniform, mirror):
    """Mirror one person's clouds as a whole (with :func:`~skelfuse.fusion.facing.swap_sides`):
    every left joint's particles ``parts`` ``(J, D, S)``, weights ``logw`` ``(J, S)``,
    generator ``states`` ``(J, 2)``, pending ``shift`` ``(J, 6)`` and ``uniform`` flag trade
    places with its right counterpart's."""
    joints = parts.shape[0]
    swap_rows(parts.reshape((joints, parts.shape[1] * parts.shape[2])), mirror)
    swap_rows(logw, mirror)
    swap_rows(states, mirror)
    swap_rows(shift, mirror)
    for j in range(joints):
        jm = mirror[j]
        if jm > j:
            uniform[j], uniform[jm] = uniform[jm], uniform[j]


@njit(cache=True)
def draw_clouds(parts, logw, states, shift, uniform, x, pc, init):
    """Every estimated joint's cloud ``parts`` ``(P, J, D, N)`` drawn afresh from its
    Gaussian ``x`` ``(P, J, 6)``, ``pc`` ``(P, J, 6, 6)`` (a fuser switched to the particle
    filter, or to another particle count, keeps its estimates this way)."""
    for p in range(parts.shape[0]):
        for j in range(parts.shape[1]):
            if init[p, j]:
                _draw(parts[p, j], logw[p, j], x[p, j], pc[p, j], states[p, j])
                uniform[p, j] = True
                for a in range(6):
                    shift[p, j, a] = 0.0

