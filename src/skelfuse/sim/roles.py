"""Which BVH joint plays which anatomical role (pelvis, chest, head; shoulder, elbow, wrist,
hip, knee, ankle, toe on each side).

Two known layouts are recognised by their joint names — CMU's cgspeed conversion and the
Bandai Namco Research Motion Dataset — and anything else is matched by name: each joint name
is split into words (``LeftUpLeg`` → ``Left Up Leg``, ``Shoulder_L`` → ``Shoulder L``,
``lhand`` → ``l hand``), the side comes from ``Left``/``Right``/``L``/``R`` words and the role
from case-insensitive synonyms (``upleg``/``thigh``/``upperleg``/``hip`` for the hip joint,
``leg``/``shin``/``knee`` for the knee, …). Where a name is ambiguous the hierarchy decides:
the knee is the ancestor of the ankle that carries a knee name or else the nearest ancestor
at a different place, and so on up each limb. So ``LeftShoulder`` is the clavicle in a
cgspeed file (its child ``LeftArm`` is the upper arm) and the upper arm in CMU's older
layout (whose clavicle is ``LeftCollar``).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .bvh import BvhMotion

__all__ = ["SIDES", "BvhRoles", "LimbRoles", "find_roles"]

logger = logging.getLogger(__name__)

SIDES = ("left", "right")

#: CMU Graphics Lab database, cgspeed's BVH conversion: role -> joint, ``{S}`` is Left/Right.
_CGSPEED = {
    "pelvis": "Hips",
    "head": "Head",
    "hip": "{S}UpLeg",
    "knee": "{S}Leg",
    "ankle": "{S}Foot",
    "toe": "{S}ToeBase",
    "shoulder": "{S}Arm",
    "elbow": "{S}ForeArm",
    "wrist": "{S}Hand",
    "thumb": "{s}Thumb",
}
#: Bandai Namco Research Motion Dataset; ``{s}`` is L/R.
_BANDAI = {
    "pelvis": "Hips",
    "head": "Head",
    "hip": "UpperLeg_{s}",
    "knee": "LowerLeg_{s}",
    "ankle": "Foot_{s}",
    "toe": "Toes_{s}",
    "shoulder": "UpperArm_{s}",
    "elbow": "LowerArm_{s}",
    "wrist": "Hand_{s}",
}
_LAYOUTS = {"cmu-cgspeed": _CGSPEED, "bandai-namco": _BANDAI}

_LIMB_ROLES = ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")


@dataclass(frozen=True)
class LimbRoles:
    """BVH joint indices of one side's limbs; -1 where the file has no such joint.

    ``finger`` is the first point beyond the wrist toward the fingers (not the thumb),
    ``finger_tip`` the farthest; ``thumb_tip`` the thumb point farthest from the wrist;
    ``toe`` the toe base (ball of the foot). All are at distinct places from the wrist or
    ankle, or -1.
    """

    hip: int
    knee: int
    ankle: int
    toe: int
    shoulder: int
    elbow: int
    wrist: int
    finger: int
    finger_tip: int
    thumb_tip: int


@dataclass(frozen=True)
class BvhRoles:
    """BVH joint indices of the anatomical landmarks used to place sensor joints.

    Attributes
    ----------
    layout:
        ``"cmu-cgspeed"``, ``"bandai-namco"`` or ``"generic"`` (matched by name).
    pelvis:
        The pelvis joint (the common ancestor of the hips).
    chest:
        The common ancestor of the two shoulders.
    head:
        The head joint, or the highest point of the neck where the file has no head joint.
    spine:
        Joints from the pelvis to ``head`` inclusive, root first.
    left, right:
        The limbs, by the person's own side.
    """

    layout: str
    pelvis: int
    chest: int
    head: int
    spine: tuple[int, ...]
    left: LimbRoles
    right: LimbRoles

    def side(self, side: str) -> LimbRoles:
        return self.left if side == "left" else self.right


# ----------------------------------------------------------------------------------------
# Name analysis

_WORD = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+")
_PREFIX_WORDS = {"mixamorig", "bip", "biped", "joint", "jnt", "def", "bone", "character", "j"}
_ROLE_RULES: tuple[tuple[str, tuple[str, ...], tuple[str, ...]], ...] = (
    # role, core words it equals, core substrings it contains (checked in this order)
    ("none", ("hipjoint",), ("end", "site", "nub", "twist", "roll")),
    ("thumb", (), ("thumb",)),
    ("finger", (), ("index", "middle", "ring", "pinky", "finger", "handtip")),
    ("top", ("headtop", "top"), ()),
    ("toe", ("ball",), ("toe",)),
    ("wrist", (), ("hand", "wrist")),
    ("elbow", (), ("forearm", "lowerarm", "loarm", "elbow")),
    ("shoulder", ("arm", "uparm", "shldr", "humerus"), ("upperarm",)),
    ("shoulder_or_clavicle", (), ("shoulder",)),
    ("clavicle", (), ("clavicle", "collar", "clav")),
    ("hip", ("hip",), ("upleg", "thigh", "upperleg")),
    ("knee", ("leg",), ("shin", "lowerleg", "loleg", "knee", "calf")),
    ("ankle", (), ("foot", "ankle")),
    ("pelvis", ("hips", "hip", "pelvis"), ()),
    ("root", ("root",), ()),
    ("neck", (), ("neck",)),
    ("head", ("head",), ()),
    ("spine", (), ("spine", "chest", "back", "abdomen", "torso", "waist")),
)
_SIDED_ROLES = {"thumb", "finger", "toe", "wrist", "elbow", "shoulder", "shoulder_or_clavicle",
                "clavicle", "hip", "knee", "ankle"}
_SIDE_WORD = {"left": "left", "l": "left", "right": "right", "r": "right"}


def _role_of_core(core: str) -> str | None:
    for role, equals, contains in _ROLE_RULES:
        if core in equals or any(part in core for part in contains):
            return None if role == "none" else role
    return None


def name_role(name: str) -> tuple[str | None, str]:
    """``(role, side)`` of a joint name by its words; side is left/right/centre.

    >>> name_role("LeftUpLeg"), name_role("Shoulder_L"), name_role("lhand")
    (('hip', 'left'), ('shoulder_or_clavicle', 'left'), ('wrist', 'left'))
    """
    words = [w.lower() for w in _WORD.findall(name.split(":")[-1])]
    words = [w for w in words if not w.isdigit()]
    while len(words) > 1 and words[0] in _PREFIX_WORDS:
        words = words[1:]
    side = "centre"
    core_words = []
    for word in words:
        if word in _SIDE_WORD and side == "centre":
            side = _SIDE_WORD[word]
        else:
            core_words.append(word)
    core = "".join(core_words)
    role = _role_of_core(core)
    if side == "centre" and core[:1] in ("l", "r") and (role is None or role in _SIDED_ROLES):
        # "lhand", "rShldr" as one word: a side letter glued to a limb word
        glued = _role_of_core(core[1:])
        if glued in _SIDED_ROLES:
            return glued, "left" if core[0] == "l" else "right"
    if side == "centre" and role in ("hip",):
        role = "pelvis"  # a "Hip" with no side is the pelvis (Poser, DAZ)
    if side != "centre" and role not in _SIDED_ROLES:
        role = None
    if side == "centre" and role in _SIDED_ROLES:
        role = None
    return role, side


# ----------------------------------------------------------------------------------------
# Structure


class _Tree:
    def __init__(self, bvh: BvhMotion, positions: np.ndarray) -> None:
        self.bvh = bvh
        self.parents = bvh.parents
        depth = np.zeros(bvh.n_joints, dtype=np.intp)
        for joint, parent in enumerate(bvh.parents):
            depth[joint] = 0 if parent < 0 else depth[parent] + 1
        self.depth = depth
        # median distances on a sample of frames decide which joints sit at one place
        sample = positions[:: max(1, len(positions) // 50)]
        self.sample = sample
        span = np.ptp(sample.reshape(-1, 3), axis=0).max() if sample.size else 0.0
        self.eps = 1e-3 * max(float(span), 1e-9)

    def distance(self, a: int, b: int) -> float:
        return float(np.median(np.linalg.norm(self.sample[:, a] - self.sample[:, b], axis=-1)))

    def ancestors(self, joint: int) -> list[int]:
        """Strict ancestors, nearest first."""
        out = []
        parent = self.parents[joint]
        while parent >= 0:
            out.append(int(parent))
            parent = self.parents[parent]
        return out

    def descendants(self, joint: int) -> list[int]:
        """Strict descendants in file order."""
        out: list[int] = []
        stack = list(self.bvh.children[joint])
        while stack:
            child = stack.pop(0)
            out.append(child)
            stack[0:0] = self.bvh.children[child]
        return out

    def centre_chain(self, joint: int, sides: list[str]) -> list[int]:
        """Descendants of ``joint`` reached through centre (unsided) joints only."""
        out: list[int] = []
        stack = [c for c in self.bvh.children[joint] if sides[c] == "centre"]
        while stack:
            child = stack.pop(0)
            out.append(child)
            stack.extend(c for c in self.bvh.children[child] if sides[c] == "centre")
        return out

    def nearest_distinct_ancestor(self, joint: int) -> int:
        for ancestor in self.ancestors(joint):
            if self.distance(ancestor, joint) > self.eps:
                return ancestor
        return -1

    def common_ancestor(self, a: int, b: int) -> int:
        above_a = [a, *self.ancestors(a)]
        for joint in [b, *self.ancestors(b)]:
            if joint in above_a:
                return joint
        return -1

    def topmost(self, joints: list[int]) -> int:
        return min(joints, key=lambda j: (self.depth[j], j)) if joints else -1


def _from_layout(bvh: BvhMotion, table: dict[str, str]) -> dict[str, int]:
    out = {}
    for role, pattern in table.items():
        if "{" not in pattern:
            out[role] = bvh.joint_names.index(pattern)
            continue
        for side in SIDES:
            name = pattern.format(S=side.title(), s=side[0].upper())
            out[f"{side}.{role}"] = bvh.joint_names.index(name)
    return out


def _match_layout(bvh: BvhMotion) -> tuple[str, dict[str, int]] | None:
    """The known layout whose every landmark name the file has, with the joint indices."""
    for layout, table in _LAYOUTS.items():
        try:
            return layout, _from_layout(bvh, table)
        except ValueError:
            continue
    return None


def find_roles(bvh: BvhMotion, positions: np.ndarray) -> BvhRoles:
    """Find the landmark joints of ``bvh``.

    Parameters
    ----------
    bvh:
        The parsed file.
    positions:
        ``(F, J, 3)`` its forward kinematics (file frame and units), used to tell joints at
        one place (zero-length links such as cgspeed's ``LHipJoint``) from real bones.

    Raises
    ------
    InputError
        Listing the landmarks that could not be found (hips, legs, arms, head).
    """
    tree = _Tree(bvh, positions)
    roles: list[str | None] = []
    sides: list[str] = []
    for joint, name in enumerate(bvh.joint_names):
        if bvh.end_site[joint]:  # an End Site is on its parent's side and has no role
            role, side = None, sides[bvh.parents[joint]]
        else:
            role, side = name_role(name)
        roles.append(role)
        sides.append(side)

    known = _match_layout(bvh)
    layout = known[0] if known else "generic"
    table = known[1] if known else {}
    finder = _LimbFinder(tree, roles, sides, table)
    limbs = {side: {**finder.leg(side), **finder.arm(side)} for side in SIDES}
    missing = [f"{side} {role}" for side in SIDES for role in _LIMB_ROLES
               if limbs[side][role] < 0]

    if not missing:
        for side in SIDES:
            _hand_and_foot(tree, limbs[side], roles, table, side)
    pelvis = chest = head = -1
    if not any(m.endswith(("hip", "knee", "ankle")) for m in missing):
        pelvis = tree.common_ancestor(limbs["left"]["hip"], limbs["right"]["hip"])
        if pelvis < 0:
            missing.append("hips (a joint both legs hang from)")
    if not any(m.endswith(("shoulder", "elbow", "wrist")) for m in missing):
        chest = tree.common_ancestor(limbs["left"]["shoulder"], limbs["right"]["shoulder"])
        if chest < 0:
            missing.append("chest (a joint both arms hang from)")
    if chest >= 0:
        neck_chain = tree.centre_chain(chest, sides)
        head = table.get("head", tree.topmost([j for j in neck_chain if roles[j] == "head"]))
        if head < 0:  # no head joint: the centre point farthest up the neck
            far = [j for j in neck_chain if tree.distance(j, chest) > tree.eps]
            head = max(far, key=lambda j: tree.distance(j, chest)) if far else -1
        if head < 0:
            missing.append("head or neck")
    if missing:
        shown = ", ".join(n for n, e in zip(bvh.joint_names, bvh.end_site, strict=True)
                          if not e)
        if len(shown) > 300:
            shown = shown[:300] + "…"
        raise InputError(
            f"cannot map this BVH skeleton onto Kinect joints: found no {', '.join(missing)} "
            f"(joints: {shown})", bvh.path)
    if pelvis not in tree.ancestors(chest):
        raise InputError("cannot map this BVH skeleton: the arms do not hang from a joint "
                         "above the pelvis", bvh.path)
    spine = tuple(reversed([head, *tree.ancestors(head)]))
    spine = spine[spine.index(pelvis):]
    result = BvhRoles(
        layout=layout, pelvis=pelvis, chest=chest, head=head, spine=spine,
        left=LimbRoles(**limbs["left"]), right=LimbRoles(**limbs["right"]),
    )
    logger.debug("%s: %s layout; roles %s", bvh.path, layout, _describe(bvh, result))
    return result


class _LimbFinder:
    """Each limb from its end up: by name where a joint has the role's name, else by place."""

    def __init__(self, tree: _Tree, roles: list[str | None], sides: list[str],
                 table: dict[str, int]) -> None:
        self.tree, self.roles, self.sides, self.table = tree, roles, sides, table

    def named(self, role: str, side: str, among: list[int] | None = None) -> list[int]:
        joints = range(len(self.roles)) if among is None else among
        return [j for j in joints if self.roles[j] == role and self.sides[j] == side]

    def pick(self, side: str, role: str, among: list[int] | None = None) -> int:
        """The known layout's joint, else the topmost joint named for ``role``, else -1."""
        return self.table.get(f"{side}.{role}", self.tree.topmost(self.named(role, side, among)))

    def leg(self, side: str) -> dict[str, int]:
        tree = self.tree
        hip = knee = -1
        ankle = self.pick(side, "ankle")
        if ankle >= 0:
            knee = self.pick(side, "knee", tree.ancestors(ankle))
            if knee < 0:
                knee = tree.nearest_distinct_ancestor(ankle)
        if knee >= 0:
            hip = self.pick(side, "hip", tree.ancestors(knee))
            if hip < 0:
                hip = tree.nearest_distinct_ancestor(knee)
        return {"hip": hip, "knee": knee, "ankle": ankle}

    def arm(self, side: str) -> dict[str, int]:
        tree = self.tree
        shoulder = elbow = -1
        wrist = self.pick(side, "wrist")
        if wrist >= 0:
            elbow = self.pick(side, "elbow", tree.ancestors(wrist))
            if elbow < 0:
                elbow = tree.nearest_distinct_ancestor(wrist)
        if elbow >= 0:
            above = tree.ancestors(elbow)
            shoulder = self.pick(side, "shoulder", above)
            if shoulder < 0:  # a "Shoulder" nearest the elbow: the upper arm, not the collar
                candidates = self.named("shoulder_or_clavicle", side, above)
                shoulder = candidates[0] if candidates else -1
            if shoulder < 0 or tree.distance(shoulder, elbow) <= tree.eps:
                shoulder = tree.nearest_distinct_ancestor(elbow)
        return {"shoulder": shoulder, "elbow": elbow, "wrist": wrist}


def _hand_and_foot(tree: _Tree, found: dict[str, int], roles: list[str | None],
                   table: dict[str, str], side: str) -> None:
    """Add toe, finger, finger_tip and thumb_tip (each -1 when absent or degenerate)."""
    ankle, wrist = found["ankle"], found["wrist"]
    below_ankle = tree.descendants(ankle)
    toe = table.get(f"{side}.toe", tree.topmost([j for j in below_ankle if roles[j] == "toe"]))
    if toe < 0 or tree.distance(toe, ankle) <= tree.eps:
        distinct = [j for j in below_ankle if tree.distance(j, ankle) > tree.eps]
        toe = tree.topmost(distinct)
    found["toe"] = toe

    below_wrist = tree.descendants(wrist)
    thumb_root = table.get(f"{side}.thumb",
                           tree.topmost([j for j in below_wrist if roles[j] == "thumb"]))
    thumb = {thumb_root, *tree.descendants(thumb_root)} if thumb_root >= 0 else set()
    thumb_points = [j for j in thumb if tree.distance(j, wrist) > tree.eps]
    found["thumb_tip"] = (max(thumb_points, key=lambda j: tree.distance(j, wrist))
                          if thumb_points else -1)
    fingers = [j for j in below_wrist
               if j not in thumb and tree.distance(j, wrist) > tree.eps]
    found["finger"] = (min(fingers, key=lambda j: (tree.depth[j], tree.distance(j, wrist)))
                       if fingers else -1)
    found["finger_tip"] = (max(fingers, key=lambda j: tree.distance(j, wrist))
                           if fingers else -1)


def _describe(bvh: BvhMotion, roles: BvhRoles) -> str:
    def name(j: int) -> str:
        return bvh.joint_names[j] if j >= 0 else "-"

    parts = [f"pelvis={name(roles.pelvis)}", f"chest={name(roles.chest)}",
             f"head={name(roles.head)}"]
    for side in SIDES:
        limb = roles.side(side)
        parts += [f"{side}.{k}={name(v)}" for k, v in vars(limb).items()]
    return ", ".join(parts)
