"""The floor, and the world frame it defines.

The feet rest on the floor while they stand: the foot joints of the consensus skeleton, at
ticks where they are nearly still, lie on planes parallel to it, one per joint (an ankle
stands higher than a toe). One normal for those planes is fitted robustly (RANSAC over
triples of one joint, then iteratively reweighted least squares with Tukey's biweight on the
points less their joint's centre).
When the feet are too few, or stood in too small an area to orient a plane, the body's own
vertical (pelvis to head, averaged) stands in for the floor normal.

The world frame (INTERFACES.md): y up along the floor normal with the floor (the standing foot
joints) at y = 0; origin on the floor under the centre of the walked area; z along the
reference camera's viewing direction levelled onto the floor, x = y × z (right-handed, as the
Kinect camera frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.skeletons import SkeletonDefinition

__all__ = ["Floor", "fit_floor", "world_frame"]

#: Foot joints slower than this (m/s) are standing.
STANCE_SPEED = 0.25
#: ... measured over this many frames either side.
SPEED_SPAN = 3
#: RANSAC's plane inlier distance, metres.
PLANE_TOLERANCE = 0.025
#: The standing feet must spread at least this far (m, second principal axis) to give a plane.
MIN_SPREAD = 0.15


@dataclass
class Floor:
    """A floor estimate in the reference camera's frame.

    ``normal`` (unit, pointing up) and ``point`` (on the plane), ``method`` ``"feet"`` or
    ``"body"``, ``points`` standing-foot samples used, ``rms_mm`` their distance from the plane.
    """

    normal: np.ndarray
    point: np.ndarray
    method: str
    points: int
    rms_mm: float


def fit_floor(consensus: np.ndarray, times: np.ndarray, skeleton: SkeletonDefinition,
              rng: np.random.Generator) -> Floor:
    """Floor from ``(K, J, 3)`` consensus joints (reference frame, metres) at ``(K,)`` s."""
    groups = np.array(skeleton.groups)
    # the joints that stand: feet, and ankles (a leg joint in some skeletons)
    feet = np.array([j for j, name in enumerate(skeleton.joint_names)
                     if groups[j] == "foot" or name.startswith("Ankle")], np.int64)
    head = np.flatnonzero(groups == "head")
    root = skeleton.root
    up_body = np.array([0.0, 1.0, 0.0])
    if head.size:
        rise = consensus[:, head].mean(axis=1) - consensus[:, root]
        rise = rise[np.isfinite(rise).all(axis=1)]
        if len(rise):
            up_body = np.median(rise, axis=0)
    if not np.isfinite(up_body).all() or np.linalg.norm(up_body) < 1e-6:
        up_body = np.array([0.0, 1.0, 0.0])
    up_body = up_body / np.linalg.norm(up_body)
    points = np.zeros((0, 3))
    layer = np.zeros(0, np.int64)
    if feet.size and len(times) > 2:
        # speed over a few frames either side: frame-to-frame noise must not hide a stance
        reach = max(1, min(SPEED_SPAN, (len(times) - 1) // 2))
        span = (times[2 * reach:] - times[:-2 * reach])[:, None]
        speed = np.linalg.norm(consensus[2 * reach:, feet] - consensus[:-2 * reach, feet],
                               axis=-1) / span
        still = np.zeros((len(times), feet.size), bool)
        still[reach:-reach] = speed < STANCE_SPEED
        points = consensus[:, feet][still]
        layer = np.broadcast_to(np.arange(feet.size), still.shape)[still]
        finite = np.isfinite(points).all(axis=1)
        points, layer = points[finite], layer[finite]
    if len(points) >= 30:
        fitted = _layered_plane(points, layer, feet.size, rng)
        if fitted is not None:
            normal, centres, weights, values = fitted
            kept = weights > 0
            if kept.sum() >= 30:
                spread = np.sqrt(np.maximum(values[::-1], 0.0))
                if spread[1] >= MIN_SPREAD and abs(normal @ up_body) > 0.8:
                    if normal @ up_body < 0:
                        normal = -normal
                    distance = (points - centres[layer]) @ normal
                    rms = float(np.sqrt(np.mean(distance[kept] ** 2)))
                    # the floor through the lowest layer (the foot joints proper)
                    used = np.bincount(layer[kept], minlength=feet.size) > 0
                    heights = np.where(used, centres @ normal, np.inf)
                    return Floor(normal, centres[int(np.argmin(heights))], "feet",
                                 int(kept.sum()), 1000 * rms)
    # the body's vertical; the floor through the lowest feet
    heights = consensus[:, feet].reshape(-1, 3) @ up_body if feet.size else np.zeros(1)
    heights = heights[np.isfinite(heights)]
    low = float(np.percentile(heights, 5)) if heights.size else 0.0
    return Floor(up_body, up_body * low, "body", len(points), float("nan"))


def _layered_plane(points: np.ndarray, layer: np.ndarray, layers: int,
                   rng: np.random.Generator):
    """One normal for parallel planes, one per foot joint (an ankle stands higher than a
    toe, and where each stands more often must not tilt the floor): RANSAC over triples of
    one joint, then iteratively reweighted least squares (Tukey's biweight) on the points
    less their own joint's centre. Returns ``(normal, (layers, 3) centres, weights,
    eigenvalues)`` or None."""
    members = [np.flatnonzero(layer == i) for i in range(layers)]
    choices = [m for m in members if len(m) >= 3]
    if not choices:
        return None
    best, best_count = None, -1
    for _ in range(500):
        group = choices[int(rng.integers(len(choices)))]
        triple = points[group[rng.integers(0, len(group), size=3)]]
        normal = np.cross(triple[1] - triple[0], triple[2] - triple[0])
        length = np.linalg.norm(normal)
        if length < 1e-9:
            continue
        normal /= length
        height = points @ normal
        offsets = np.array([np.median(height[m]) if len(m) else 0.0 for m in members])
        count = int((np.abs(height - offsets[layer]) < PLANE_TOLERANCE).sum())
        if count > best_count:
            best, best_count = normal, count
    if best is None:
        return None
    normal = best
    height = points @ normal
    offsets = np.array([np.median(height[m]) if len(m) else 0.0 for m in members])
    distance = np.abs(height - offsets[layer])
    centres = np.zeros((layers, 3))
    weights = np.ones(len(points))
    values = np.zeros(3)
    for _ in range(10):
        scale = max(1.4826 * float(np.median(distance)), 0.005)
        u = distance / (4.685 * scale)
        weights = np.where(u < 1, (1 - u**2) ** 2, 0.0)
        if weights.sum() < 10:
            break
        total = np.bincount(layer, weights, minlength=layers)
        for axis in range(3):
            centres[:, axis] = np.bincount(layer, weights * points[:, axis], minlength=layers)
        centres /= np.maximum(total, 1e-12)[:, None]
        centred = points - centres[layer]
        spread_matrix = (centred * weights[:, None]).T @ centred
        values, vectors = np.linalg.eigh(spread_matrix / weights.sum())
        normal = vectors[:, 0]
        distance = np.abs(centred @ normal)
    return normal, centres, weights, values


def world_frame(floor: Floor, consensus: np.ndarray, root: int) -> np.ndarray:
    """``(4, 4)`` world_from_reference: y up from the floor, origin on the floor under the
    centre of the walked area, z the reference camera's heading levelled."""
    y = floor.normal / np.linalg.norm(floor.normal)
    forward = np.array([0.0, 0.0, 1.0])  # the reference camera's viewing direction
    z = forward - (forward @ y) * y
    if np.linalg.norm(z) < 0.1:  # looking straight down: take its up axis instead
        z = np.array([0.0, 1.0, 0.0]) - y[1] * y
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    rotation = np.vstack([x, y, z])  # rows: world axes in the reference frame
    path = consensus[:, root]
    path = path[np.isfinite(path).all(axis=1)]
    if len(path):
        local = (path - floor.point) @ rotation.T
        low, high = np.percentile(local, 5, axis=0), np.percentile(local, 95, axis=0)
        centre_local = (low + high) / 2
        centre_local[1] = 0.0
        origin = floor.point + centre_local @ rotation
    else:
        origin = floor.point
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = -rotation @ origin
    return out
