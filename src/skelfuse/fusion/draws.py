"""Random streams and resampling for the particle filter (numba).

Each joint owns a counter-based stream: draw k of a stream is splitmix64 (Steele, Lea &
Flood 2014) of ``key + k·γ``, so draws are independent of each other and the loops that make
them vectorise; ``state`` ``(2,)`` uint64 holds a stream's key and its next draw number.
Resampling turns weights into each particle's number of copies and applies them in place.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .config import RESAMPLERS

__all__ = ["RESAMPLERS", "fill_normals", "normal", "resample", "seed_states", "uniform"]


# splitmix64's constants
_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S8, _S11, _S48 = (np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(8),
                                     np.uint64(11), np.uint64(48))
_BYTES = np.uint64(0x00FF00FF00FF00FF)
_ONES = np.uint64(0x0001000100010001)
# a normal deviate: the sum of a draw's eight bytes (Irwin-Hall), standardised
_IH_MEAN = np.float32(8 * 127.5)
_IH_SCALE = np.float32(1.0 / np.sqrt(8 * (256**2 - 1) / 12.0))


def seed_states(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Generator states ``(*shape, 2)`` uint64 (a key drawn from ``rng``, a counter at 0)."""
    states = np.zeros((*shape, 2), np.uint64)
    states[..., 0] = rng.integers(0, np.iinfo(np.int64).max, size=shape, dtype=np.int64)
    return states


@njit(cache=True, inline="always")
def _bits(key, k):
    """Draw ``k`` of the stream ``key``: 64 random bits."""
    z = key + k * _GAMMA
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, inline="always")
def normal(key, k):
    """An approximately normal deviate from draw ``k``: its eight bytes summed (Irwin-Hall
    with eight terms), standardised: unit variance, excess kurtosis -0.15, tails at 4.9σ."""
    z = _bits(key, k)
    pairs = (z & _BYTES) + ((z >> _S8) & _BYTES)
    total = (pairs * _ONES) >> _S48
    return (np.float32(np.int32(total)) - _IH_MEAN) * _IH_SCALE


@njit(cache=True, inline="always")
def uniform(state):
    """The next uniform in (0, 1) of a joint's stream ``state`` ``(2,)`` (key, counter)."""
    z = _bits(state[0], state[1])
    state[1] += np.uint64(1)
    return ((z >> _S11) + 0.5) * (1.0 / 9007199254740992.0)


@njit(cache=True, fastmath=True)
def fill_normals(buf, key, base):
    """Draws ``base``, ``base + 1``, ... of the stream ``key`` as normal deviates into
    ``buf`` ``(M,)`` (its own loop: with the motion model in the same loop, LLVM's cost model
    declines to vectorise either)."""
    for t in range(buf.shape[0]):
        buf[t] = normal(key, base + np.uint64(t))


@njit(cache=True)
def offspring(w, total, kind, state, counts):
    """How many copies of each particle a resampling keeps, into ``counts`` ``(N,)``: in
    proportion to the weights ``w`` (summing to ``total``), N in all."""
    n = w.shape[0]
    step = total / n
    counts[:] = 0
    if kind == 0:  # systematic: the targets (i + u)·step, i = 0 … N-1, for one uniform u
        # particle j takes the targets in (C[j-1], C[j]] of the running sum C: the count of
        # targets up to C[j] is floor(C[j] / step - u) + 1, so no branch is needed
        u = uniform(state)
        inv_step = 1.0 / step
        running = 0.0
        taken = 0
        for j in range(n):
            running += w[j]
            upto = min(max(int(np.floor(running * inv_step - u)) + 1, 0), n)
            counts[j] = upto - taken
            taken = upto
        counts[n - 1] += n - taken  # what rounding left over
    elif kind == 1:  # stratified: a uniform per stratum
        j = 0
        c = np.float64(w[0])
        for i in range(n):
            target = (i + uniform(state)) * step
            while c < target and j < n - 1:
                j += 1
                c += w[j]
            counts[j] += 1
    elif kind == 2:  # residual: floor(N w) copies each, the rest multinomially
        filled = 0
        rest = 0.0
        for j in range(n):
            share = w[j] / step
            copies = int(share)
            counts[j] = copies
            filled += copies
            rest += share - copies
        if filled < n:
            _sorted_draws(w, step, True, rest, n - filled, state, counts)
    else:  # multinomial
        _sorted_draws(w, step, False, total, n, state, counts)


@njit(cache=True)
def _sorted_draws(w, step, residual, total, count, state, counts):
    """``count`` independent draws in proportion to ``w`` (or, ``residual``, to the parts of
    ``w / step`` above a whole number, summing to ``total``), added to ``counts``. Sorted
    uniforms are the running sums of ``count + 1`` exponential deviates over their total
    (generated twice from the same stream position, once for the total), so nothing is
    allocated."""
    n = w.shape[0]
    start = state[1]
    spacing = 0.0
    for _ in range(count + 1):
        spacing -= np.log(uniform(state))
    state[1] = start
    running = 0.0
    j = 0
    share = w[0] / step
    c = share - int(share) if residual else w[0]
    for _ in range(count):
        running -= np.log(uniform(state))
        target = running / spacing * total
        while c < target and j < n - 1:
            j += 1
            share = w[j] / step
            c += share - int(share) if residual else w[j]
        counts[j] += 1
    uniform(state)  # past the last spacing


@njit(cache=True)
def resample(pp, lw, w, total, kind, state, counts, dead):
    """Resample a cloud in place: a particle with k ≥ 1 offspring stays where it is and its
    k - 1 extra copies overwrite particles that have none (listed in ``dead`` ``(N,)``
    scratch); the weights become uniform."""
    offspring(w, total, kind, state, counts)
    n = pp.shape[1]
    n_dead = 0
    for j in range(n):
        dead[n_dead] = j
        n_dead += counts[j] == 0
    k = 0
    for j in range(n):
        for _ in range(counts[j] - 1):
            slot = dead[k]
            k += 1
            for a in range(pp.shape[0]):
                pp[a, slot] = pp[a, j]
    lw[:] = 0.0
