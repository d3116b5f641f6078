"""The rest skeleton a person's rotations are taken against: each bone's rest direction and
length.

:func:`typical_rest` is the rig's own rest pose with an adult's typical bone lengths;
:func:`learn_rest` takes a person's bone lengths (the median over their frames) and the
neutral directions of the bones with no T-pose direction (the hips, clavicles, feet,
thumbs, face: the median of where they point in their parent's frame), so that the exported
rest pose is this person standing relaxed in a T-pose, and their own offsets are the file's.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .rig import Rig
from .rotations import solve

__all__ = ["RestPose", "learn_rest", "typical_rest"]

#: Passes of the neutral-direction estimate: a neutral bone hanging from another (the Azure
#: Kinect's chest side, then its clavicle) needs its parent's settled first.
_PASSES = 3


class RestPose(NamedTuple):
    """A rest skeleton.

    Attributes
    ----------
    directions:
        ``(B, 3)`` unit rest direction of each bone (rest-pose axes: x right, y up, z back).
    lengths:
        ``(B,)`` metres.
    """

    directions: np.ndarray
    lengths: np.ndarray

    def offsets(self) -> np.ndarray:
        """``(B, 3)`` metres: each bone's rest vector, head to tail."""
        return self.directions * self.lengths[:, None]


def typical_rest(rig: Rig) -> RestPose:
    """The rig's rest directions with the skeleton's typical adult bone lengths."""
    # the rig's bones follow the skeleton's topological order, as its bone list does
    return RestPose(rig.rest.copy(), rig.skeleton.bone_lengths.copy())


def learn_rest(positions: np.ndarray, rig: Rig) -> RestPose:
    """The rest skeleton of one person from their joints ``(T, J, 3)`` (metres, world
    frame, NaN where missing): median bone lengths and neutral directions over the frames
    where the bone is seen; typical values for a bone never seen."""
    positions = np.asarray(positions, dtype=np.float64)
    typical = typical_rest(rig)
    vectors = positions[:, rig.tails] - positions[:, rig.heads]
    lengths = np.linalg.norm(vectors, axis=-1)
    seen = np.isfinite(lengths).any(axis=0)
    with np.errstate(all="ignore"):
        median = np.nanmedian(np.where(seen, lengths, 0.0), axis=0)
    lengths = np.where(seen, median, typical.lengths)
    neutral = [b for b, spec in enumerate(rig.specs) if spec.rest is None]
    directions = typical.directions.copy()
    for _ in range(_PASSES):
        pose = solve(positions, rig, directions)
        for b in neutral:
            parent = pose.root if rig.parents[b] < 0 else pose.bones[:, rig.parents[b]]
            local = np.einsum("tji,tj->ti", parent, vectors[:, b])  # parentᵀ · vector
            local = local[np.isfinite(local).all(axis=1)]
            if len(local):
                middle = np.median(local / np.linalg.norm(local, axis=1, keepdims=True), 0)
                if np.linalg.norm(middle) > 1e-6:
                    directions[b] = middle / np.linalg.norm(middle)
    return RestPose(directions, lengths)
