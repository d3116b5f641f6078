"""What turns a skeleton's joint positions into bone rotations: each bone's name, its rest
direction, where its twist comes from, and which Unity humanoid bone it drives.

A :class:`Rig` has one bone per joint of a :class:`~skelfuse.model.skeletons.SkeletonDefinition`
other than the root: the bone runs from the joint's parent (its *head*) to the joint (its
*tail*), and is named as an animator would name it (``LeftUpperArm`` runs from
``ShoulderLeft`` to ``ElbowLeft``; Unity's HumanBodyBones names wherever one fits). The root
carries the pelvis, whose frame comes from the hips' left-to-right axis and the spine.

**The rest pose** is a T-pose in the world frame's axes: x to the person's right, y up, the
person facing -z (so Unity's forward, +z in its left-handed frame, is our -z). Limbs point
along the axes there: arms out sideways, palms down, legs and spine straight; the elbows
bend forward and the knees back from it. Bones that never point along an axis in a relaxed
body — the pelvis's hip bones, the clavicles, the feet, the thumbs, the face — rest at their
*neutral* direction: measured on the real recordings in ``../shared/data`` for the typical
rest (:data:`NEUTRAL`), learned from the person's own motion for an export
(:func:`~skelfuse.animation.rest.learn_rest`).

**Twist.** A direction fixes a bone up to a turn about itself; the rest comes from a second
vector, a :class:`Twist` source: the forearm for the upper arm (the plane of the elbow's
bend), the thumb for the forearm and hand, the knee's bend and the foot for the thigh, the
shoulders for the chest. A source counts in proportion to how well it is defined (a straight
arm has no bend plane) and, where none is, the bone takes the least turn from its parent.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from ..model.skeletons import (
    AZURE_KINECT,
    KINECT_V1,
    KINECT_V2,
    SkeletonDefinition,
    get_skeleton,
)

__all__ = ["NEUTRAL", "RIGS", "UNITY_HIERARCHY", "BoneSpec", "Rig", "Twist", "rig_for"]

#: A source counts not at all while the angle between it and the bone is under about 10°
#: (sin 0.17), fully from about 30° (sin 0.5): a straight elbow's bend plane is noise, a
#: 30° bend is certain.
TWIST_SINE_UNSURE = 0.17
TWIST_SINE_SURE = 0.5


@dataclass(frozen=True)
class Twist:
    """A vector that sets a bone's turn about itself.

    Attributes
    ----------
    pairs:
        ``(from_joint, to_joint)`` pairs; the vector is the sum of their unit vectors (one
        pair, usually; the spine takes the mean of the hips' and the shoulders' axes).
    rest:
        Its direction in the rest pose (world axes: x right, y up, z back).
    """

    pairs: tuple[tuple[str, str], ...]
    rest: tuple[float, float, float]


@dataclass(frozen=True)
class BoneSpec:
    """One bone of a rig, by its tail joint.

    Attributes
    ----------
    tail:
        The joint at its end; it starts at that joint's parent.
    name:
        Its name in exports (BVH joints) and, with ``unity``, over VMC.
    rest:
        Its direction in the rest pose, or None for the neutral one (:data:`NEUTRAL`).
    twists:
        Sources of its twist, most trusted first.
    unity:
        True when it drives the Unity humanoid bone of its name.
    """

    tail: str
    name: str
    rest: tuple[float, float, float] | None = None
    twists: tuple[Twist, ...] = ()
    unity: bool = False


RIGHT, UP, BACK = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
LEFT, DOWN, FORWARD = (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0)


def _mirrored(vector: tuple[float, float, float]) -> tuple[float, float, float]:
    return (-vector[0], vector[1], vector[2])


def _limb_bones(side: str, joints: Mapping[str, str | None]) -> list[BoneSpec]:
    """The arm and leg bones of one side (``"Left"`` or ``"Right"``) from the names of a
    skeleton's joints (``joints["Elbow"] = "ElbowLeft"``; None where it has no such joint)."""
    sideways = LEFT if side == "Left" else RIGHT

    def twist(start: str, end: str, rest) -> tuple[Twist, ...]:
        if joints.get(start) is None or joints.get(end) is None:
            return ()
        return (Twist(((joints[start], joints[end]),), rest),)

    thumb = twist("Wrist", "Thumb", FORWARD)
    bones = [
        BoneSpec(joints["Shoulder"], f"{side}Shoulder", None, (), True),
        BoneSpec(joints["Elbow"], f"{side}UpperArm", sideways,
                 twist("Elbow", "Wrist", FORWARD), True),
        BoneSpec(joints["Wrist"], f"{side}LowerArm", sideways, thumb, True),
        BoneSpec(joints["Hand"], f"{side}Hand", sideways, thumb, True),
        BoneSpec(joints["Hip"], f"{side}Hip", None),
        BoneSpec(joints["Knee"], f"{side}UpperLeg", DOWN,
                 twist("Ankle", "Knee", FORWARD) + twist("Ankle", "Foot", FORWARD), True),
        BoneSpec(joints["Ankle"], f"{side}LowerLeg", DOWN, twist("Ankle", "Foot", FORWARD), True),
        BoneSpec(joints["Foot"], f"{side}Foot", None, twist("Ankle", "Knee", UP), True),
    ]
    if joints.get("HandTip"):
        bones.append(BoneSpec(joints["HandTip"], f"{side}HandTip", sideways, thumb))
    if joints.get("Thumb"):
        bones.append(BoneSpec(joints["Thumb"], f"{side}Thumb", None))
    if joints.get("Clavicle"):
        bones.append(BoneSpec(joints["Clavicle"], f"{side}Chest", None))
    for extra in ("Eye", "Ear"):
        if joints.get(extra):
            bones.append(BoneSpec(joints[extra], f"{side}{extra}", None))
    return bones


