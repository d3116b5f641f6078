"""Each camera's slowly varying error in each joint, relative to the cameras' consensus.

A camera's report of a joint is biased by the body's shape and the camera's view (a
shoulder seen from the side sits a few centimetres off); ``offset`` ``(C, J, 3)`` metres is
an exponential average of its report minus the fused measurement of the raw reports, over
``offset_time`` seconds. It is taken out of the camera's reports, so a camera that stops or
starts reporting a joint (occlusion, an inferred flicker, a gated spike) moves the estimate by
its noise, not by its bias.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["follow_offsets"]


@njit(cache=True)
def follow_offsets(offset_j, teach, zraw, consensus, restart, alpha, limit):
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
