"""The constrain stage: bone lengths held to what was learned for a person (numba).

Lengths are learned by the fusion kernel (the median of a histogram of measured lengths from
frames where both ends of a bone are tracked); :func:`constrain_bones` corrects one person's
joint positions towards them, along the hierarchy.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["BIN", "BINS", "constrain_bones", "learn_bone_lengths"]

#: Bone-length histogram: 2 mm bins up to 1.2 m.
BIN = 0.002
BINS = 600


@njit(cache=True)
def learn_bone_lengths(hist, count, median_bin, below_median, learned, measured, tracked,
                       bones, frame, min_samples, update_every):
    """One person's bone lengths from one frame: every bone with both ends tracked adds its
    length in ``measured`` ``(J, 3)`` (this frame's fused measurements, not the constrained
    estimate, which would only confirm itself) to its histogram ``hist`` ``(B, BINS)``; the
    learned length ``learned`` ``(B,)`` is the histogram's median once ``min_samples`` are in,
    re-estimated with every sample while they are few (under ten times that), then every
    ``update_every`` frames. The median bin is moved from where it was (``median_bin``, with
    ``below_median`` samples under it), not searched for afresh."""
    n_bones = bones.shape[0]
    for i in range(n_bones):
        a, c = bones[i, 0], bones[i, 1]
        if tracked[a] and tracked[c]:
            d = np.sqrt(((measured[c] - measured[a]) ** 2).sum())
            bin_ = int(d / BIN)
            if bin_ < hist.shape[1]:
                hist[i, bin_] += 1.0
                count[i] += 1
                if bin_ < median_bin[i]:
                    below_median[i] += 1.0
    periodic = frame % update_every == 0
    for i in range(n_bones):
        early = count[i] < 10 * min_samples and tracked[bones[i, 0]] and tracked[bones[i, 1]]
        if (periodic or early) and count[i] >= min_samples:
            # the first bin whose cumulative count reaches half
            half = 0.5 * count[i]
            m = median_bin[i]
            below = below_median[i]
            while m > 0 and below >= half:
                m -= 1
                below -= hist[i, m]
            while below + hist[i, m] < half:
                below += hist[i, m]
                m += 1
            median_bin[i] = m
            below_median[i] = below
            learned[i] = (m + 0.5) * BIN


@njit(cache=True)
def constrain_bones(positions, covariance, ok, learned, bound, bones, tolerance, stiffness,
                    sweeps):
    """Bone constraints on one person: ``positions`` ``(J, >=3)`` corrected in place.

    Parents first, a bone outside ``tolerance`` of its learned length (``learned`` ``(N,)``
    m) is brought inside and pulled ``stiffness`` of the rest of the way to it; a bone not
    learned yet (``learned`` 0) that is longer than its ``bound`` ``(N,)`` m is brought to
    it. The two ends move in proportion to their position variances (from ``covariance``
    ``(J, 6, 6)``), so a joint that is only predicted follows a well-seen one. ``sweeps``
    passes let neighbouring corrections settle.
    """
    for _sweep in range(sweeps):
        for i in range(bones.shape[0]):
            a, c = bones[i, 0], bones[i, 1]
            if not ok[a] or not ok[c]:
                continue
            dx = positions[c, 0] - positions[a, 0]
            dy = positions[c, 1] - positions[a, 1]
            dz = positions[c, 2] - positions[a, 2]
            d = np.sqrt(dx * dx + dy * dy + dz * dz)
            if d < 1e-9:
                continue
            if learned[i] > 0.0:
                target = min(max(d, learned[i] * (1.0 - tolerance)),
                             learned[i] * (1.0 + tolerance))
                target += stiffness * (learned[i] - target)
            else:
                target = min(d, bound[i])
            if target == d:
                continue
            va = covariance[a, 0, 0] + covariance[a, 1, 1] + covariance[a, 2, 2]
            vc = covariance[c, 0, 0] + covariance[c, 1, 1] + covariance[c, 2, 2]
            wc = vc / (va + vc) if va + vc > 0 else 0.5
            step = (target - d) / d
            positions[c, 0] += wc * step * dx
            positions[c, 1] += wc * step * dy
            positions[c, 2] += wc * step * dz
            positions[a, 0] -= (1.0 - wc) * step * dx
            positions[a, 1] -= (1.0 - wc) * step * dy
            positions[a, 2] -= (1.0 - wc) * step * dz