def _kinect_sides(v2: bool) -> list[BoneSpec]:
    bones = []
    for side in ("Left", "Right"):
        names = {part: f"{part}{side}" for part in
                 ("Shoulder", "Elbow", "Wrist", "Hand", "Hip", "Knee", "Ankle", "Foot")}
        if v2:
            names.update(HandTip=f"HandTip{side}", Thumb=f"Thumb{side}")
        bones += _limb_bones(side, names)
    return bones


def _azure_sides() -> list[BoneSpec]:
    bones = []
    for side in ("Left", "Right"):
        upper = side.upper()
        names = {part: f"{azure}_{upper}" for part, azure in (
            ("Shoulder", "SHOULDER"), ("Elbow", "ELBOW"), ("Wrist", "WRIST"), ("Hand", "HAND"),
            ("HandTip", "HANDTIP"), ("Thumb", "THUMB"), ("Hip", "HIP"), ("Knee", "KNEE"),
            ("Ankle", "ANKLE"), ("Foot", "FOOT"), ("Clavicle", "CLAVICLE"), ("Eye", "EYE"),
            ("Ear", "EAR"))}
        bones += _limb_bones(side, names)
    return bones


@dataclass(frozen=True)
class RigSpec:
    """The rig of one skeleton: its bones and the joints that frame the pelvis.

    Attributes
    ----------
    skeleton:
        The skeleton it animates.
    hips:
        ``(left_hip, right_hip)``: their axis is the pelvis's x (the person's right).
    spine:
        The joint the pelvis's y points to (from the root).
    bones:
        One :class:`BoneSpec` per joint but the root.
    """

    skeleton: SkeletonDefinition
    hips: tuple[str, str]
    spine: str
    bones: tuple[BoneSpec, ...]


