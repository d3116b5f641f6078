"""Skeleton definitions as data: joints, hierarchy, mirror pairs, sides, bones and mappings.

Everything that needs the topology of a skeleton — bone constraints, left/right relabelling,
the viewer's lines, evaluation — derives it from a :class:`SkeletonDefinition` here. Three
are built in: Kinect v1 (20 joints), Kinect v2 (25) and Azure Kinect (32), with the SDKs' own
joint names and order. :func:`map_joints` carries positions between them where joints
correspond, so a rig that mixes sensor types fuses into one skeleton.

Typical bone lengths are for an adult of about 1.72 m, from segment proportions of the
anthropometric literature (Winter, *Biomechanics and Motor Control of Human Movement*) placed
where the SDKs put their joints; they are cross-checked against the real recordings in
``../shared/data`` by the test suite. They seed bone constraints before a person's own lengths
are learned, and they scale simulated actors.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType

import numpy as np

from ..errors import InputError

__all__ = [
    "AZURE_KINECT",
    "KINECT_V1",
    "KINECT_V2",
    "SKELETONS",
    "JointMapping",
    "SkeletonDefinition",
    "get_skeleton",
    "group_values",
    "joint_mapping",
    "map_joints",
    "skeleton_for_joint_names",
]

#: Joint groups, used for per-group process noise and per-group reports.
JOINT_GROUPS = ("torso", "head", "arm", "hand", "leg", "foot")


def group_values(**values: float) -> MappingProxyType:
    """A read-only value per joint group (every one of :data:`JOINT_GROUPS`), for
    per-group parameters such as noise factors."""
    missing = set(JOINT_GROUPS) - set(values)
    unknown = set(values) - set(JOINT_GROUPS)
    if missing or unknown:
        raise ValueError(f"joint groups: missing {sorted(missing)}, unknown {sorted(unknown)}")
    return MappingProxyType(dict(values))


def _normalise(name: str) -> str:
    """Spelling-insensitive key for a joint name: ``'Spine_Navel'`` and ``'SPINENAVEL'`` match."""
    return name.replace("_", "").replace(" ", "").replace("-", "").lower()


@dataclass(frozen=True, eq=False)
class SkeletonDefinition:
    """The topology of one skeleton type.

    Parameters
    ----------
    name:
        Registry key, e.g. ``"kinect_v2"``.
    title:
        Human-readable name, e.g. ``"Kinect v2"``.
    joints:
        One ``(joint_name, parent_name, group, typical_bone_length_m)`` per joint, in the
        SDK's joint order. The root has parent ``None`` and bone length 0. Every other joint's
        parent comes earlier or later in the list; the hierarchy must be a tree.
    aliases:
        Other spellings of joint names met in files (``"SPINE_NAVAL"`` for ``"SPINE_NAVEL"``).
    """

    name: str
    title: str
    joints: tuple[tuple[str, str | None, str, float], ...]
    aliases: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = [j[0] for j in self.joints]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.name}: duplicate joint names")
        roots = [j[0] for j in self.joints if j[1] is None]
        if len(roots) != 1:
            raise ValueError(f"{self.name}: expected exactly one root joint, got {roots}")
        for joint, parent, group, _ in self.joints:
            if parent is not None and parent not in names:
                raise ValueError(f"{self.name}: parent {parent!r} of {joint!r} is not a joint")
            if group not in JOINT_GROUPS:
                raise ValueError(f"{self.name}: unknown group {group!r}, expected {JOINT_GROUPS}")
        # every joint must reach the root: a cycle would make the traversal order shorter
        if len(self.topological_order) != len(names):
            raise ValueError(f"{self.name}: the joint hierarchy has a cycle")

    # ----- per-joint arrays -------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @cached_property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j[0] for j in self.joints)

    @cached_property
    def parents(self) -> np.ndarray:
        """``(J,)`` int: index of each joint's parent, -1 for the root."""
        index = {n: i for i, n in enumerate(self.joint_names)}
        parents = [-1 if p is None else index[p] for _, p, _, _ in self.joints]
        return np.array(parents, dtype=np.intp)

    @property
    def root(self) -> int:
        return int(np.flatnonzero(self.parents < 0)[0])

    @cached_property
    def groups(self) -> tuple[str, ...]:
        """Group of each joint: one of :data:`JOINT_GROUPS`."""
        return tuple(j[2] for j in self.joints)

    @cached_property
    def sides(self) -> tuple[str, ...]:
        """``"left"``, ``"right"`` or ``"centre"`` for each joint (the person's own left)."""
        out = []
        for name in self.joint_names:
            key = _normalise(name)
            if key.endswith("left") or key.startswith("left"):
                out.append("left")
            elif key.endswith("right") or key.startswith("right"):
                out.append("right")
            else:
                out.append("centre")
        return tuple(out)

    @cached_property
    def mirror(self) -> np.ndarray:
        """``(J,)`` int: index of each joint's left/right counterpart; itself for centre joints."""
        keys = [_normalise(n) for n in self.joint_names]
        out = np.arange(self.n_joints, dtype=np.intp)
        for i, (key, side) in enumerate(zip(keys, self.sides, strict=True)):
            if side == "centre":
                continue
            other = "right" if side == "left" else "left"
            twin = key.replace(side, other)
            if twin not in keys:
                raise ValueError(f"{self.name}: {self.joint_names[i]!r} has no mirror joint")
            out[i] = keys.index(twin)
        return out

    @cached_property
    def mirror_pairs(self) -> np.ndarray:
        """``(P, 2)`` int: ``(left, right)`` joint indices of every mirror pair."""
        left = [i for i, s in enumerate(self.sides) if s == "left"]
        return np.array([(i, int(self.mirror[i])) for i in left], dtype=np.intp).reshape(-1, 2)

    @cached_property
    def bones(self) -> np.ndarray:
        """``(J-1, 2)`` int: ``(parent, child)`` of every bone, parents before children."""
        order = self.topological_order
        return np.array([(int(self.parents[c]), c) for c in order[1:]], dtype=np.intp)

    @cached_property
    def bone_lengths(self) -> np.ndarray:
        """``(J-1,)`` metres: typical adult length of each bone in :attr:`bones` order."""
        lengths = np.array([j[3] for j in self.joints], dtype=np.float64)
        return lengths[self.bones[:, 1]]

    @cached_property
    def topological_order(self) -> tuple[int, ...]:
        """Joint indices ordered so every parent comes before its children (root first)."""
        children: dict[int, list[int]] = {}
        parent_of = [None if p is None else self._raw_index(p) for _, p, _, _ in self.joints]
        for child, parent in enumerate(parent_of):
            if parent is not None:
                children.setdefault(parent, []).append(child)
        root = parent_of.index(None)
        order, stack = [], [root]
        while stack:
            joint = stack.pop(0)
            order.append(joint)
            stack.extend(children.get(joint, []))
        return tuple(order)

    def _raw_index(self, name: str) -> int:
        return [j[0] for j in self.joints].index(name)

    # ----- name look-up -----------------------------------------------------------------
    @cached_property
    def _lookup(self) -> dict[str, int]:
        table = {_normalise(n): i for i, n in enumerate(self.joint_names)}
        for alias, target in self.aliases.items():
            table[_normalise(alias)] = table[_normalise(target)]
        return table

    def has_joint(self, name: str) -> bool:
        return _normalise(name) in self._lookup

    def index(self, name: str) -> int:
        """Index of a joint by name (case, ``_`` and known aliases do not matter).

        Raises :class:`~skelfuse.errors.InputError` naming the valid joints for an unknown name.
        """
        try:
            return self._lookup[_normalise(name)]
        except KeyError:
            raise InputError(
                f"unknown joint name {name!r} for the {self.title} skeleton "
                f"(expected one of {', '.join(self.joint_names)})"
            ) from None

    def indices(self, names: Sequence[str]) -> np.ndarray:
        """``(len(names),)`` int indices of several joints; see :meth:`index`."""
        return np.array([self.index(n) for n in names], dtype=np.intp)

    def __repr__(self) -> str:
        return f"SkeletonDefinition({self.name!r}, {self.n_joints} joints)"


