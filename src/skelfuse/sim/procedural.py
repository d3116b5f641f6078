"""A procedural actor: someone walking on the spot while turning, built from bone lengths.

Independent of any motion capture, so camera-model tests run on a known, smooth motion.
"""

from __future__ import annotations

import numpy as np

from ..model.skeletons import SkeletonDefinition

__all__ = ["animate_skeleton"]

# Rest-pose direction of each bone (child relative to parent) in the body frame:
# x to the person's left, y up, z forward.
_REST = {
    "SpineMid": (0, 1, 0), "SpineShoulder": (0, 1, 0), "Neck": (0, 1, 0), "Head": (0, 1, 0),
    "ShoulderLeft": (1, 0, 0), "ElbowLeft": (0, -1, 0), "WristLeft": (0, -1, 0),
    "HandLeft": (0, -1, 0), "HandTipLeft": (0, -1, 0), "ThumbLeft": (0, -0.7, 0.7),
    "HipLeft": (1, -0.4, 0), "KneeLeft": (0, -1, 0), "AnkleLeft": (0, -1, 0),
    "FootLeft": (0, -0.3, 1),
}


def _rest_direction(name: str) -> np.ndarray:
    if name in _REST:
        d = np.array(_REST[name], dtype=float)
    else:  # right side mirrors the left across the body's x = 0 plane
        d = np.array(_REST[name.replace("Right", "Left")], dtype=float) * (-1, 1, 1)
    return d / np.linalg.norm(d)


def _rot_x(angle: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` rotations about the body's x axis (pitch: swings limbs forward)."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((*np.shape(angle), 3, 3))
    out[..., 0, 0] = 1
    out[..., 1, 1], out[..., 1, 2], out[..., 2, 1], out[..., 2, 2] = c, -s, s, c
    return out


def animate_skeleton(
    skeleton: SkeletonDefinition, times: np.ndarray, *, turn_rate: float = 0.3
) -> np.ndarray:
    """Positions ``(T, J, 3)`` in metres, world frame (y up), of someone walking on the spot.

    Arms and legs swing in opposite phase at 0.9 Hz; the body turns about the vertical at
    ``turn_rate`` rad/s; the pelvis is at 0.95 m. Uses the skeleton's typical bone lengths.
    """
    phase = 2 * np.pi * 0.9 * times
    # pitch of each bone relative to its parent: upper arms and thighs swing in opposite
    # phase, shanks bend as the leg swings back
    amplitude = {"Elbow": 0.45, "Knee": -0.35}
    local = {}
    for name in skeleton.joint_names:
        sign = 1.0 if name.endswith("Left") else -1.0
        angle = np.zeros_like(times)
        for part, size in amplitude.items():
            if name.startswith(part):
                angle = sign * size * np.sin(phase)
        if name.startswith("Ankle"):
            angle = 0.5 * np.clip(sign * np.sin(phase), 0.0, None)
        local[name] = _rot_x(angle)
    lengths = np.zeros(skeleton.n_joints)
    lengths[skeleton.bones[:, 1]] = skeleton.bone_lengths
    n = times.shape[0]
    positions = np.zeros((n, skeleton.n_joints, 3))
    rotation = np.zeros((n, skeleton.n_joints, 3, 3))
    yaw = turn_rate * times
    c, s = np.cos(yaw), np.sin(yaw)
    root_rotation = np.zeros((n, 3, 3))
    root_rotation[:, 0, 0], root_rotation[:, 0, 2] = c, s
    root_rotation[:, 1, 1] = 1
    root_rotation[:, 2, 0], root_rotation[:, 2, 2] = -s, c
    root = skeleton.root
    rotation[:, root] = root_rotation
    positions[:, root, 1] = 0.95 + 0.02 * np.cos(2 * phase)
    for parent, child in skeleton.bones:
        rotation[:, child] = rotation[:, parent] @ local[skeleton.joint_names[child]]
        direction = rotation[:, child] @ _rest_direction(skeleton.joint_names[child])
        positions[:, child] = positions[:, parent] + lengths[child] * direction
    return positions
