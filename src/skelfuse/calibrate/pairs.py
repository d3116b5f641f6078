"""One camera pair's relative pose from the skeletons both see: RANSAC over frames.

A camera that sees the user's back reports the skeleton mirrored (it takes everyone to face
it), and in a recording where the user walks around, each camera sees the front at some times
and the back at others. So the correspondence between two cameras' joints is decided frame by
frame: joint by joint with the same names ("straight") or with left and right swapped
("crossed"), whichever the pose explains better.

RANSAC (Fischler and Bolles 1981) over frames: a hypothesis is the rigid fit (Kabsch, no
scale) of one frame's joints under one labelling; it scores the frames whose median joint
residual under their better labelling is within 15 cm. The winner is refined with
iteratively reweighted Kabsch (:func:`skelfuse.model.geometry.robust_rigid_fit`) on every frame it
explains (within three times the typical frame residual, so the cut adapts to the tracker's
noise), each frame's labelling re-chosen after every refit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import robust_rigid_fit

__all__ = ["PairFit", "batched_kabsch", "fit_pair", "frame_residuals", "pair_residual",
           "row_median"]

#: A frame needs this many joints tracked by both cameras to count.
MIN_JOINTS = 8
#: A frame whose median joint residual is within this (metres) supports a hypothesis.
FRAME_THRESHOLD = 0.15
#: The refinement keeps frames within this many times the inliers' median frame residual,
#: within these bounds (metres): tight for steady trackers, looser for noisy ones.
REFINE_FACTOR, REFINE_BOUNDS = 3.0, (0.05, FRAME_THRESHOLD)
#: Hypotheses tried (frames drawn, each under both labellings) and frames each is scored on.
HYPOTHESES = 60
SCORED_FRAMES = 300


@dataclass
class PairFit:
    """The pose of camera b in camera a's frame, and the evidence for it.

    Attributes
    ----------
    a_from_b:
        ``(4, 4)`` rigid transform, b's frame -> a's frame (metres).
    crossed:
        ``(F,)`` bool: in that frame b's left/right labels are swapped relative to a's.
    frames:
        ``(F,)`` bool: frames the fit explains (its inliers).
    residuals:
        ``(N,)`` metres: joint residuals over the inlier frames.
    """

    a_from_b: np.ndarray
    crossed: np.ndarray
    frames: np.ndarray
    residuals: np.ndarray

    @property
    def median_mm(self) -> float:
        return float(1000 * np.median(self.residuals)) if self.residuals.size else np.nan

    @property
    def n_frames(self) -> int:
        return int(self.frames.sum())


def batched_kabsch(source: np.ndarray, target: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``(H, 4, 4)`` least-squares rigid fits of ``(H, N, 3)`` point sets, ``(H, N)`` weights
    (0 leaves a point out; NaN points must carry weight 0)."""
    w = weights / np.maximum(weights.sum(axis=1, keepdims=True), 1e-12)
    s = np.nan_to_num(source)
    d = np.nan_to_num(target)
    s_mean = np.einsum("hn,hnk->hk", w, s)
    d_mean = np.einsum("hn,hnk->hk", w, d)
    covariance = np.einsum("hn,hni,hnj->hij", w, d - d_mean[:, None], s - s_mean[:, None])
    u, _, vt = np.linalg.svd(covariance)
    sign = np.sign(np.linalg.det(u @ vt))
    sign[sign == 0] = 1.0
    fix = np.ones((len(sign), 3))
    fix[:, 2] = sign
    rotation = u @ (fix[:, :, None] * vt)
    out = np.zeros((len(sign), 4, 4))
    out[:, :3, :3] = rotation
    out[:, :3, 3] = d_mean - np.einsum("hij,hj->hi", rotation, s_mean)
    out[:, 3, 3] = 1.0
    return out


