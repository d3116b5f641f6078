"""Where each sensor's SDK puts its joints, placed on a motion-capture figure.

:class:`Body` holds a BVH figure in the world frame (metres, y up) with its landmark roles
(:mod:`.roles`); :func:`place_joints` returns every joint of a Kinect v2, Kinect v1 or
Azure Kinect skeleton on it.

Joints the figure shares with the sensor (shoulders, elbows, wrists, hips, knees, ankles)
are taken as they are. The others sit at offsets measured on the real recordings in
``../shared/data`` — NTU RGB+D for Kinect v2, Northwestern-UCLA for Kinect v1, the dual
Azure Kinect set — in a body frame (lateral from the hips or shoulders, left to right; up
along the torso or the neck; forward = up × lateral), scaled by stature / 1.72 m. Such a
point is either computed from two BVH joints of one rigid body (SpineBase from the hips) or
*attached* to one BVH joint — its offset in that joint's frame is the median over the clip,
so it moves rigidly with that bone — and the spine joints between them are interpolated.
Limb bones so keep exactly constant lengths; torso bones change as the spine bends. Hands,
hand tips and thumbs hang off the wrist along the hand (toward the finger joints where the
file has them, else along the forearm as the wrist's rotation carries it); a thumb the file
lacks goes 35° off the hand axis toward the side that faces forward when the arm hangs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.skeletons import KINECT_V2, SkeletonDefinition, joint_mapping, map_joints
from .roles import SIDES, BvhRoles

__all__ = ["PLACERS", "THUMB_ANGLE", "Body", "horizontal_unit", "place_joints", "unit"]

#: Angle (degrees) between the hand axis and a synthesised thumb (NTU Kinect v2: 32–38°).
THUMB_ANGLE = 35.0


def unit(v: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """``v`` ``(..., 3)`` scaled to length 1; zero vectors become ``fallback`` (or stay 0)."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    out = v / np.where(norm > 1e-12, norm, 1.0)
    if fallback is not None:
        out = np.where(norm > 1e-12, out, fallback)
    return out


def horizontal_unit(v: np.ndarray) -> np.ndarray:
    """``(T, 3)`` directions with y = 0, length 1; a degenerate frame takes the previous."""
    v = np.array(v, dtype=np.float64)
    v[..., 1] = 0.0
    out = unit(v)
    # a degenerate frame keeps the previous direction
    bad = np.flatnonzero(np.linalg.norm(out, axis=-1) < 0.5)
    for t in bad:
        out[t] = out[t - 1] if t > 0 else (0.0, 0.0, 1.0)
    return out


@dataclass(frozen=True)
class _Frame:
    """A body frame per frame: ``(F, 3)`` unit lateral (left → right), up and forward."""

    lateral: np.ndarray
    up: np.ndarray
    forward: np.ndarray

    @classmethod
    def from_axes(cls, lateral: np.ndarray, up: np.ndarray) -> _Frame:
        up = unit(up)
        lateral = unit(lateral - np.sum(lateral * up, axis=-1, keepdims=True) * up)
        return cls(lateral, up, np.cross(up, lateral))

    def point(self, origin: np.ndarray, offset: tuple[float, float, float],
              size: float) -> np.ndarray:
        """``origin + size * (lateral, up, forward) · offset``, ``(F, 3)``."""
        lateral, up, forward = (size * c for c in offset)
        return origin + lateral * self.lateral + up * self.up + forward * self.forward