# --------------------------------------------------------------------------------------
# The built-in skeletons. Lengths in metres, bone from the parent to the joint.

KINECT_V2 = SkeletonDefinition(
    name="kinect_v2",
    title="Kinect v2",
    joints=(
        ("SpineBase", None, "torso", 0.0),
        ("SpineMid", "SpineBase", "torso", 0.27),
        ("Neck", "SpineShoulder", "head", 0.07),
        ("Head", "Neck", "head", 0.14),
        ("ShoulderLeft", "SpineShoulder", "arm", 0.16),
        ("ElbowLeft", "ShoulderLeft", "arm", 0.26),
        ("WristLeft", "ElbowLeft", "arm", 0.24),
        ("HandLeft", "WristLeft", "hand", 0.06),
        ("ShoulderRight", "SpineShoulder", "arm", 0.16),
        ("ElbowRight", "ShoulderRight", "arm", 0.26),
        ("WristRight", "ElbowRight", "arm", 0.24),
        ("HandRight", "WristRight", "hand", 0.06),
        ("HipLeft", "SpineBase", "leg", 0.07),
        ("KneeLeft", "HipLeft", "leg", 0.38),
        ("AnkleLeft", "KneeLeft", "leg", 0.37),
        ("FootLeft", "AnkleLeft", "foot", 0.11),
        ("HipRight", "SpineBase", "leg", 0.07),
        ("KneeRight", "HipRight", "leg", 0.38),
        ("AnkleRight", "KneeRight", "leg", 0.37),
        ("FootRight", "AnkleRight", "foot", 0.11),
        ("SpineShoulder", "SpineMid", "torso", 0.21),
        ("HandTipLeft", "HandLeft", "hand", 0.06),
        ("ThumbLeft", "WristLeft", "hand", 0.08),
        ("HandTipRight", "HandRight", "hand", 0.06),
        ("ThumbRight", "WristRight", "hand", 0.08),
    ),
)

