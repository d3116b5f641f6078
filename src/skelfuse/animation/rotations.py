"""Bone rotations from joint positions, and joint positions from bone rotations.

All functions broadcast over leading axes (frames, people). Rotations are ``(..., 3, 3)``
matrices acting on column vectors; a bone's *world* rotation takes its rest direction
(:attr:`~skelfuse.animation.rig.Rig.rest`, rest-pose axes) to its direction in the world
frame, and its *local* rotation is its parent's world rotation undone:
``local = parent_world⁻¹ · world``. Every rotation is the identity in the rest pose.

**The solve** (:func:`solve`), bone by bone from the pelvis out. In the parent's frame a
bone's direction ``d`` is reached from its rest direction ``r`` by the *swing*, the least
rotation taking ``r`` to ``d``; a *twist* about ``d`` follows, the angle that brings each
twist source's rest reference onto where the source points now (both at right angles to
``d``). Sources are weighed by how well defined they are (``sin`` of their angle to the
bone, :data:`~skelfuse.animation.rig.TWIST_SINE_UNSURE` to ``TWIST_SINE_SURE``) and by
trust, first source first; what weight is left keeps the swing alone, the bone's least turn
from its parent. Averaging the angles as unit complex numbers keeps them from wrapping, so a
straightening arm eases into the swing and never flips. A swing is undefined only when the
bone points exactly against its rest direction (an arm across the body's far side, a thigh
straight up), where any half turn serves.

Positions come back by forward kinematics (:func:`forward_kinematics`): each tail is its
head plus the bone's rest vector (length × rest direction) turned by its world rotation.
Since a world rotation takes the rest direction onto the bone's direction exactly, a round
trip returns every joint but for the difference between its bone's length and the rest
length.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .rig import TWIST_SINE_SURE, TWIST_SINE_UNSURE, Rig

__all__ = [
    "Pose",
    "compile_kernels",
    "forward_kinematics",
    "held",
    "local_rotations",
    "matrix_from_quaternion",
    "quaternion_from_matrix",
    "solve",
]


class Pose(NamedTuple):
    """A skeleton's rotations.

    Attributes
    ----------
    root:
        ``(..., 3, 3)`` the pelvis's world rotation.
    bones:
        ``(..., B, 3, 3)`` each bone's world rotation, in :attr:`Rig.names` order.
    """

    root: np.ndarray
    bones: np.ndarray


def _unit(vectors: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return vectors / np.linalg.norm(vectors, axis=-1, keepdims=True)


def _transpose(m: np.ndarray) -> np.ndarray:
    return np.swapaxes(m, -1, -2)


def solve(positions: np.ndarray, rig: Rig, rest: np.ndarray | None = None) -> Pose:
    """The world rotation of the pelvis and of every bone.

    The pelvis's x runs along the hips' left-to-right axis and its y toward the spine (made
    square to x): the identity when the hips are level and the spine upright.

    Parameters
    ----------
    positions:
        ``(..., J, 3)`` metres, world frame (right-handed, y up), of ``rig.skeleton``'s
        joints; NaN where missing.
    rest:
        ``(B, 3)`` unit rest directions (rest-pose axes); default ``rig.rest``.

    Returns
    -------
    Pose
        NaN rotations where a bone's joints, or its ancestors', are missing.
    """
    from .kernel import solve_frames

    positions = np.asarray(positions, dtype=np.float64)
    lead = positions.shape[:-2]
    flat = np.ascontiguousarray(positions.reshape((-1,) + positions.shape[-2:]))
    if rest is None:
        rest, half_axes = rig.rest, rig.half_axes
    else:
        rest = np.ascontiguousarray(rest, dtype=np.float64)
        half_axes = half_turn_axes(rig, rest)
    t = rig.tables
    root, bones = solve_frames(
        flat, rig.skeleton.root, int(rig.hips[0]), int(rig.hips[1]), rig.spine, rig.heads,
        rig.tails, rig.parents, rest, half_axes, t.n_sources, t.n_pairs,
        t.pairs, t.references, TWIST_SINE_UNSURE, TWIST_SINE_SURE)
    return Pose(root.reshape(lead + (3, 3)), bones.reshape(lead + (rig.n_bones, 3, 3)))


def half_turn_axes(rig: Rig, rest: np.ndarray) -> np.ndarray:
    """``(B, 3)`` an axis square to each rest direction, for a bone that points exactly
    against it: the first twist source's rest reference, else the world axis furthest
    from it."""
    out = np.empty_like(rest)
    for b in range(rig.n_bones):
        axis = rig.twists[b][0][1] if rig.twists[b] else np.eye(3)[np.argmin(np.abs(rest[b]))]
        axis = axis - (axis @ rest[b]) * rest[b]
        if np.linalg.norm(axis) < 0.5:
            axis = np.eye(3)[np.argmin(np.abs(rest[b]))]
            axis = axis - (axis @ rest[b]) * rest[b]
        out[b] = axis / np.linalg.norm(axis)
    return out


def local_rotations(pose: Pose, rig: Rig) -> np.ndarray:
    """``(..., B, 3, 3)`` each bone's rotation relative to its parent (the pelvis for the
    bones that hang from it)."""
    parents = np.where(rig.parents < 0, 0, rig.parents)
    parent = pose.bones[..., parents, :, :]
    parent = np.where((rig.parents < 0)[:, None, None], pose.root[..., None, :, :], parent)
    return _transpose(parent) @ pose.bones


def forward_kinematics(root_position: np.ndarray, bones: np.ndarray, rig: Rig,
                       lengths: np.ndarray, rest: np.ndarray | None = None) -> np.ndarray:
    """``(..., J, 3)`` joint positions, metres, world frame, from the root joint's position
    ``(..., 3)``, the bones' world rotations ``(..., B, 3, 3)`` and their rest lengths
    ``(B,)`` or ``(..., B)`` metres (rest directions ``(B, 3)``, default ``rig.rest``)."""
    rest = rig.rest if rest is None else rest
    lengths = np.broadcast_to(lengths, bones.shape[:-2])
    out = np.empty(bones.shape[:-3] + (rig.skeleton.n_joints, 3))
    out[..., rig.skeleton.root, :] = root_position
    vectors = lengths[..., None] * np.einsum("...bij,bj->...bi", bones, rest)
    for b in range(rig.n_bones):
        out[..., rig.tails[b], :] = out[..., rig.heads[b], :] + vectors[..., b, :]
    return out


def held(values: np.ndarray, before: np.ndarray) -> np.ndarray:
    """``values`` ``(F, *items, *tail)`` over frames with each missing entry (any NaN over
    ``tail``, the last ``before.ndim`` axes) the last known one of its item, or ``before``
    where there is none yet (the identity for rotations, the first known place for a
    position)."""
    tail = tuple(range(-before.ndim, 0)) if before.ndim else ()
    known = np.isfinite(values).all(axis=tail) if tail else np.isfinite(values)
    frames = np.arange(len(values)).reshape((-1,) + (1,) * (known.ndim - 1))
    last = np.maximum.accumulate(np.where(known, frames, -1), axis=0)
    index = np.maximum(last, 0).reshape(last.shape + (1,) * before.ndim)
    out = np.take_along_axis(values, index, axis=0)
    out[last < 0] = before
    return out


def quaternion_from_matrix(m: np.ndarray) -> np.ndarray:
    """``(..., 4)`` unit quaternions ``(x, y, z, w)``, ``w >= 0``, of ``(..., 3, 3)``
    rotations (the largest-component method, stable at every angle; the compiled one VMC
    uses)."""
    from .kernel import quaternions

    m = np.asarray(m, dtype=np.float64)
    flat = np.ascontiguousarray(m.reshape(-1, 3, 3))
    return quaternions(flat).reshape(m.shape[:-2] + (4,))


def matrix_from_quaternion(q: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotations of ``(..., 4)`` unit quaternions ``(x, y, z, w)``."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def compile_kernels() -> None:
    """Compile the solve's kernels, or load them from numba's cache (one signature serves
    every rig), so the first frame does not wait for them: about 4 s the first time."""
    from .rig import rig_for
    from .vmc import VmcEncoder

    rig = rig_for("kinect_v2")
    positions = rig.skeleton.bone_lengths[:, None] * rig.rest  # any finite pose will do
    joints = np.zeros((1, rig.skeleton.n_joints, 3))
    joints[0, rig.tails] = positions
    VmcEncoder(rig).poses(joints)
    quaternion_from_matrix(np.eye(3)[None])
