"""Stage 4 of a tick, per joint: gate each counted report against the prediction.

A report further than the joint's hard gate (squared Mahalanobis distance of the innovation)
is rejected; one past the soft gate is trusted less the more surprising it is (its covariance
inflated by ``d² / soft``: a Cauchy-like weight), so a spike inside the gate cannot outweigh
the others. The soft gate counts from the report that agrees best, so when every report is
surprised (a fast move) none is singled out. When every tracked report fails, the inferred
ones may still hold; after ``force_after`` frames of rejection the joint restarts from its
reports.
"""

from __future__ import annotations

from numba import njit

from .kalman import mahalanobis2

__all__ = ["gate_reports"]


@njit(cache=True)
def _soft_gate(x, pc, estimated, params, gating, used, z_cam, r_cam, d2, work3, inv3):
    """The soft gate for this joint, filling ``d2`` with each used report's distance."""
    soft = params.soft_gate
    if estimated and gating:
        least = 1e300
        for c in range(used.shape[0]):
            if used[c]:
                d2[c] = mahalanobis2(x, pc, z_cam, r_cam, c, work3, inv3)
                least = min(least, d2[c])
        if params.relative_gate:
            soft = max(soft, least)
    return soft


@njit(cache=True)
def _inferred_fallback(x, pc, states, body_of, hard, used, keep, source, z_cam, r_cam, work3,
                       inv3):
    """Every tracked report failed: keep the inferred reports that pass the gate (a tracked
    spike must not leave the joint to a stale prediction); returns how many."""
    n_keep = 0
    for c in range(used.shape[0]):
        b = body_of[c]
        if b >= 0 and states[c, b, source[c]] == 1 and not used[c]:
            d2 = mahalanobis2(x, pc, z_cam, r_cam, c, work3, inv3)
            if d2 <= hard:
                keep[c] = True
                n_keep += 1
    return n_keep


@njit(cache=True)
def gate_reports(x, pc, estimated, reject, j, states, body_of, hard, params, any_tracked,
                 gating, used, keep, source, z_cam, r_cam, d2, work3, inv3):
    """Fill ``keep`` ``(C,)`` with the reports that count after gating (their covariances
    in ``r_cam`` inflated past the soft gate).

    ``x`` ``(6,)``, ``pc`` ``(6, 6)`` are the joint's prediction, ``estimated`` whether it
    has one, ``reject`` ``(J,)`` the person's frames of rejection per joint (updated here),
    ``states`` ``(C, B, J)`` the tick's, ``body_of`` ``(C,)`` the person's bodies, ``hard``
    the joint's hard gate; ``used``, ``source``, ``z_cam``, ``r_cam`` the reports
    (:func:`~.reports.camera_reports`). Returns ``(measure, restart, tracked_kept)``:
    whether the joint is measured this tick at all, whether it restarts from its reports,
    and whether a tracked report passed."""
    soft = _soft_gate(x, pc, estimated, params, gating, used, z_cam, r_cam, d2, work3, inv3)
    n_keep = 0
    for c in range(used.shape[0]):
        keep[c] = used[c]
        if used[c] and estimated and gating:
            if d2[c] > hard:
                keep[c] = False
            elif d2[c] > soft:
                inflate = d2[c] / soft
                for a in range(3):
                    for b in range(3):
                        r_cam[c, a, b] *= inflate
        if keep[c]:
            n_keep += 1
    restart = False
    if n_keep == 0 and any_tracked and estimated:
        n_keep = _inferred_fallback(x, pc, states, body_of, hard, used, keep, source, z_cam,
                                    r_cam, work3, inv3)
        if n_keep > 0:
            reject[j] += 1  # the tracked reports still count as rejected
            if reject[j] >= params.force_after:
                for c in range(used.shape[0]):
                    keep[c] = used[c]
                restart = True
    if n_keep == 0:
        reject[j] += 1
        if reject[j] < params.force_after:
            return False, False, False
        for c in range(used.shape[0]):
            keep[c] = used[c]
        restart = True
    tracked_kept = False
    for c in range(used.shape[0]):
        if keep[c] and used[c]:
            tracked_kept = True
    if restart or tracked_kept:
        reject[j] = 0
    return True, restart, tracked_kept