class Body:
    """The BVH figure in the world frame, with the landmarks sensors need.

    Parameters
    ----------
    positions:
        ``(F, J, 3)`` BVH joint positions, metres, world frame (y up, floor at 0).
    rotations:
        ``(F, J, 3, 3)`` BVH joint rotations, joint frame → world frame.
    roles:
        Which BVH joint is which landmark.
    size:
        Stature / 1.72 m: scales the offsets measured on adults of about 1.72 m.
    """

    def __init__(self, positions: np.ndarray, rotations: np.ndarray, roles: BvhRoles,
                 size: float) -> None:
        self.positions = positions
        self.rotations = rotations
        self.roles = roles
        self.size = size
        left, right = roles.left, roles.right
        self.hip_mid = 0.5 * (self.at(left.hip) + self.at(right.hip))
        self.shoulder_mid = 0.5 * (self.at(left.shoulder) + self.at(right.shoulder))
        torso_up = unit(self.shoulder_mid - self.hip_mid, np.array([0.0, 1.0, 0.0]))
        # the pelvis's own up: the torso's, fixed in the pelvis joint's frame
        pelvis_up = self.attach_direction(roles.pelvis, torso_up)
        self.pelvis_frame = _Frame.from_axes(self.at(right.hip) - self.at(left.hip), pelvis_up)
        self.chest_frame = _Frame.from_axes(
            self.at(right.shoulder) - self.at(left.shoulder), torso_up)

    def at(self, joint: int) -> np.ndarray:
        """``(F, 3)`` metres: one BVH joint's track."""
        return self.positions[:, joint]

    def attach(self, joint: int, desired: np.ndarray) -> np.ndarray:
        """``(F, 3)``: the point fixed in ``joint``'s frame that best follows ``desired``.

        The offset in the joint's frame is the median over the clip, so the result moves
        rigidly with that bone.
        """
        rotation, origin = self.rotations[:, joint], self.positions[:, joint]
        local = np.einsum("fji,fj->fi", rotation, desired - origin)
        offset = np.median(local, axis=0)
        return origin + rotation @ offset

    def attach_direction(self, joint: int, desired: np.ndarray,
                         frames: np.ndarray | None = None) -> np.ndarray:
        """``(F, 3)`` unit direction fixed in ``joint``'s frame that best follows ``desired``
        (over ``frames``, all by default)."""
        rotation = self.rotations[:, joint]
        local = np.einsum("fji,fj->fi", rotation, desired)
        if frames is not None:
            local = local[frames]
        offset = unit(np.median(local, axis=0))
        return unit(rotation @ offset)

    # ----- landmarks ---------------------------------------------------------------------
    def neck_frame(self) -> _Frame:
        """Lateral from the shoulders, up from the shoulder midpoint to the BVH head joint."""
        up = unit(self.at(self.roles.head) - self.shoulder_mid, self.chest_frame.up)
        return _Frame.from_axes(self.chest_frame.lateral, up)

    def hand_direction(self, side: str) -> np.ndarray:
        """``(F, 3)`` unit: from the wrist toward the fingers."""
        limb = self.roles.side(side)
        wrist = self.at(limb.wrist)
        if limb.finger >= 0:
            return unit(self.at(limb.finger) - wrist)
        forearm = unit(wrist - self.at(limb.elbow))
        return self.attach_direction(limb.wrist, forearm)

    def thumb_direction(self, side: str, hand: np.ndarray) -> np.ndarray:
        """``(F, 3)`` unit: from the wrist toward the thumb tip."""
        limb = self.roles.side(side)
        wrist = self.at(limb.wrist)
        if limb.thumb_tip >= 0:
            return unit(self.at(limb.thumb_tip) - wrist)
        # With the arm hanging, palm to the thigh, the thumb points forward. Fix that side
        # of the hand in the wrist's frame on the frames where the forearm hangs most.
        forearm = unit(wrist - self.at(limb.elbow))
        hanging = -forearm[:, 1]
        frames = np.flatnonzero(hanging >= min(0.8, float(np.percentile(hanging, 90))))
        forward = self.chest_frame.forward
        side_desired = unit(forward - np.sum(forward * hand, axis=-1, keepdims=True) * hand)
        thumb_side = self.attach_direction(limb.wrist, side_desired, frames)
        thumb_side = unit(thumb_side - np.sum(thumb_side * hand, axis=-1, keepdims=True) * hand,
                           side_desired)
        angle = np.radians(THUMB_ANGLE)
        return unit(np.cos(angle) * hand + np.sin(angle) * thumb_side)

    def toe(self, side: str) -> np.ndarray:
        """``(F, 3)``: the toe base (ball of the foot), synthesised where the file has none."""
        limb = self.roles.side(side)
        if limb.toe >= 0:
            return self.at(limb.toe)
        ankle = self.at(limb.ankle)
        frame = self.pelvis_frame
        desired = unit(0.9 * frame.forward - 0.45 * np.array([0.0, 1.0, 0.0]))
        return ankle + 0.13 * self.size * self.attach_direction(limb.ankle, desired)

    def facing(self) -> np.ndarray:
        """``(F, 3)`` unit horizontal: up × (left → right of the hips and shoulders)."""
        left, right = self.roles.left, self.roles.right
        hips = horizontal_unit(self.at(right.hip) - self.at(left.hip))
        shoulders = horizontal_unit(self.at(right.shoulder) - self.at(left.shoulder))
        lateral = hips + shoulders
        return horizontal_unit(np.cross(np.array([0.0, 1.0, 0.0]), lateral))


# ----------------------------------------------------------------------------------------
# Placement per sensor. Offsets (lateral, up, forward) in metres for a 1.72 m adult, medians
# measured on ../shared/data in the body frame of the named parent; lateral is for the left
# side (mirrored for the right).