def frame_residuals(a_from_b: np.ndarray, a: np.ndarray, b: np.ndarray, mirror: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame median joint residual (m) of ``(F, J, 3)`` points under both labellings.

    Returns ``(straight, crossed)``, each ``(..., F)``; ``a_from_b`` may be ``(H, 4, 4)`` for
    ``H`` hypotheses at once. Frames with fewer than :data:`MIN_JOINTS` shared joints get inf.
    """
    rotation = np.swapaxes(a_from_b[..., :3, :3], -1, -2)[..., None, :, :]  # (..., 1, 3, 3)
    mapped = b @ rotation + a_from_b[..., None, None, :3, 3]
    # crossed, b's joint mirror[j] pairs with a's joint j; the median over the joints does
    # not depend on their order, so a's joints are reordered instead (mapped is the large
    # array, one copy per hypothesis), by mirror itself: left and right trade places, so
    # it is its own inverse
    out = []
    for other in (a, a[:, mirror]):
        difference = mapped - other
        squared = np.einsum("...k,...k->...", difference, difference)  # (..., F, J)
        ok = np.isfinite(squared)
        # the median of the distances, from their squares: sorting needs no square roots
        med = row_median(squared, root=True)
        med = np.where(ok.sum(axis=-1) >= MIN_JOINTS, med, np.inf)
        out.append(med)
    return out[0], out[1]


def row_median(values: np.ndarray, root: bool = False) -> np.ndarray:
    """Median over the last axis of the finite values (NaN where a row has none); with
    ``root``, the median of their square roots (values are squared distances).

    Rows are short (a skeleton's joints), so sorting beats ``np.nanmedian`` many times over.
    """
    ordered = np.sort(np.where(np.isfinite(values), values, np.inf), axis=-1)
    count = np.isfinite(values).sum(axis=-1)
    low = np.take_along_axis(ordered, np.maximum((count - 1) // 2, 0)[..., None], -1)[..., 0]
    high = np.take_along_axis(ordered, np.maximum(count // 2, 0)[..., None], -1)[..., 0]
    if root:
        low, high = np.sqrt(low), np.sqrt(high)
    with np.errstate(invalid="ignore"):
        return np.where(count > 0, (low + high) / 2, np.nan)


def _labelled(b: np.ndarray, crossed: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    return np.where(crossed[:, None, None], b[:, mirror], b)


def fit_pair(a: np.ndarray, b: np.ndarray, mirror: np.ndarray, rng: np.random.Generator,
             min_frames: int = 10, *, hypotheses: int = HYPOTHESES,
             scored: int = SCORED_FRAMES, refinements: int = 4) -> PairFit | None:
    """Pose of camera b in camera a's frame from ``(F, J, 3)`` joints both saw at the same
    times (NaN where a camera did not track a joint); ``mirror`` ``(J,)`` maps each joint to
    its left/right counterpart. None when fewer than ``min_frames`` frames support a pose.
    ``hypotheses`` frames are tried, each scored on ``scored`` frames; the winner is refined
    at most ``refinements`` times.
    """
    shared = (np.isfinite(a[..., 0]) & np.isfinite(b[..., 0])).sum(axis=1)
    usable = np.flatnonzero(shared >= MIN_JOINTS)
    if usable.size < min_frames:
        return None
    drawn = rng.choice(usable, size=min(hypotheses, usable.size), replace=False)
    scored = usable if usable.size <= scored else np.sort(
        rng.choice(usable, size=scored, replace=False))
    sources, targets, weights = [], [], []
    for f in drawn:
        for order in (slice(None), mirror):
            source, target = b[f][order], a[f]
            ok = np.isfinite(source[:, 0]) & np.isfinite(target[:, 0])
            sources.append(source)
            targets.append(target)
            weights.append(ok.astype(float))
    hypotheses = batched_kabsch(np.array(sources), np.array(targets), np.array(weights))
    straight, crossed = frame_residuals(hypotheses, a[scored], b[scored], mirror)
    best = np.minimum(straight, crossed)  # (H, S)
    support = (best < FRAME_THRESHOLD).sum(axis=1) - np.where(
        best < FRAME_THRESHOLD, best / FRAME_THRESHOLD, 0).sum(axis=1) / (best.shape[1] + 1)
    pose = hypotheses[int(np.argmax(support))]
    # refine on every usable frame, re-choosing each frame's labelling after each fit
    frames = np.zeros(len(a), bool)
    is_crossed = np.zeros(len(a), bool)
    fit = None
    for _ in range(refinements):
        straight, crossed = frame_residuals(pose, a[usable], b[usable], mirror)
        residual = np.minimum(straight, crossed)
        is_crossed[usable] = crossed < straight
        inside = residual[residual < FRAME_THRESHOLD]
        if inside.size < min_frames:
            return None
        threshold = np.clip(REFINE_FACTOR * np.median(inside), *REFINE_BOUNDS)
        frames[:] = False
        frames[usable] = residual < threshold
        if frames.sum() < min_frames:
            return None
        labelled = _labelled(b[frames], is_crossed[frames], mirror)
        ok = np.isfinite(labelled[..., 0]) & np.isfinite(a[frames][..., 0])
        fit = robust_rigid_fit(labelled[ok], a[frames][ok])
        if np.allclose(fit.target_from_source, pose, atol=1e-6):
            break
        pose = fit.target_from_source
    assert fit is not None
    return PairFit(fit.target_from_source, is_crossed, frames, fit.residuals)


def pair_residual(a_from_b: np.ndarray, a: np.ndarray, b: np.ndarray, mirror: np.ndarray,
                  frames: np.ndarray | None = None) -> float:
    """Median joint residual (m) of the frames a pose explains, each under its better
    labelling; inf when no frame is usable (to compare clock offsets)."""
    straight, crossed = frame_residuals(a_from_b, a, b, mirror)
    best = np.minimum(straight, crossed)
    keep = np.isfinite(best) & (best < FRAME_THRESHOLD)
    if frames is not None:
        keep &= frames
    if keep.sum() < 10:
        return np.inf
    return float(np.median(best[keep]))