def _unity_hierarchy() -> dict[str, str]:
    """Unity's humanoid (HumanBodyBones): each body bone's parent. A bone whose parent a
    skeleton does not drive (UpperChest, which only the Azure Kinect has) hangs from the
    nearest ancestor it does drive."""
    parents = {"Spine": "Hips", "Chest": "Spine", "UpperChest": "Chest",
               "Neck": "UpperChest", "Head": "Neck"}
    for side in ("Left", "Right"):
        parents.update({
            f"{side}Shoulder": "UpperChest", f"{side}UpperArm": f"{side}Shoulder",
            f"{side}LowerArm": f"{side}UpperArm", f"{side}Hand": f"{side}LowerArm",
            f"{side}UpperLeg": "Hips", f"{side}LowerLeg": f"{side}UpperLeg",
            f"{side}Foot": f"{side}LowerLeg",
        })
    return parents


#: Unity's humanoid hierarchy: each bone the rigs drive, and its parent.
UNITY_HIERARCHY: Mapping[str, str] = _unity_hierarchy()


_SHOULDERS_AND_HIPS = {
    "kinect_v2": (("ShoulderLeft", "ShoulderRight"), ("HipLeft", "HipRight")),
    "kinect_v1": (("ShoulderLeft", "ShoulderRight"), ("HipLeft", "HipRight")),
    "azure_kinect": (("SHOULDER_LEFT", "SHOULDER_RIGHT"), ("HIP_LEFT", "HIP_RIGHT")),
}


def _torso(skeleton: str) -> tuple[Twist, Twist, tuple[str, str]]:
    """The spine's twist (the mean of the hips' and shoulders' axes: the pelvis-to-chest
    turn shared between the spine's two bones), the chest's (the shoulders), and the hips
    that frame the pelvis."""
    shoulders, hips = _SHOULDERS_AND_HIPS[skeleton]
    return Twist((shoulders, hips), RIGHT), Twist((shoulders,), RIGHT), hips


def _kinect_v2() -> RigSpec:
    spine, chest, hips = _torso("kinect_v2")
    bones = (
        BoneSpec("SpineMid", "Spine", UP, (spine,), True),
        BoneSpec("SpineShoulder", "Chest", UP, (chest,), True),
        BoneSpec("Neck", "Neck", UP, (), True),
        BoneSpec("Head", "Head", UP, (), True),
        *_kinect_sides(v2=True),
    )
    return RigSpec(KINECT_V2, hips, "SpineMid", bones)


def _kinect_v1() -> RigSpec:
    spine, chest, hips = _torso("kinect_v1")
    bones = (
        BoneSpec("Spine", "Spine", UP, (spine,), True),
        BoneSpec("ShoulderCenter", "Chest", UP, (chest,), True),
        BoneSpec("Head", "Neck", UP, (), True),
        *_kinect_sides(v2=False),
    )
    return RigSpec(KINECT_V1, hips, "Spine", bones)


def _azure() -> RigSpec:
    spine, chest, hips = _torso("azure_kinect")
    ears = Twist((("EAR_LEFT", "EAR_RIGHT"),), RIGHT)
    bones = (
        BoneSpec("SPINE_NAVEL", "Spine", UP, (spine,), True),
        BoneSpec("SPINE_CHEST", "Chest", UP, (chest,), True),
        BoneSpec("NECK", "UpperChest", UP, (chest,), True),
        BoneSpec("HEAD", "Neck", UP, (ears,), True),
        BoneSpec("NOSE", "Head", None, (ears,), True),
        *_azure_sides(),
    )
    return RigSpec(AZURE_KINECT, hips, "SPINE_NAVEL", bones)