KINECT_V1 = SkeletonDefinition(
    name="kinect_v1",
    title="Kinect v1",
    joints=(
        ("HipCenter", None, "torso", 0.0),
        ("Spine", "HipCenter", "torso", 0.08),
        ("ShoulderCenter", "Spine", "torso", 0.36),
        ("Head", "ShoulderCenter", "head", 0.18),
        ("ShoulderLeft", "ShoulderCenter", "arm", 0.17),
        ("ElbowLeft", "ShoulderLeft", "arm", 0.26),
        ("WristLeft", "ElbowLeft", "arm", 0.23),
        ("HandLeft", "WristLeft", "hand", 0.08),
        ("ShoulderRight", "ShoulderCenter", "arm", 0.17),
        ("ElbowRight", "ShoulderRight", "arm", 0.26),
        ("WristRight", "ElbowRight", "arm", 0.23),
        ("HandRight", "WristRight", "hand", 0.08),
        ("HipLeft", "HipCenter", "leg", 0.09),
        ("KneeLeft", "HipLeft", "leg", 0.45),
        ("AnkleLeft", "KneeLeft", "leg", 0.37),
        ("FootLeft", "AnkleLeft", "foot", 0.09),
        ("HipRight", "HipCenter", "leg", 0.09),
        ("KneeRight", "HipRight", "leg", 0.45),
        ("AnkleRight", "KneeRight", "leg", 0.37),
        ("FootRight", "AnkleRight", "foot", 0.09),
    ),
)

