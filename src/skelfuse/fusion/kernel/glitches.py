"""Joints no person can have: further from the middle of their skeleton than a body reaches.

:func:`far_joints` is compiled (numba): it runs on every camera's bodies before fusion (a
tracker's glitch is ignored) and on the fused skeletons after it (a filter that lost its way
under extreme settings reports nothing rather than a joint metres off), about a microsecond
per body, where numpy's sorts and reductions cost as much as the whole tick loop.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["far_joints"]


@njit(cache=True)
def _kth(values, count, k):
    """The ``k``-th smallest of ``values[:count]``: the value with ``k`` or fewer below it and
    more than ``k`` at or below it (counted without branches, which keeps the loop fast on a
    few dozen joints where a quickselect stalls on mispredicted branches)."""
    for i in range(count):
        value = values[i]
        less = 0
        at_most = 0
        for q in range(count):
            less += values[q] < value
            at_most += values[q] <= value
        if less <= k < at_most:
            return value
    return values[0]


@njit(cache=True)
def far_joints(positions, seen, core, radius, out):
    """``out[n, j]``: joint ``j`` of body ``n`` is seen and lies further than ``radius``
    metres from the middle of the body: the per-axis median of its seen ``core`` joints (the
    torso), or of all its seen joints when fewer than three core joints are seen.

    The torso, not every joint, makes the middle: a skeleton with many head and hand joints
    (the Azure Kinect's 32) has its all-joint median at the head when the arms are raised,
    and the feet 1.5 m from it. ``positions`` ``(N, J, 3)`` metres (any frame), ``seen``
    ``(N, J)`` bool, ``core`` ``(J,)`` bool, ``out`` ``(N, J)`` bool, all False on entry (only
    the far joints are set). A seen joint whose position is not finite counts as far.
    """
    n_bodies, n_joints = seen.shape
    buffer = np.empty(n_joints)
    centre = np.empty(3)
    for n in range(n_bodies):
        count = 0
        in_core = 0
        for j in range(n_joints):
            if seen[n, j]:
                count += 1
                if core[j]:
                    in_core += 1
        if count == 0:
            continue
        only_core = in_core >= 3
        for a in range(3):
            m = 0
            for j in range(n_joints):
                if seen[n, j] and (core[j] or not only_core):
                    buffer[m] = positions[n, j, a]
                    m += 1
            low = _kth(buffer, m, (m - 1) // 2)
            centre[a] = low if m % 2 else 0.5 * (low + _kth(buffer, m, m // 2))
        for j in range(n_joints):
            if seen[n, j]:
                d0 = positions[n, j, 0] - centre[0]
                d1 = positions[n, j, 1] - centre[1]
                d2 = positions[n, j, 2] - centre[2]
                if not np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) <= radius:
                    out[n, j] = True