#: Kinect v2 (NTU RGB+D): SpineBase 0.6 cm below and 2.7 cm behind the hip-joint midpoint;
#: SpineShoulder 2 cm above and 1 cm behind the shoulder midpoint; SpineMid at 0.573 of
#: SpineBase → SpineShoulder; Head 17.6 cm beyond SpineShoulder along the neck, 2 cm
#: forward; Neck at 0.375 of SpineShoulder → Head.
_V2 = {
    "spine_base": (0.0, -0.006, -0.027),
    "spine_shoulder": (0.0, 0.02, -0.01),
    "spine_mid": 0.573,
    "head": (0.0, 0.176, 0.02),
    "neck": 0.375,
}
#: Kinect v1 (Northwestern-UCLA): HipCenter 6.4 cm above the hip midpoint; Spine at 0.17 of
#: HipCenter → ShoulderCenter; ShoulderCenter 10 cm above the shoulder midpoint; Head 16 cm
#: beyond it along the neck, 4.6 cm forward.
_V1 = {
    "hip_center": (0.0, 0.064, 0.0),
    "spine": 0.17,
    "shoulder_center": (0.0, 0.103, 0.006),
    "head": (0.0, 0.162, 0.046),
}
#: Azure Kinect (dual recordings): PELVIS at the hip midpoint; NECK 0.8 cm above and 3.8 cm
#: behind the shoulder midpoint; SPINE_NAVEL at 0.33 and SPINE_CHEST at 0.595 (+2.5 cm
#: forward) of PELVIS → NECK; CLAVICLE 3.5 cm beside and below NECK; HEAD 8.2 cm beyond NECK
#: along the neck; the face in the head frame. FOOT (18–19 cm beyond the ankle on the
#: sensor) is put at the toe base: any point farther along the rigid foot would go through
#: the floor when the heel lifts.
_AZURE = {
    "neck": (0.0, 0.008, -0.038),
    "spine_navel": 0.33,
    "spine_chest": 0.595,
    "spine_chest_forward": 0.025,
    "clavicle": (-0.035, -0.035, 0.0),
    "head": (0.0, 0.082, 0.0),
    "NOSE": (0.0, 0.073, 0.142),
    "EYE": (-0.022, 0.099, 0.103),
    "EAR": (-0.085, 0.063, -0.005),
}


def _typical(skeleton: SkeletonDefinition, joint: str) -> float:
    """Typical length (m, for a 1.72 m adult) of the bone ending at ``joint``."""
    return float(next(j[3] for j in skeleton.joints if j[0] == joint))


def _mirror(offset: tuple[float, float, float], side: str) -> tuple[float, float, float]:
    return offset if side == "left" else (-offset[0], offset[1], offset[2])


def _limbs(body: Body, names: dict[str, str], hand_lengths: tuple[float, float, float],
           foot_length: float | None) -> dict[str, np.ndarray]:
    """Arm and leg joints for both sides.

    ``names`` maps a role to the sensor's joint name with ``{side}`` in it;
    ``hand_lengths`` are the wrist→hand, hand→tip and wrist→thumb lengths (m) and
    ``foot_length`` the ankle→foot length (m) along the foot, None to put the foot joint at
    the toe base.
    """
    out: dict[str, np.ndarray] = {}
    size = body.size
    for side in SIDES:
        limb = body.roles.side(side)
        def name(role: str, side: str = side) -> str:
            return names[role].format(side=side.title(), SIDE=side.upper())

        for role in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"):
            out[name(role)] = body.at(getattr(limb, role))
        wrist, ankle = body.at(limb.wrist), body.at(limb.ankle)
        hand = body.hand_direction(side)
        thumb = body.thumb_direction(side, hand)
        to_hand, to_tip, to_thumb = (size * length for length in hand_lengths)
        out[name("hand")] = wrist + to_hand * hand
        if "hand_tip" in names:
            out[name("hand_tip")] = wrist + (to_hand + to_tip) * hand
            out[name("thumb")] = wrist + to_thumb * thumb
        toe = body.toe(side)
        if foot_length is None:
            out[name("foot")] = toe
        else:
            out[name("foot")] = ankle + size * foot_length * unit(toe - ankle)
    return out


def _place_kinect_v2(body: Body, skeleton: SkeletonDefinition) -> dict[str, np.ndarray]:
    roles, size = body.roles, body.size
    out = _limbs(body, {
        "shoulder": "Shoulder{side}", "elbow": "Elbow{side}", "wrist": "Wrist{side}",
        "hand": "Hand{side}", "hand_tip": "HandTip{side}", "thumb": "Thumb{side}",
        "hip": "Hip{side}", "knee": "Knee{side}", "ankle": "Ankle{side}", "foot": "Foot{side}",
    }, (_typical(skeleton, "HandLeft"), _typical(skeleton, "HandTipLeft"),
        _typical(skeleton, "ThumbLeft")), None)
    # from the hips themselves: cgspeed's hip joints turn a little against the pelvis joint
    base = body.pelvis_frame.point(body.hip_mid, _V2["spine_base"], size)
    shoulder = body.attach(roles.chest, body.chest_frame.point(
        body.shoulder_mid, _V2["spine_shoulder"], size))
    head = body.attach(roles.head, body.neck_frame().point(shoulder, _V2["head"], size))
    out["SpineBase"] = base
    out["SpineShoulder"] = shoulder
    out["SpineMid"] = base + _V2["spine_mid"] * (shoulder - base)
    out["Head"] = head
    out["Neck"] = shoulder + _V2["neck"] * (head - shoulder)
    return out


