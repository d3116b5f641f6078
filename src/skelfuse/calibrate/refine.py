"""Every camera at once: a robust generalised Procrustes refinement of the rig.

Pairwise fits chained into a tree put every camera in the reference camera's frame, but each
link's error adds up along the chain and one pair's noise is never checked against the others.
The refinement instead fits each camera to the consensus of all the others, tick by tick and
joint by joint (generalised Procrustes analysis, Gower 1975, with the reference camera held
fixed), so every overlapping pair contributes and a camera that never shares a frame with the
reference calibrates through the cameras it does share frames with.

Per tick, each camera's left/right labels are taken in whichever way agrees with the cameras
already placed (the most-tracking cameras first). Points far from the consensus lose weight
(Tukey's biweight on the residual), so glitches and wrong joints do not drag the fit.

A skeleton tracker places each joint a little off in its own way (a knee a centimetre to the
left, the head high), steadily, in the camera's frame. Such a per-joint offset tilts a
rigid fit: the head is always above the feet, so an offset of the head against the feet
reads as a rotation. The refinement therefore learns each camera's per-joint offsets from
the others' consensus (a mean over ticks, shrunk towards zero by :data:`OFFSET_PRIOR`
frames' worth of evidence, and with no common part: that is the pose's) and fits the pose
to the points less those offsets. The reported points and residuals are the poses' alone.

"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import apply, invert
from .pairs import batched_kabsch, row_median

__all__ = ["Refined", "refine_rig"]

#: Tukey's biweight cut-off, in robust standard deviations of the residuals.
TUKEY = 4.685
#: Per-joint offsets are shrunk towards zero as if this many frames (summed weights) had
#: seen none: a 40 s walk keeps about a third of each. Larger shares made the two real Azure
#: sets' calibrations agree less (0.42° at 1000 frames, 0.36° at 3000 and without offsets),
#: the simulated rigs' rotation errors fall either way (0.34° -> 0.28° on the worst).
OFFSET_PRIOR = 3000.0
#: Offsets are learned from this iteration on (the first fits settle the labels and weights).
OFFSET_START = 2


@dataclass
class Refined:
    """The refined rig.

    Attributes
    ----------
    poses:
        ``(C, 4, 4)`` reference-camera frame from each camera's frame.
    world:
        ``(C, K, J, 3)`` each camera's labelled points in the reference frame (NaN where
        absent).
    crossed:
        ``(C, K)`` bool: the camera's labels were swapped at that tick to agree.
    weights:
        ``(C, K, J)`` the final robust weight of each point (0 for absent or rejected).
    spread:
        Median distance (m) of the points from the other cameras' consensus.
    offsets:
        ``(C, J, 3)`` each camera's learned per-joint offsets, metres, camera frame (a later
        refinement of the same rig starts from them).
    """

    poses: np.ndarray
    world: np.ndarray
    crossed: np.ndarray
    weights: np.ndarray
    spread: float = float("nan")
    offsets: np.ndarray | None = None

    def consensus(self, leave_out: int | None = None) -> np.ndarray:
        """``(K, J, 3)`` weighted mean of the cameras' points (NaN where none), optionally
        without camera ``leave_out``."""
        w = self.weights.copy()
        if leave_out is not None:
            w[leave_out] = 0.0
        return _weighted_mean(self.world, w)


def _weighted_mean(points: np.ndarray, weights: np.ndarray) -> np.ndarray:
    total = weights.sum(axis=0)
    summed = np.einsum("ckj,ckjx->kjx", weights, np.nan_to_num(points))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total[..., None] > 0, summed / total[..., None], np.nan)


def _label(points: np.ndarray, crossed: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    return np.where(crossed[:, None, None], points[:, mirror], points)


def _leave_one_out(filled: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``(C, K, J, 3)``: for each camera, the weighted mean of the *other* cameras' points
    (NaN where they have none); ``filled`` has 0 where a point is absent."""
    total = weights.sum(axis=0)
    summed = np.einsum("ckj,ckjx->kjx", weights, filled)
    own = weights[..., None] * filled
    rest = total[None] - weights
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(rest[..., None] > 1e-12, (summed[None] - own) / rest[..., None], np.nan)