AZURE_KINECT = SkeletonDefinition(
    name="azure_kinect",
    title="Azure Kinect",
    joints=(
        ("PELVIS", None, "torso", 0.0),
        ("SPINE_NAVEL", "PELVIS", "torso", 0.18),
        ("SPINE_CHEST", "SPINE_NAVEL", "torso", 0.15),
        ("NECK", "SPINE_CHEST", "torso", 0.22),
        ("CLAVICLE_LEFT", "SPINE_CHEST", "arm", 0.18),
        ("SHOULDER_LEFT", "CLAVICLE_LEFT", "arm", 0.14),
        ("ELBOW_LEFT", "SHOULDER_LEFT", "arm", 0.28),
        ("WRIST_LEFT", "ELBOW_LEFT", "arm", 0.24),
        ("HAND_LEFT", "WRIST_LEFT", "hand", 0.10),
        ("HANDTIP_LEFT", "HAND_LEFT", "hand", 0.11),
        ("THUMB_LEFT", "WRIST_LEFT", "hand", 0.13),
        ("CLAVICLE_RIGHT", "SPINE_CHEST", "arm", 0.18),
        ("SHOULDER_RIGHT", "CLAVICLE_RIGHT", "arm", 0.14),
        ("ELBOW_RIGHT", "SHOULDER_RIGHT", "arm", 0.28),
        ("WRIST_RIGHT", "ELBOW_RIGHT", "arm", 0.24),
        ("HAND_RIGHT", "WRIST_RIGHT", "hand", 0.10),
        ("HANDTIP_RIGHT", "HAND_RIGHT", "hand", 0.11),
        ("THUMB_RIGHT", "WRIST_RIGHT", "hand", 0.13),
        ("HIP_LEFT", "PELVIS", "leg", 0.09),
        ("KNEE_LEFT", "HIP_LEFT", "leg", 0.40),
        ("ANKLE_LEFT", "KNEE_LEFT", "leg", 0.39),
        ("FOOT_LEFT", "ANKLE_LEFT", "foot", 0.18),
        ("HIP_RIGHT", "PELVIS", "leg", 0.09),
        ("KNEE_RIGHT", "HIP_RIGHT", "leg", 0.40),
        ("ANKLE_RIGHT", "KNEE_RIGHT", "leg", 0.39),
        ("FOOT_RIGHT", "ANKLE_RIGHT", "foot", 0.18),
        ("HEAD", "NECK", "head", 0.09),
        ("NOSE", "HEAD", "head", 0.16),
        ("EYE_LEFT", "HEAD", "head", 0.15),
        ("EAR_LEFT", "HEAD", "head", 0.11),
        ("EYE_RIGHT", "HEAD", "head", 0.15),
        ("EAR_RIGHT", "HEAD", "head", 0.11),
    ),
    # The Body Tracking SDK's offline_processor sample spells this one SPINE_NAVAL.
    aliases={"SPINE_NAVAL": "SPINE_NAVEL"},
)

#: Registry of built-in skeletons by name.
SKELETONS: dict[str, SkeletonDefinition] = {
    s.name: s for s in (KINECT_V1, KINECT_V2, AZURE_KINECT)
}

_SKELETON_ALIASES = {
    "kinect1": "kinect_v1",
    "kinectv1": "kinect_v1",
    "kinect2": "kinect_v2",
    "kinectv2": "kinect_v2",
    "azure": "azure_kinect",
    "azurekinect": "azure_kinect",
    "k4a": "azure_kinect",
}


def get_skeleton(name: str | SkeletonDefinition) -> SkeletonDefinition:
    """Look up a built-in skeleton by name (``"kinect_v2"``, ``"kinect2"``, ``"azure"``, …)."""
    if isinstance(name, SkeletonDefinition):
        return name
    key = name.lower().replace("-", "_")
    key = _SKELETON_ALIASES.get(key.replace("_", ""), key)
    try:
        return SKELETONS[key]
    except KeyError:
        raise InputError(
            f"unknown skeleton {name!r} (expected one of {', '.join(SKELETONS)})"
        ) from None


def skeleton_for_joint_names(names: Sequence[str]) -> SkeletonDefinition:
    """The built-in skeleton that names every joint in ``names``, the smallest that fits.

    Raises :class:`~skelfuse.errors.InputError` naming the first joint no skeleton knows.
    """
    for skeleton in sorted(SKELETONS.values(), key=lambda s: s.n_joints):
        if all(skeleton.has_joint(n) for n in names):
            return skeleton
    # Name the culprit against the skeleton that knows most of the names.
    best = max(SKELETONS.values(), key=lambda s: sum(s.has_joint(n) for n in names))
    unknown = [n for n in names if not best.has_joint(n)]
    raise InputError(
        f"unknown joint name {unknown[0]!r}: not a {best.title} joint "
        f"(and no built-in skeleton has all of these joints)"
    )


# --------------------------------------------------------------------------------------
# Mappings between skeletons


@dataclass(frozen=True, eq=False)
class JointMapping:
    """Where each joint of ``target`` comes from in ``source``.

    ``source_index[j]`` is the source joint that plays the role of target joint ``j``, or -1
    where the source has no such joint. Correspondences are by role, not exact anatomy: the
    Azure Kinect's ``SPINE_CHEST`` sits a few centimetres below the Kinect v2 ``SpineShoulder``
    it stands in for.
    """

    source: SkeletonDefinition
    target: SkeletonDefinition
    source_index: np.ndarray

    @property
    def complete(self) -> bool:
        """True when every target joint has a source."""
        return bool(np.all(self.source_index >= 0))