def _place_kinect_v1(body: Body, skeleton: SkeletonDefinition) -> dict[str, np.ndarray]:
    roles, size = body.roles, body.size
    out = _limbs(body, {
        "shoulder": "Shoulder{side}", "elbow": "Elbow{side}", "wrist": "Wrist{side}",
        "hand": "Hand{side}", "hip": "Hip{side}", "knee": "Knee{side}", "ankle": "Ankle{side}",
        "foot": "Foot{side}",
    }, (_typical(skeleton, "HandLeft"), 0.0, 0.0), _typical(skeleton, "FootLeft"))
    centre = body.pelvis_frame.point(body.hip_mid, _V1["hip_center"], size)
    shoulder = body.attach(roles.chest, body.chest_frame.point(
        body.shoulder_mid, _V1["shoulder_center"], size))
    out["HipCenter"] = centre
    out["ShoulderCenter"] = shoulder
    out["Spine"] = centre + _V1["spine"] * (shoulder - centre)
    out["Head"] = body.attach(roles.head, body.neck_frame().point(
        shoulder, _V1["head"], size))
    return out


def _place_azure(body: Body, skeleton: SkeletonDefinition) -> dict[str, np.ndarray]:
    roles, size = body.roles, body.size
    out = _limbs(body, {
        "shoulder": "SHOULDER_{SIDE}", "elbow": "ELBOW_{SIDE}", "wrist": "WRIST_{SIDE}",
        "hand": "HAND_{SIDE}", "hand_tip": "HANDTIP_{SIDE}", "thumb": "THUMB_{SIDE}",
        "hip": "HIP_{SIDE}", "knee": "KNEE_{SIDE}", "ankle": "ANKLE_{SIDE}",
        "foot": "FOOT_{SIDE}",
    }, (_typical(skeleton, "HAND_LEFT"), _typical(skeleton, "HANDTIP_LEFT"),
        _typical(skeleton, "THUMB_LEFT")), None)
    pelvis = body.hip_mid
    neck = body.attach(roles.chest, body.chest_frame.point(body.shoulder_mid, _AZURE["neck"],
                                                           size))
    out["PELVIS"] = pelvis
    out["NECK"] = neck
    out["SPINE_NAVEL"] = pelvis + _AZURE["spine_navel"] * (neck - pelvis)
    out["SPINE_CHEST"] = (pelvis + _AZURE["spine_chest"] * (neck - pelvis)
                          + size * _AZURE["spine_chest_forward"] * body.chest_frame.forward)
    for side in SIDES:
        out[f"CLAVICLE_{side.upper()}"] = body.attach(roles.chest, body.chest_frame.point(
            neck, _mirror(_AZURE["clavicle"], side), size))
    head_frame = body.neck_frame()
    head = body.attach(roles.head, head_frame.point(neck, _AZURE["head"], size))
    out["HEAD"] = head
    out["NOSE"] = body.attach(roles.head, head_frame.point(head, _AZURE["NOSE"], size))
    for side in SIDES:
        for part in ("EYE", "EAR"):
            out[f"{part}_{side.upper()}"] = body.attach(
                roles.head, head_frame.point(head, _mirror(_AZURE[part], side), size))
    return out


PLACERS = {
    "kinect_v2": _place_kinect_v2,
    "kinect_v1": _place_kinect_v1,
    "azure_kinect": _place_azure,
}


def place_joints(body: Body, skeleton: SkeletonDefinition) -> np.ndarray:
    """``(F, J, 3)`` metres: every joint of ``skeleton`` on the body."""
    placer = PLACERS.get(skeleton.name)
    if placer is None:  # another skeleton: through the Kinect v2 joints
        try:
            mapping = joint_mapping(KINECT_V2, skeleton)
        except InputError:
            raise InputError(
                f"cannot place {skeleton.title} joints on motion capture (supported: "
                f"{', '.join(PLACERS)}, or a skeleton Kinect v2 joints map onto)") from None
        v2 = place_joints(body, KINECT_V2)
        states = np.full(v2.shape[:-1], 2, dtype=np.uint8)
        return map_joints(v2, states, mapping)[0]
    placed = placer(body, skeleton)
    return np.stack([placed[n] for n in skeleton.joint_names], axis=1)