def refine_rig(
    positions: np.ndarray,
    poses: np.ndarray,
    mirror: np.ndarray,
    reference: int,
    *,
    iterations: int = 12,
    offsets: np.ndarray | None = None,
) -> Refined:
    """Refine ``(C, 4, 4)`` initial ``poses`` from ``(C, K, J, 3)`` camera-frame points.

    ``positions`` holds every camera's tracked joints at the same ``K`` world times (NaN where
    absent); ``mirror`` ``(J,)`` maps each joint to its left/right counterpart; ``offsets``
    (``(C, J, 3)``, from an earlier refinement) are the per-joint offsets to start from.
    """
    cams = positions.shape[0]
    poses = poses.copy()
    present = np.isfinite(positions[..., 0])
    order = np.argsort(-present.sum(axis=(1, 2)), kind="stable")
    weights = present.astype(float)
    spread = float("nan")
    crossed = np.zeros(positions.shape[:2], bool)
    world = np.full_like(positions, np.nan)
    # camera frame, per joint
    offsets = np.zeros((cams, positions.shape[2], 3)) if offsets is None else offsets.copy()
    for iteration in range(iterations):
        # each camera's points less its offsets, in the reference frame (offsets belong to
        # the joint as labelled, so they are taken off after the labels are chosen)
        raw_world = np.stack([apply(poses[c], positions[c]) for c in range(cams)])
        shift = np.einsum("cab,cjb->cja", poses[:, :3, :3], offsets)
        # labels: each camera, most-tracking first, agrees with those already placed
        total = np.zeros(positions.shape[1:3])
        summed = np.zeros(positions.shape[1:])
        for c in order:
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.where(total[..., None] > 0, summed / total[..., None], np.nan)
            straight = row_median(np.linalg.norm(raw_world[c] - shift[c] - mean, axis=-1))
            swapped = row_median(np.linalg.norm(raw_world[c][:, mirror] - shift[c] - mean,
                                                axis=-1))
            crossed[c] = np.nan_to_num(swapped, nan=np.inf) < np.nan_to_num(straight, nan=np.inf)
            world[c] = _label(raw_world[c], crossed[c], mirror) - shift[c]
            w = np.isfinite(world[c][..., 0])
            total += w
            summed += np.where(w[..., None], world[c], 0.0)
        presence = np.isfinite(world[..., 0])
        filled = np.where(presence[..., None], world, 0.0)
        # robust weights from each point's distance to the consensus of the other cameras
        residual = np.linalg.norm(world - _leave_one_out(filled, presence.astype(float)),
                                  axis=-1)
        finite = np.isfinite(residual)
        if not finite.any():
            break
        spread = float(np.median(residual[finite]))
        u = np.where(finite, residual / (TUKEY * (1.4826 * spread + 1e-4)), np.inf)
        weights = np.where(u < 1, (1 - u**2) ** 2, 0.0)
        # each camera onto the others' consensus
        others = _leave_one_out(filled, weights)
        changed = 0.0
        for c in range(cams):
            source = _label(positions[c], crossed[c], mirror)
            w = weights[c] * np.isfinite(others[c][..., 0])
            if w.sum() < 10:
                continue
            if c != reference:
                fit = batched_kabsch((source - offsets[c]).reshape(1, -1, 3),
                                     others[c].reshape(1, -1, 3), w.reshape(1, -1))[0]
                changed = max(changed, float(np.abs(fit - poses[c]).max()))
                poses[c] = fit
            if iteration >= OFFSET_START:
                learned = _joint_offsets(source, apply(invert(poses[c]), others[c]), w)
                changed = max(changed, float(np.abs(learned - offsets[c]).max()))
                offsets[c] = learned
        # settled: no pose entry or offset moved by 0.1 mm (or 0.006°) this pass
        if changed < 1e-4 and iteration > OFFSET_START:
            break
    # what is reported (residuals, the consensus the floor stands on) is the poses' alone
    for c in range(cams):
        world[c] = _label(apply(poses[c], positions[c]), crossed[c], mirror)
    return Refined(poses, world, crossed, weights, spread, offsets)


def _joint_offsets(source: np.ndarray, target: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``(J, 3)`` per-joint mean of ``source - target`` (``(K, J, 3)``, camera frame) with
    ``(K, J)`` weights, shrunk by :data:`OFFSET_PRIOR`, less its weighted mean over joints."""
    residual = np.where(weights[..., None] > 0, source - target, 0.0)
    support = weights.sum(axis=0)
    offsets = np.einsum("kj,kjx->jx", weights, residual) / (support[:, None] + OFFSET_PRIOR)
    share = support / max(float(support.sum()), 1e-12)
    return offsets - share @ offsets