#: Neutral rest directions (unit, rest-pose axes) of the bones with ``rest=None``, in their
#: parent's frame, by skeleton and bone name: the medians of :func:`~.rest.learn_rest` over
#: the real recordings of ``../shared/data`` (the seven NTU RGB+D takes for Kinect v2, both
#: Azure Kinect sets, 30 Northwestern-UCLA views for Kinect v1), the left and mirrored right
#: sides averaged, rounded. Left bones only; the right ones are their mirror images.
NEUTRAL: dict[str, dict[str, tuple[float, float, float]]] = {
    "kinect_v2": {
        "LeftHip": (-0.9, 0.08, -0.43),
        "LeftShoulder": (-0.96, -0.2, -0.13),
        "LeftFoot": (0.0, -0.44, -0.87),
        "LeftThumb": (-0.78, 0.0, -0.62),
    },
    "kinect_v1": {
        "LeftHip": (-0.7, -0.7, -0.03),
        "LeftShoulder": (-0.85, -0.53, 0.03),
        "LeftFoot": (0.0, -0.52, -0.85),
    },
    "azure_kinect": {
        "LeftHip": (-1.0, 0.0, 0.0),
        "LeftChest": (-0.18, 0.93, 0.32),
        "LeftShoulder": (-0.94, 0.24, -0.24),
        "LeftFoot": (0.0, -0.58, -0.82),
        "LeftThumb": (-0.92, 0.0, -0.38),
        "Head": (0.0, 0.39, -0.92),
        "LeftEye": (-0.18, 0.62, -0.76),
        "LeftEar": (-0.8, 0.6, 0.03),
    },
}


class TwistTables(NamedTuple):
    """Twist sources as arrays: ``n_sources`` ``(B,)``, ``n_pairs`` ``(B, S)``, ``pairs``
    ``(B, S, Q, 2)`` joint indices and ``references`` ``(B, S, 3)`` unit rest references."""

    n_sources: np.ndarray
    n_pairs: np.ndarray
    pairs: np.ndarray
    references: np.ndarray


