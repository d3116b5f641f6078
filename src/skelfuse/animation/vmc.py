"""VMC frames: a person's fused joints as the OSC messages Unity, Unreal, VSeeFace and
VirtualMotionCapture read (the Virtual Motion Capture protocol, "VMC").

One frame is, in order:

- ``/VMC/Ext/Root/Pos "root" 0 0 0 0 0 0 1``: the avatar's root stays at the world origin;
- ``/VMC/Ext/Bone/Pos NAME px py pz qx qy qz qw`` for each Unity HumanBodyBones bone the
  skeleton drives, ``Hips`` first: the hips carry the person's position and heading in the
  world, every other bone its local pose (the position of its start in its parent's frame,
  the rotation relative to its parent, the identity at the T-pose);
- ``/VMC/Ext/OK 1`` (an avatar is loaded) and ``/VMC/Ext/T TIME`` (the frame's time, s).

Unity is left-handed, y up, metres, quaternions ``x y z w``: skelfuse's world (right-handed,
y up) maps to it by flipping z, a position ``(x, y, -z)`` and a rotation ``(-x, -y, z, w)``,
and the person's forward in the rest pose, skelfuse's -z, is Unity's forward, +z.

A frame of a Kinect v2 skeleton is about 1.6 KB, more than one datagram should carry, so it
goes as two OSC bundles of at most :data:`~skelfuse.animation.osc.BUNDLE_LIMIT` bytes.
"""

from __future__ import annotations

import struct

import numpy as np

from .osc import bundles, message, padded
from .rig import Rig

__all__ = ["VmcEncoder", "continue_pose"]

_IDENTITY = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


class VmcEncoder:
    """One skeleton's VMC frames.

    Attributes
    ----------
    rig:
        The rig of the skeleton.
    names:
        ``(U,)`` the Unity bones sent, ``Hips`` first, parents before children.
    """

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        unity = rig.unity
        self.names = tuple(name for name, _, _ in unity)
        self._bone = np.array([b for _, b, _ in unity], np.intp)
        self._parent = np.array([p for _, _, p in unity], np.intp)
        self._head = np.array(rig.unity_heads, np.intp)
        heads = dict(zip(self.names, rig.unity_heads, strict=True))
        # where each bone's parent starts: its local position is measured from there
        self._start = np.array([rig.skeleton.root if name == "Hips" else
                                heads[rig.unity_parents[name]] for name in self.names], np.intp)
        bone = padded("/VMC/Ext/Bone/Pos") + padded(",sfffffff")
        self._prefixes = [bone + padded(name) for name in self.names]
        self._root = message("/VMC/Ext/Root/Pos", "root", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
        self._ok = message("/VMC/Ext/OK", 1)
        self._time = padded("/VMC/Ext/T") + padded(",f")

    def poses(self, positions: np.ndarray) -> np.ndarray:
        """``(..., U, 7)`` each Unity bone's local pose in Unity's frame (position x y z in
        metres, rotation x y z w) from ``(..., J, 3)`` joint positions, metres, world frame;
        NaN where a bone cannot be solved (missing joints)."""
        from .kernel import unity_frames
        from .rotations import solve

        positions = np.asarray(positions, np.float64)
        lead = positions.shape[:-2]
        flat = np.ascontiguousarray(positions.reshape((-1,) + positions.shape[-2:]))
        pose = solve(flat, self.rig)
        out = unity_frames(flat, pose.root, pose.bones, self._bone, self._parent, self._head,
                           self._start)
        return out.reshape(lead + out.shape[-2:])

    def encode(self, pose: np.ndarray, time: float) -> list[bytes]:
        """The bundles of one frame: ``pose`` ``(U, 7)`` finite (see :func:`continue_pose`),
        ``time`` seconds."""
        pack = struct.Struct(">7f").pack
        messages = [self._root]
        messages += [prefix + pack(*row) for prefix, row in zip(self._prefixes, pose.tolist(),
                                                                 strict=True)]
        messages.append(self._ok)
        messages.append(self._time + struct.pack(">f", time))
        return bundles(messages)


def continue_pose(pose: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """``pose`` ``(U, 7)`` made fit to send after ``previous`` (the last one sent, or None):
    a bone that could not be solved keeps its previous pose (the identity at the origin
    before it has one), and each quaternion takes the sign nearer its previous one, so a
    receiver that blends from frame to frame never turns the long way round."""
    pose = pose.copy()
    missing = ~np.isfinite(pose).all(axis=1)
    if previous is None:
        pose[missing] = _IDENTITY
        return pose
    pose[missing] = previous[missing]
    flip = np.sum(pose[:, 3:] * previous[:, 3:], axis=1) < 0.0
    pose[flip, 3:] *= -1.0
    return pose
