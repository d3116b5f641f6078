"""Stage 5 of a tick, per joint: combine the kept reports into one measurement by the rule.

``covariance`` and ``sequential``: information-weighted (the inverse-covariance form of thesis
§2.8.1; ``sequential`` then updates once per camera, but its fused measurement is this one);
``average`` and the best-camera rules: the plain mean; ``weighted-average``: the best camera
at ``best_weight``, every other at ``other_weight``. The same weights combine the raw reports
(offsets not taken out): the consensus each camera's offset is measured against.
"""

from __future__ import annotations

from numba import njit

from .kalman import inverse3, inverse3_at
from .types import RULE_COVARIANCE, RULE_SEQUENTIAL, RULE_WEIGHTED

__all__ = ["combine"]


@njit(cache=True)
def _information_weighted(keep, z_cam, z_raw, r_cam, z, raw_z, r, info, info_z, inv3):
    info[:, :] = 0.0
    info_z[:] = 0.0
    raw_z[:] = 0.0
    for c in range(keep.shape[0]):
        if keep[c]:
            inverse3_at(r_cam, c, inv3)
            for a in range(3):
                for b in range(3):
                    info[a, b] += inv3[a, b]
                    info_z[a] += inv3[a, b] * z_cam[c, b]
                    raw_z[a] += inv3[a, b] * z_raw[c, b]
    inverse3(info, r)
    for a in range(3):
        z[a] = r[a, 0] * info_z[0] + r[a, 1] * info_z[1] + r[a, 2] * info_z[2]
    r0, r1, r2 = raw_z[0], raw_z[1], raw_z[2]
    for a in range(3):
        raw_z[a] = r[a, 0] * r0 + r[a, 1] * r1 + r[a, 2] * r2
    return True


@njit(cache=True)
def _weighted_mean(rule, best_cam, params, keep, z_cam, z_raw, r_cam, z, raw_z, r):
    total = 0.0
    z[:] = 0.0
    raw_z[:] = 0.0
    r[:, :] = 0.0
    for c in range(keep.shape[0]):
        if keep[c]:
            w = 1.0
            if rule == RULE_WEIGHTED:
                w = params.best_weight if c == best_cam else params.other_weight
            total += w
            for a in range(3):
                z[a] += w * z_cam[c, a]
                raw_z[a] += w * z_raw[c, a]
                for b in range(3):
                    r[a, b] += w * w * r_cam[c, a, b]
    if total * total <= 0.0:  # no weight at all, or weights so small they underflow
        return False
    for a in range(3):
        z[a] /= total
        raw_z[a] /= total
        for b in range(3):
            r[a, b] /= total * total
    return True


@njit(cache=True)
def combine(best_cam, params, keep, z_cam, z_raw, r_cam, z, raw_z, r, info, info_z, inv3):
    """The kept reports (``keep`` ``(C,)``; ``z_cam``, ``z_raw`` ``(C, 3)`` m, ``r_cam``
    ``(C, 3, 3)``) as one measurement ``z`` ``(3,)`` metres with covariance ``r``
    ``(3, 3)``, and the raw consensus ``raw_z``. Returns False when the weights leave
    nothing (every kept report weighted 0)."""
    if params.rule == RULE_COVARIANCE or params.rule == RULE_SEQUENTIAL:
        return _information_weighted(keep, z_cam, z_raw, r_cam, z, raw_z, r, info, info_z,
                                     inv3)
    return _weighted_mean(params.rule, best_cam, params, keep, z_cam, z_raw, r_cam, z, raw_z,
                          r)
