"""One person's motion as a BVH file (Biovision Hierarchy), for Blender, MotionBuilder and
every retargeting tool.

**The hierarchy** is the rig's (:mod:`.rig`): a ``ROOT Hips`` at the skeleton's root joint
(the pelvis, six channels), then one ``JOINT`` per bone, named as animators name them
(``LeftUpperArm``), placed at the bone's start with three rotation channels that turn the
bone. A bone that leaves the root (the spine, the hip bones) starts with a zero offset, as
the CMU database's ``LHipJoint`` does; a bone with nothing after it ends in an ``End Site``
at its tail. Offsets are the person's own rest skeleton (:func:`~.rest.learn_rest`): their
median bone lengths along the T-pose directions, their neutral ones for the hips,
clavicles, feet, thumbs and face. So every frame's joints are the fused joints, but for how
far a bone's length strays from its median.

**Axes and units.** The world frame as skelfuse has it: right-handed, y up, the person
facing -z in the rest pose; metres by default (``units="cm"`` for MotionBuilder's habit).
Blender's importer takes y up as it is and turns it to its z up; with a metre file keep its
scale at 1.

**Angles** are Euler angles in degrees, in an order chosen per joint so that the middle
axis (the one that can lock) is the bone's own: its twist, which stays small. The root is
``Yrotation Xrotation Zrotation``, heading first, so a person may turn any amount. Angles
are unwrapped over frames: a turn past 180° goes on to 181°, not back to -179°.
"""

from __future__ import annotations

import warnings
from os import PathLike

import numpy as np

from ..io.atomic import atomic_open
from .rest import RestPose
from .rig import Rig
from .rotations import held, local_rotations, solve

__all__ = ["UNITS", "bvh_text", "euler_orders", "write_bvh"]

#: Units a BVH may be written in, metres per unit.
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}

_AXES = "XYZ"
#: The root's order: heading (about y) first, so it never locks.
ROOT_ORDER = "YXZ"


def euler_orders(rig: Rig, rest: RestPose) -> list[str]:
    """Each bone's Euler order (``"ZXY"``: z, then x, then y, intrinsic): its middle axis
    is the world axis its rest direction is nearest."""
    orders = []
    for direction in rest.directions:
        middle = int(np.argmax(np.abs(direction)))
        others = [a for a in (2, 0, 1) if a != middle]
        orders.append(_AXES[others[0]] + _AXES[middle] + _AXES[others[1]])
    return orders


def _euler(matrices: np.ndarray, order: str) -> np.ndarray:
    """``(T, 3)`` degrees, unwrapped over frames, of ``(T, 3, 3)`` rotations."""
    from scipy.spatial.transform import Rotation

    with warnings.catch_warnings():  # gimbal lock still gives angles that compose right
        warnings.simplefilter("ignore", UserWarning)
        angles = Rotation.from_matrix(matrices).as_euler(order, degrees=True)
    return np.unwrap(angles, period=360.0, axis=0)


def _hierarchy(rig: Rig, rest: RestPose, orders: list[str], scale: float) -> tuple[str, list]:
    """The HIERARCHY section and the bones in the order their channels appear."""
    lines = ["HIERARCHY", "ROOT Hips", "{", "\tOFFSET 0.000000 0.000000 0.000000",
             "\tCHANNELS 6 Xposition Yposition Zposition "
             + " ".join(f"{a}rotation" for a in ROOT_ORDER)]
    offsets = rest.offsets() / scale
    order: list[int] = []

    def joint(b: int, depth: int) -> None:
        tab = "\t" * depth
        parent = rig.parents[b]
        offset = np.zeros(3) if parent < 0 else offsets[parent]
        lines.append(f"{tab}JOINT {rig.names[b]}")
        lines.append(f"{tab}{{")
        lines.append(f"{tab}\tOFFSET {offset[0]:.6f} {offset[1]:.6f} {offset[2]:.6f}")
        lines.append(f"{tab}\tCHANNELS 3 " + " ".join(f"{a}rotation" for a in orders[b]))
        order.append(b)
        children = rig.children[b]
        for child in children:
            joint(child, depth + 1)
        if not children:
            end = offsets[b]
            lines.extend([f"{tab}\tEnd Site", f"{tab}\t{{",
                          f"{tab}\t\tOFFSET {end[0]:.6f} {end[1]:.6f} {end[2]:.6f}",
                          f"{tab}\t}}"])
        lines.append(f"{tab}}}")

    for b in np.flatnonzero(rig.parents < 0):
        joint(int(b), 1)
    lines.append("}")
    return "\n".join(lines), order


def bvh_text(positions: np.ndarray, rate: float, rig: Rig, rest: RestPose,
             units: str = "m") -> str:
    """The BVH of one person: ``positions`` ``(T, J, 3)`` metres, world frame, one frame
    every ``1 / rate`` seconds, NaN where missing (a missing bone keeps its last rotation,
    a missing pelvis its last place)."""
    if units not in UNITS:
        raise ValueError(f"BVH units {units!r}: expected one of {', '.join(UNITS)}")
    scale = UNITS[units]
    pose = solve(positions, rig, rest.directions)
    local = local_rotations(pose, rig)
    root, local = held(pose.root, np.eye(3)), held(local, np.eye(3))
    place = positions[:, rig.skeleton.root]
    known = np.isfinite(place).all(axis=1)
    if not known.any():
        raise ValueError("no frame has the root joint")
    place = held(place, place[np.argmax(known)])
    orders = euler_orders(rig, rest)
    hierarchy, order = _hierarchy(rig, rest, orders, scale)
    columns = [place / scale, _euler(root, ROOT_ORDER)]
    columns += [_euler(local[:, b], orders[b]) for b in order]
    values = np.concatenate(columns, axis=1)
    motion = ["MOTION", f"Frames: {len(values)}", f"Frame Time: {1.0 / rate:.8f}"]
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in values.tolist())
    return f"{hierarchy}\n" + "\n".join(motion) + f"\n{body}\n"


def write_bvh(path: str | PathLike[str], positions: np.ndarray, rate: float, rig: Rig,
              rest: RestPose, units: str = "m") -> None:
    """Write :func:`bvh_text` to ``path``, atomically."""
    text = bvh_text(positions, rate, rig, rest, units)
    with atomic_open(path, "w", encoding="utf-8", newline="\n") as file:
        file.write(text)
