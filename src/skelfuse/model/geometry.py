"""Rigid transforms: build, apply, invert, and estimate them from corresponding points.

Transforms are ``(4, 4)`` float64 homogeneous matrices named ``a_from_b`` (they map points in
frame b to frame a). Point sets are ``(..., N, 3)`` metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "RigidFit",
    "apply",
    "compose",
    "invert",
    "kabsch",
    "robust_rigid_fit",
    "rotation_about",
    "rotation_angle_deg",
    "transform",
]


def transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """``(4, 4)`` matrix from a ``(3, 3)`` rotation and a ``(3,)`` translation."""
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


def apply(a_from_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Map ``(..., 3)`` points from frame b to frame a (NaN stays NaN)."""
    return points_b @ a_from_b[:3, :3].T + a_from_b[:3, 3]


def invert(a_from_b: np.ndarray) -> np.ndarray:
    """``b_from_a`` of a rigid ``a_from_b``."""
    rotation = a_from_b[:3, :3].T
    return transform(rotation, -rotation @ a_from_b[:3, 3])


def compose(*transforms: np.ndarray) -> np.ndarray:
    """``compose(a_from_b, b_from_c) == a_from_c``."""
    out = np.eye(4)
    for t in transforms:
        out = out @ t
    return out


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` radians about ``axis`` (right-hand rule)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    x, y, z = axis
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """Angle in degrees of a ``(3, 3)`` rotation (0 for the identity)."""
    cosine = (np.trace(rotation) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def kabsch(
    source: np.ndarray, target: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Least-squares rigid ``target_from_source`` (no scale) for ``(N, 3)`` point pairs.

    Minimises ``sum_i w_i |R s_i + t - d_i|²`` by the SVD of the weighted cross-covariance
    (Kabsch 1976; Umeyama 1991 without scale). Needs three non-collinear points.
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    w = np.ones(len(source)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    source_mean = w @ source
    target_mean = w @ target
    covariance = (target - target_mean).T @ ((source - source_mean) * w[:, None])
    u, _, vt = np.linalg.svd(covariance)
    sign = np.sign(np.linalg.det(u @ vt)) or 1.0
    rotation = u @ np.diag([1.0, 1.0, sign]) @ vt
    return transform(rotation, target_mean - rotation @ source_mean)


@dataclass(frozen=True)
class RigidFit:
    """A robust rigid fit and how well it explains the points.

    Attributes
    ----------
    target_from_source:
        ``(4, 4)`` rigid transform.
    residuals:
        ``(N,)`` metres, distance of each mapped source point from its target.
    inliers:
        ``(N,)`` bool, points the final fit kept.
    """

    target_from_source: np.ndarray
    residuals: np.ndarray
    inliers: np.ndarray

    @property
    def median_residual(self) -> float:
        return float(np.median(self.residuals))


def robust_rigid_fit(
    source: np.ndarray,
    target: np.ndarray,
    *,
    iterations: int = 20,
    scale: float | None = None,
) -> RigidFit:
    """Rigid ``target_from_source`` that outliers do not drag: iteratively reweighted Kabsch.

    Each round weights points with Tukey's biweight of their residual; the cut-off is 4.685
    times a robust scale (1.4826 × the median absolute residual, or ``scale`` in metres when
    given), so mislabelled or wildly wrong joints fall out of the fit. Points: ``(N, 3)``.
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    fit = kabsch(source, target)
    weights = np.ones(len(source))
    for _ in range(iterations):
        residuals = np.linalg.norm(apply(fit, source) - target, axis=-1)
        sigma = scale if scale is not None else 1.4826 * np.median(residuals) + 1e-6
        u = residuals / (4.685 * sigma)
        new_weights = np.where(u < 1, (1 - u**2) ** 2, 0.0)
        if new_weights.sum() < 3:
            break
        if np.allclose(new_weights, weights, atol=1e-4):
            break
        weights = new_weights
        fit = kabsch(source, target, weights)
    residuals = np.linalg.norm(apply(fit, source) - target, axis=-1)
    return RigidFit(fit, residuals, weights > 0)
