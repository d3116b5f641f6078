"""Copies between arrays of joint states, as loops: numba's array assignment with
broadcasting (``a[k] = b[k]``) compiles its shape checks and error messages, seconds of compile
time for a few lines."""

from __future__ import annotations

from numba import njit

__all__ = ["copy_joint_states"]


@njit(cache=True)
def copy_joint_states(x_out, pc_out, x, pc):
    """``x_out`` ``(J, 6)`` ← ``x``, ``pc_out`` ``(J, 6, 6)`` ← ``pc``."""
    for j in range(x.shape[0]):
        for a in range(x.shape[1]):
            x_out[j, a] = x[j, a]
            for b in range(pc.shape[2]):
                pc_out[j, a, b] = pc[j, a, b]