# Role correspondences, target name <- source name.
_V2_FROM_AZURE = {
    "SpineBase": "PELVIS",
    "SpineMid": "SPINE_NAVEL",
    "SpineShoulder": "SPINE_CHEST",
    "Neck": "NECK",
    "Head": "HEAD",
    **{
        f"{part}{side.title()}": f"{azure}_{side.upper()}"
        for side in ("left", "right")
        for part, azure in (
            ("Shoulder", "SHOULDER"),
            ("Elbow", "ELBOW"),
            ("Wrist", "WRIST"),
            ("Hand", "HAND"),
            ("HandTip", "HANDTIP"),
            ("Thumb", "THUMB"),
            ("Hip", "HIP"),
            ("Knee", "KNEE"),
            ("Ankle", "ANKLE"),
            ("Foot", "FOOT"),
        )
    },
}

_V1_FROM_V2 = {
    "HipCenter": "SpineBase",
    "Spine": "SpineMid",
    "ShoulderCenter": "SpineShoulder",
    "Head": "Head",
    **{
        f"{part}{side}": f"{part}{side}"
        for side in ("Left", "Right")
        for part in ("Shoulder", "Elbow", "Wrist", "Hand", "Hip", "Knee", "Ankle", "Foot")
    },
}


def _table(source: SkeletonDefinition, target: SkeletonDefinition) -> dict[str, str]:
    """Target-name -> source-name correspondences between two built-in skeletons."""
    pair = (source.name, target.name)
    if source.name == target.name:
        return {n: n for n in source.joint_names}
    if pair == ("azure_kinect", "kinect_v2"):
        return _V2_FROM_AZURE
    if pair == ("kinect_v2", "kinect_v1"):
        return _V1_FROM_V2
    if pair == ("kinect_v1", "kinect_v2"):
        return {v: k for k, v in _V1_FROM_V2.items()}
    if pair == ("azure_kinect", "kinect_v1"):
        return {v1: _V2_FROM_AZURE[v2] for v1, v2 in _V1_FROM_V2.items()}
    if pair == ("kinect_v2", "azure_kinect"):
        return {v: k for k, v in _V2_FROM_AZURE.items()}
    if pair == ("kinect_v1", "azure_kinect"):
        return {_V2_FROM_AZURE[v2]: v1 for v1, v2 in _V1_FROM_V2.items()}
    raise InputError(f"no joint mapping from {source.title} to {target.title}")


def joint_mapping(
    source: str | SkeletonDefinition, target: str | SkeletonDefinition
) -> JointMapping:
    """The :class:`JointMapping` that carries ``source`` joints onto ``target`` joints."""
    source, target = get_skeleton(source), get_skeleton(target)
    table = _table(source, target)
    index = np.full(target.n_joints, -1, dtype=np.intp)
    for target_name, source_name in table.items():
        index[target.index(target_name)] = source.index(source_name)
    return JointMapping(source, target, index)


def map_joints(
    positions: np.ndarray, states: np.ndarray, mapping: JointMapping
) -> tuple[np.ndarray, np.ndarray]:
    """Carry joint arrays from ``mapping.source`` to ``mapping.target``.

    Parameters
    ----------
    positions:
        ``(..., J_source, 3)`` metres, any frame.
    states:
        ``(..., J_source)`` uint8 tracking states.

    Returns
    -------
    positions, states:
        ``(..., J_target, 3)`` and ``(..., J_target)``; target joints the source lacks are NaN
        with state 0 (not tracked).
    """
    positions = np.asarray(positions, dtype=np.float64)
    states = np.asarray(states, dtype=np.uint8)
    n_source = mapping.source.n_joints
    if positions.shape[-2:] != (n_source, 3):
        raise ValueError(f"expected positions (..., {n_source}, 3), got {positions.shape}")
    if states.shape != positions.shape[:-1]:
        raise ValueError(f"expected states {positions.shape[:-1]}, got {states.shape}")
    have = mapping.source_index >= 0
    take = np.where(have, mapping.source_index, 0)
    out_positions = positions[..., take, :]
    out_states = states[..., take]
    out_positions[..., ~have, :] = np.nan
    out_states[..., ~have] = 0
    return out_positions, out_states