class Rig:
    """A :class:`RigSpec` resolved to joint indices and arrays, ready for the solver.

    Attributes
    ----------
    skeleton:
        The skeleton it animates.
    names:
        ``(B,)`` bone names, parents before children.
    heads, tails:
        ``(B,)`` joint index at each bone's start and end.
    parents:
        ``(B,)`` index of the bone each hangs from, -1 for the root (the pelvis).
    rest:
        ``(B, 3)`` unit rest directions (rest-pose axes; typical neutral ones where
        :class:`BoneSpec` gives none).
    hips, spine:
        Joint indices of the left and right hip and the pelvis's up joint.
    """

    def __init__(self, spec: RigSpec) -> None:
        skeleton = spec.skeleton
        by_tail = {skeleton.index(b.tail): b for b in spec.bones}
        order = [j for j in skeleton.topological_order if j != skeleton.root]
        if sorted(by_tail) != sorted(order):
            raise ValueError(f"{skeleton.name}: the rig needs one bone per non-root joint")
        self.spec = spec
        self.skeleton = skeleton
        self.specs = tuple(by_tail[j] for j in order)
        self.names = tuple(b.name for b in self.specs)
        self.tails = np.array(order, dtype=np.intp)
        self.heads = skeleton.parents[self.tails]
        bone_of_tail = {int(t): i for i, t in enumerate(self.tails)}
        self.parents = np.array([bone_of_tail.get(int(h), -1) for h in self.heads], np.intp)
        neutral = NEUTRAL[skeleton.name]
        rest = []
        for bone in self.specs:
            if bone.rest is not None:
                rest.append(bone.rest)
            elif bone.name in neutral:
                rest.append(neutral[bone.name])
            else:
                rest.append(_mirrored(neutral[bone.name.replace("Right", "Left", 1)]))
        rest = np.array(rest, dtype=np.float64)
        self.rest = rest / np.linalg.norm(rest, axis=1, keepdims=True)
        self.hips = skeleton.indices(spec.hips)
        self.spine = skeleton.index(spec.spine)
        self.twists = tuple(self._twists(bone, i) for i, bone in enumerate(self.specs))

    def _twists(self, bone: BoneSpec, i: int) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """Each source as ``(pairs (P, 2) joint indices, rest reference (3,) unit, at right
        angles to the bone's rest direction)``."""
        out = []
        for twist in bone.twists:
            pairs = np.array([self.skeleton.indices(p) for p in twist.pairs], np.intp)
            rest = np.asarray(twist.rest, np.float64)
            rest = rest - (rest @ self.rest[i]) * self.rest[i]
            if np.linalg.norm(rest) < 0.5:
                raise ValueError(f"{bone.name}: a twist source rests along the bone")
            out.append((pairs, rest / np.linalg.norm(rest)))
        return tuple(out)

    @cached_property
    def half_axes(self) -> np.ndarray:
        """``(B, 3)`` an axis square to each rest direction (see
        :func:`~skelfuse.animation.rotations.half_turn_axes`)."""
        from .rotations import half_turn_axes

        return half_turn_axes(self, self.rest)

    @cached_property
    def tables(self) -> TwistTables:
        """The twist sources as the compiled solve takes them."""
        n = self.n_bones
        sources = max([len(t) for t in self.twists] + [1])
        most = max([len(p) for t in self.twists for p, _ in t] + [1])
        tables = TwistTables(np.zeros(n, np.intp), np.zeros((n, sources), np.intp),
                             np.zeros((n, sources, most, 2), np.intp),
                             np.zeros((n, sources, 3)))
        for b, twists in enumerate(self.twists):
            tables.n_sources[b] = len(twists)
            for s, (pairs, reference) in enumerate(twists):
                tables.n_pairs[b, s] = len(pairs)
                tables.pairs[b, s, : len(pairs)] = pairs
                tables.references[b, s] = reference
        return tables

    @property
    def n_bones(self) -> int:
        return len(self.names)

    def bone(self, name: str) -> int:
        """Index of a bone by name; a ``KeyError`` lists the names."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no bone {name!r} (bones: {', '.join(self.names)})") from None

    @cached_property
    def unity_parents(self) -> dict[str, str]:
        """Each Unity bone it drives, and the Unity bone that one hangs from in this rig
        (:data:`UNITY_HIERARCHY`, skipping bones it does not drive; ``Hips`` for the root)."""
        driven = {b.name for b in self.specs if b.unity}
        out = {}
        for name in (b.name for b in self.specs if b.unity):
            parent = UNITY_HIERARCHY[name]
            while parent != "Hips" and parent not in driven:
                parent = UNITY_HIERARCHY[parent]
            out[name] = parent
        return out

    @cached_property
    def unity(self) -> tuple[tuple[str, int, int], ...]:
        """``(name, bone, parent_bone)`` of each Unity humanoid bone it drives, the root
        (``Hips``, bone -1) first and every parent before its children; ``parent_bone`` is
        -1 for bones hanging from the hips."""
        index = {b.name: i for i, b in enumerate(self.specs) if b.unity}
        out = [("Hips", -1, -1)]
        for name, parent in self.unity_parents.items():
            out.append((name, index[name], -1 if parent == "Hips" else index[parent]))
        return tuple(out)

    @cached_property
    def unity_heads(self) -> tuple[int, ...]:
        """The joint each Unity bone of :attr:`unity` starts at (the root for ``Hips``)."""
        return tuple(self.skeleton.root if b < 0 else int(self.heads[b])
                     for _, b, _ in self.unity)

    @cached_property
    def children(self) -> tuple[tuple[int, ...], ...]:
        """Bones that start at each bone's tail."""
        return tuple(tuple(int(c) for c in np.flatnonzero(self.parents == b))
                     for b in range(self.n_bones))

    def __repr__(self) -> str:
        return f"Rig({self.skeleton.name!r}, {self.n_bones} bones)"


_SPECS = {"kinect_v2": _kinect_v2, "kinect_v1": _kinect_v1, "azure_kinect": _azure}
RIGS: dict[str, Rig] = {}


def rig_for(skeleton: str | SkeletonDefinition) -> Rig:
    """The rig of a built-in skeleton (built once)."""
    skeleton = get_skeleton(skeleton)
    if skeleton.name not in RIGS:
        RIGS[skeleton.name] = Rig(_SPECS[skeleton.name]())
    return RIGS[skeleton.name]
