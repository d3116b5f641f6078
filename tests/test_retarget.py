"""Motion capture onto sensor skeletons (``skelfuse.sim.retarget``, ``skelfuse.sim.roles``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import SHARED_DATA, shared
from skelfuse.errors import InputError
from skelfuse.model.skeletons import (
    AZURE_KINECT,
    KINECT_V1,
    KINECT_V2,
    SkeletonDefinition,
    get_skeleton,
)
from skelfuse.sim.bvh import forward_kinematics, parse_bvh, read_bvh
from skelfuse.sim.retarget import MotionClip, load_motion, retarget, shipped_clips
from skelfuse.sim.roles import find_roles, name_role

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

SKELETONS = ("kinect_v2", "kinect_v1", "azure_kinect")

# ----------------------------------------------------------------------------------------
# A synthetic walker: metres, y up, facing +z, its left at +x, 120 fps.

#: key -> (parent key, offset in metres); the right side mirrors the left.
_BODY = {
    "pelvis": (None, (0.0, 0.0, 0.0)),
    "spine1": ("pelvis", (0.0, 0.10, -0.01)),
    "spine2": ("spine1", (0.0, 0.15, 0.0)),
    "neck": ("spine2", (0.0, 0.22, 0.0)),
    "head": ("neck", (0.0, 0.10, 0.01)),
    "clav_L": ("spine2", (0.03, 0.17, 0.0)),
    "shoulder_L": ("clav_L", (0.15, 0.02, 0.0)),
    "elbow_L": ("shoulder_L", (0.0, -0.28, 0.0)),
    "wrist_L": ("elbow_L", (0.0, -0.25, 0.0)),
    "hip_L": ("pelvis", (0.09, -0.05, 0.0)),
    "knee_L": ("hip_L", (0.0, -0.42, 0.0)),
    "ankle_L": ("knee_L", (0.0, -0.40, 0.0)),
    "toe_L": ("ankle_L", (0.0, -0.05, 0.13)),
}
_END_SITES = {"head": (0.0, 0.18, 0.0), "wrist_L": (0.0, -0.08, 0.0), "toe_L": (0.0, 0.0, 0.05)}

#: Naming styles: key -> joint name ({S}: Left/Right, {s}: L/R, {l}: l/r).
STYLES = {
    "cgspeed": {"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "neck": "Neck",
                "head": "Head", "clav": "{S}Shoulder", "shoulder": "{S}Arm",
                "elbow": "{S}ForeArm", "wrist": "{S}Hand", "hip": "{S}UpLeg",
                "knee": "{S}Leg", "ankle": "{S}Foot", "toe": "{S}ToeBase"},
    "mixamo": {"pelvis": "mixamorig:Hips", "spine1": "mixamorig:Spine",
               "spine2": "mixamorig:Spine2", "neck": "mixamorig:Neck",
               "head": "mixamorig:Head", "clav": "mixamorig:{S}Shoulder",
               "shoulder": "mixamorig:{S}Arm", "elbow": "mixamorig:{S}ForeArm",
               "wrist": "mixamorig:{S}Hand", "hip": "mixamorig:{S}UpLeg",
               "knee": "mixamorig:{S}Leg", "ankle": "mixamorig:{S}Foot",
               "toe": "mixamorig:{S}ToeBase"},
    "unreal": {"pelvis": "pelvis", "spine1": "spine_01", "spine2": "spine_02",
               "neck": "neck_01", "head": "head", "clav": "clavicle_{l}",
               "shoulder": "upperarm_{l}", "elbow": "lowerarm_{l}", "wrist": "hand_{l}",
               "hip": "thigh_{l}", "knee": "calf_{l}", "ankle": "foot_{l}", "toe": "ball_{l}"},
    "poser": {"pelvis": "hip", "spine1": "abdomen", "spine2": "chest", "neck": "neck",
              "head": "head", "clav": "{l}Collar", "shoulder": "{l}Shldr",
              "elbow": "{l}ForeArm", "wrist": "{l}Hand", "hip": "{l}Thigh", "knee": "{l}Shin",
              "ankle": "{l}Foot", "toe": "{l}Toe"},
    "cmu-asf": {"pelvis": "Hips", "spine1": "lowerback", "spine2": "Chest2",
                "neck": "Neck", "head": "Head", "clav": "{S}Collar",
                "shoulder": "{S}Shoulder", "elbow": "{S}Elbow", "wrist": "{S}Wrist",
                "hip": "{S}Hip", "knee": "{S}Knee", "ankle": "{S}Ankle", "toe": "{S}Toe"},
    "bandai": {"pelvis": "Hips", "spine1": "Spine", "spine2": "Chest", "neck": "Neck",
               "head": "Head", "clav": "Shoulder_{s}", "shoulder": "UpperArm_{s}",
               "elbow": "LowerArm_{s}", "wrist": "Hand_{s}", "hip": "UpperLeg_{s}",
               "knee": "LowerLeg_{s}", "ankle": "Foot_{s}", "toe": "Toes_{s}"},
    "kinect": {"pelvis": "SpineBase", "spine1": "SpineMid", "spine2": "Chest",
               "neck": "SpineShoulder", "head": "Head", "clav": "Clavicle{S}",
               "shoulder": "Shoulder{S}", "elbow": "Elbow{S}", "wrist": "Wrist{S}",
               "hip": "Hip{S}", "knee": "Knee{S}", "ankle": "Ankle{S}", "toe": "Foot{S}"},
}


def _keys() -> list[tuple[str, str | None, tuple[float, float, float]]]:
    """Joints in depth-first order with both sides: (key, parent key, offset)."""
    children: dict[str | None, list[str]] = {}
    table = {}
    for key, (parent, offset) in _BODY.items():
        for side, sign in (("L", 1.0), ("R", -1.0)):
            if not key.endswith("_L") and side == "R":
                continue
            k = key.replace("_L", f"_{side}")
            p = parent.replace("_L", f"_{side}") if parent else None
            table[k] = (p, (sign * offset[0], offset[1], offset[2]))
            children.setdefault(p, []).append(k)
    out = []
    stack = [children[None][0]]
    while stack:
        key = stack.pop(0)
        out.append((key, *table[key]))
        stack[0:0] = children.get(key, [])
    return out


def walker_bvh(style: str = "cgspeed", unit: float = 1.0, z_up: bool = False,
               yaw: float = 0.0, frames: int = 240, frame_time: float = 1 / 120,
               head: bool = True, toes: bool = True, hand_ends: bool = True) -> str:
    """BVH text of the walker (``unit``: metres per file unit; ``yaw`` about +y, degrees).

    ``head=False`` ends the neck in an End Site; ``toes=False`` drops the toe joints (the
    ankles end in zero-length End Sites); ``hand_ends=False`` gives the wrists zero-length
    End Sites.
    """
    names = STYLES[style]

    def name(key: str) -> str:
        role, _, side = key.partition("_")
        side_names = {"S": {"L": "Left", "R": "Right"}, "s": {"L": "L", "R": "R"},
                      "l": {"L": "l", "R": "r"}}
        return names[role].format(**{k: v.get(side, "") for k, v in side_names.items()})

    keys = _keys()
    if not head:
        keys = [k for k in keys if k[0] != "head"]
    if not toes:
        keys = [k for k in keys if not k[0].startswith("toe")]
    depth = {None: -1}
    lines = ["HIERARCHY"]
    open_depths: list[int] = []
    if z_up:
        lines += ["ROOT World", "{", "OFFSET 0 0 0", "CHANNELS 1 Xrotation"]
        open_depths.append(0)
        depth[None] = 0
    for key, parent, offset in keys:
        d = depth[parent] + 1
        depth[key] = d
        while open_depths and open_depths[-1] >= d:
            open_depths.pop()
            lines.append("}")
        kind = "ROOT" if d == 0 else "JOINT"
        lines += [f"{kind} {name(key)}", "{",
                  "OFFSET " + " ".join(f"{v / unit:.9g}" for v in offset)]
        lines.append("CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
                     if parent is None else "CHANNELS 3 Zrotation Xrotation Yrotation")
        end = _END_SITES.get(key.replace("_R", "_L"))
        if key == "neck" and not head:
            end = (0.0, 0.20, 0.0)
        if (key.startswith("ankle") and not toes) or (key.startswith("wrist") and not hand_ends):
            end = (0.0, 0.0, 0.0)
        if end is not None:
            sign = -1.0 if key.endswith("_R") else 1.0
            lines += ["End Site", "{", "OFFSET " + " ".join(
                f"{v / unit:.9g}" for v in (sign * end[0], end[1], end[2])), "}"]
        open_depths.append(d)
    lines += ["}"] * len(open_depths)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {frame_time:.12g}"]

    t = np.arange(frames) * frame_time
    phase = 2 * np.pi * 0.9 * t
    heading = np.radians(yaw)
    forward = np.array([np.sin(heading), 0.0, np.cos(heading)])
    root = np.array([0.0, 0.95, 0.0]) + 1.2 * t[:, None] * forward
    root[:, 1] += 0.02 * np.sin(2 * phase)
    angles = {  # (Z, X, Y) degrees per key
        "pelvis": (2 * np.sin(phase), 3 + 0 * t, yaw + 4 * np.sin(phase)),
        "spine1": (0 * t, 2 * np.sin(2 * phase), -3 * np.sin(phase)),
        "neck": (0 * t, 5 * np.sin(phase), 0 * t),
        "shoulder_L": (-4 + 0 * t, 20 * np.sin(phase), 0 * t),
        "shoulder_R": (4 + 0 * t, -20 * np.sin(phase), 0 * t),
        "elbow_L": (0 * t, -20 - 10 * np.sin(phase), 0 * t),
        "elbow_R": (0 * t, -20 + 10 * np.sin(phase), 0 * t),
        "wrist_L": (10 * np.sin(phase), 0 * t, 0 * t),
        "hip_L": (0 * t, -25 * np.sin(phase), 0 * t),
        "hip_R": (0 * t, 25 * np.sin(phase), 0 * t),
        "knee_L": (0 * t, 30 * (1 - np.cos(phase)) / 2, 0 * t),
        "knee_R": (0 * t, 30 * (1 + np.cos(phase)) / 2, 0 * t),
        "ankle_L": (0 * t, -10 * np.sin(phase), 0 * t),
    }
    for k in range(frames):
        row = [f"{v:.9g}" for v in (90.0,)] if z_up else []
        for key, parent, _ in keys:
            if parent is None:
                row += [f"{v / unit:.9g}" for v in root[k]]
            z, x, y = angles.get(key, (0 * t, 0 * t, 0 * t))
            row += [f"{z[k]:.9g}", f"{x[k]:.9g}", f"{y[k]:.9g}"]
        lines.append(" ".join(row))
    return "\n".join(lines) + "\n"


def walker(tmp_path: Path, *args, skeleton: str | SkeletonDefinition = "kinect_v2",
           rate: float | None = 30.0, **kwargs) -> MotionClip:
    path = tmp_path / "walker.bvh"
    path.write_text(walker_bvh(*args, **kwargs))
    return load_motion(path, skeleton, rate)


# ----------------------------------------------------------------------------------------
# Roles and names


@pytest.mark.parametrize(
    ("name", "role", "side"),
    [
        ("LeftUpLeg", "hip", "left"), ("RightLeg", "knee", "right"),
        ("LeftFoot", "ankle", "left"), ("LeftToeBase", "toe", "left"),
        ("LHipJoint", None, "left"), ("Hips", "pelvis", "centre"), ("hip", "pelvis", "centre"),
        ("LeftHip", "hip", "left"), ("HipRight", "hip", "right"),
        ("Shoulder_L", "shoulder_or_clavicle", "left"), ("UpperArm_R", "shoulder", "right"),
        ("LowerArm_L", "elbow", "left"), ("LeftForeArm", "elbow", "left"),
        ("lhand", "wrist", "left"), ("RightWrist", "wrist", "right"),
        ("LeftHandIndex1", "finger", "left"), ("RThumb", "thumb", "right"),
        ("thigh_l", "hip", "left"), ("calf_r", "knee", "right"), ("ball_l", "toe", "left"),
        ("clavicle_r", "clavicle", "right"), ("LeftCollar", "clavicle", "left"),
        ("Bip01 L Thigh", "hip", "left"), ("lShldr", "shoulder", "left"),
        ("mixamorig:RightArm", "shoulder", "right"), ("Neck1", "neck", "centre"),
        ("lowerneck", "neck", "centre"), ("LowerBack", "spine", "centre"),
        ("Chest2", "spine", "centre"), ("joint_Root", "root", "centre"),
        ("HEAD", "head", "centre"), ("LeftForeArmRoll", None, "left"),
    ],
)
def test_joint_names_give_role_and_side(name, role, side):
    assert name_role(name) == (role, side)


@pytest.mark.parametrize("style", list(STYLES))
def test_every_naming_style_maps_onto_the_same_joints(style):
    motion = parse_bvh(walker_bvh(style))
    roles = find_roles(motion, forward_kinematics(motion))
    names = STYLES[style]

    def named(joint: int) -> str:
        return motion.joint_names[joint]

    assert named(roles.pelvis) == names["pelvis"]
    assert named(roles.chest) == names["spine2"]
    assert named(roles.head) == names["head"]
    for side, S, s, lower in (("left", "Left", "L", "l"), ("right", "Right", "R", "r")):
        limb = roles.side(side)
        for role in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle", "toe"):
            expected = names[role].format(S=S, s=s, l=lower)
            assert named(getattr(limb, role)) == expected, (side, role)


def test_known_layouts_are_recognised():
    motion = parse_bvh(walker_bvh("bandai"))
    assert find_roles(motion, forward_kinematics(motion)).layout == "bandai-namco"
    motion = parse_bvh(walker_bvh("unreal"))
    assert find_roles(motion, forward_kinematics(motion)).layout == "generic"


def test_a_skeleton_without_arms_or_legs_is_refused_with_what_is_missing():
    text = walker_bvh("cgspeed")
    no_legs = text.replace("UpLeg", "Thing").replace("LeftLeg", "LeftX").replace(
        "RightLeg", "RightX").replace("LeftFoot", "LeftY").replace("RightFoot", "RightY")
    # without names the structure still finds knees above ankles; without ankles, nothing
    with pytest.raises(InputError, match="cannot map.*no left hip, left knee, left ankle"):
        retarget(parse_bvh(no_legs, "nolegs.bvh"))
    no_arms = text.replace("Hand", "Paw")
    with pytest.raises(InputError, match=r"nolegs.bvh: cannot map.*right wrist.*joints: Hips"):
        retarget(parse_bvh(no_arms, "nolegs.bvh"))


def test_overflowing_positions_are_refused():
    text = walker_bvh("cgspeed", frames=3)
    lines = text.splitlines()
    lines[-1] = "1e308 " + " ".join(lines[-1].split()[1:])
    big = "\n".join(lines).replace("OFFSET 0 0.1 -0.01", "OFFSET 1e308 0.1 -0.01") + "\n"
    with pytest.raises(InputError, match="overflow"):
        load_motion_text(big)


def test_a_spine_alone_is_refused():
    text = ("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n"
            "JOINT Head\n{\nOFFSET 0 50 0\nCHANNELS 1 Xrotation\nEnd Site\n{\nOFFSET 0 10 0\n"
            "}\n}\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n0 90 0 0\n0 90 0 5\n")
    with pytest.raises(InputError, match="found no left hip.*left wrist"):
        load_motion_text(text)


def load_motion_text(text: str, skeleton: str = "kinect_v2") -> MotionClip:
    return retarget(parse_bvh(text, "test.bvh"), skeleton)


# ----------------------------------------------------------------------------------------
# World frame, units, placement


def test_the_walker_comes_out_in_metres_on_the_floor_facing_its_walk(tmp_path):
    clip = walker(tmp_path)
    assert clip.metadata["unit"] == "m" and clip.metadata["up_axis"] == "+y"
    assert clip.timestamps[0] == 0 and np.allclose(np.diff(clip.timestamps), 1 / 30)
    assert clip.positions.shape == (clip.n_frames, 25, 3)
    # the floor is at the lowest foot point (a toe base or its End Site)
    assert 0.0 <= clip.joint("FootLeft")[:, 1].min() < 0.03
    assert np.percentile(clip.joint("SpineBase")[:, 1], 90) == pytest.approx(0.93, abs=0.03)
    # left is +x for a person facing +z
    assert np.all(clip.joint("ShoulderLeft")[:, 0] > clip.joint("ShoulderRight")[:, 0])
    np.testing.assert_allclose(clip.facing, np.tile([0, 0, 1.0], (clip.n_frames, 1)),
                               atol=0.05)
    np.testing.assert_allclose(np.linalg.norm(clip.facing, axis=-1), 1.0)
    assert np.all(clip.facing[:, 1] == 0)


def test_shared_joints_sit_exactly_on_the_bvh_joints(tmp_path):
    text = walker_bvh("cgspeed")
    motion = parse_bvh(text)
    positions = forward_kinematics(motion)
    floor = np.percentile(positions[:, [motion.index(n) for n in motion.joint_names
                                        if "Toe" in n or "Foot" in n], 1].min(axis=1), 1)
    clip = retarget(motion, rate=None)
    for kinect, bvh in [("KneeLeft", "LeftLeg"), ("AnkleRight", "RightFoot"),
                        ("HipLeft", "LeftUpLeg"), ("ShoulderRight", "RightArm"),
                        ("ElbowLeft", "LeftForeArm"), ("WristRight", "RightHand"),
                        ("FootLeft", "LeftToeBase")]:
        expected = positions[:, motion.index(bvh)] - [0, floor, 0]
        np.testing.assert_allclose(clip.joint(kinect), expected, atol=1e-9, err_msg=kinect)


@pytest.mark.parametrize(("unit", "name"), [(0.01, "cm"), (0.001, "mm"), (0.0254, "inch"),
                                            (0.0254 / 0.45, "cgspeed")])
def test_units_are_detected_and_give_the_same_metres(tmp_path, unit, name):
    metres = walker(tmp_path)
    other = walker(tmp_path, unit=unit)
    assert other.metadata["unit"] == name
    assert other.metadata["scale"] == pytest.approx(unit)
    np.testing.assert_allclose(other.positions, metres.positions, atol=1e-6)


def test_an_odd_unit_is_scaled_to_put_the_hips_at_095_m(tmp_path):
    metres = walker(tmp_path)
    standing_hips = metres.metadata["stature"] * 0.53  # thigh + shank + ankle height, m
    clip = walker(tmp_path, unit=0.1)  # decimetres: no candidate gives a human stature
    assert clip.metadata["unit"] == "fitted"
    assert clip.metadata["scale"] == pytest.approx(0.95 / (standing_hips / 0.1))
    np.testing.assert_allclose(clip.positions, metres.positions * 0.95 / standing_hips,
                               atol=1e-6)


def test_a_z_up_file_is_turned_y_up(tmp_path):
    y_up = walker(tmp_path)
    z_up = walker(tmp_path, z_up=True)
    assert z_up.metadata["up_axis"] == "+z"
    np.testing.assert_allclose(z_up.positions, y_up.positions, atol=1e-6)


def test_facing_turns_with_the_person(tmp_path):
    clip = walker(tmp_path, yaw=90.0)
    np.testing.assert_allclose(clip.facing, np.tile([1.0, 0, 0], (clip.n_frames, 1)),
                               atol=0.05)
    step = np.diff(clip.joint("SpineBase")[:, [0, 2]], axis=0).sum(axis=0)
    assert step[0] > 0 and abs(step[1]) < 0.05 * step[0]


def test_joints_the_bvh_lacks_are_synthesised_plausibly(tmp_path):
    clip = walker(tmp_path, rate=None)
    wrist, elbow = clip.joint("WristLeft"), clip.joint("ElbowLeft")
    hand, tip, thumb = clip.joint("HandLeft"), clip.joint("HandTipLeft"), clip.joint("ThumbLeft")
    forearm = (wrist - elbow) / np.linalg.norm(wrist - elbow, axis=-1, keepdims=True)
    along = hand - wrist
    # the hand a few cm beyond the wrist, the tip farther on, both along the hand
    assert 0.03 < np.linalg.norm(along, axis=-1).min() < 0.08
    assert np.all(np.sum(along * forearm, axis=-1) > 0.8 * np.linalg.norm(along, axis=-1))
    assert np.all(np.linalg.norm(tip - wrist, axis=-1) > np.linalg.norm(along, axis=-1))
    # the thumb 35° off the hand axis, on the front of a hanging arm
    to_thumb = thumb - wrist
    cos = np.sum(to_thumb * along, axis=-1) / np.linalg.norm(to_thumb, axis=-1) / np.linalg.norm(
        along, axis=-1)
    np.testing.assert_allclose(np.degrees(np.arccos(cos)), 35.0, atol=0.5)
    assert np.all(to_thumb[:, 2] > 0)
    # SpineMid between SpineBase and SpineShoulder, Neck and Head above them
    base, mid, top = (clip.joint(n) for n in ("SpineBase", "SpineMid", "SpineShoulder"))
    assert np.all((base[:, 1] < mid[:, 1]) & (mid[:, 1] < top[:, 1]))
    assert np.all(clip.joint("Neck")[:, 1] > top[:, 1])
    assert np.all(clip.joint("Head")[:, 1] > clip.joint("Neck")[:, 1] + 0.05)


@pytest.mark.parametrize("skeleton", SKELETONS)
def test_missing_toes_and_hands_are_synthesised_on_rigid_bones(tmp_path, skeleton):
    clip = walker(tmp_path, toes=False, hand_ends=False, skeleton=skeleton, rate=None)
    definition = clip.skeleton
    lengths = _bone_lengths(clip)
    for k in _limb_bones(definition):
        assert np.ptp(lengths[:, k]) <= 1e-9 * lengths[:, k].max()
        assert 0.65 <= np.median(lengths[:, k]) / definition.bone_lengths[k] <= 1.35
    if definition is KINECT_V2:
        # the foot ahead of and below the ankle; the hand on along the forearm
        to_foot = clip.joint("FootLeft") - clip.joint("AnkleLeft")
        assert np.all(to_foot[:, 2] > 0.02) and np.median(to_foot[:, 1]) < 0
        forearm = clip.joint("WristLeft") - clip.joint("ElbowLeft")
        to_hand = clip.joint("HandLeft") - clip.joint("WristLeft")
        cos = np.sum(forearm * to_hand, axis=-1) / np.linalg.norm(
            forearm, axis=-1) / np.linalg.norm(to_hand, axis=-1)
        assert np.all(cos > 0.95)


def test_a_head_given_only_as_the_necks_end_site_is_placed_above_the_neck(tmp_path):
    with_head = walker(tmp_path, rate=None)
    without = walker(tmp_path, head=False, rate=None)
    assert np.all(without.joint("Head")[:, 1] > without.joint("Neck")[:, 1] + 0.05)
    np.testing.assert_allclose(without.joint("Head"), with_head.joint("Head"), atol=0.05)


@pytest.mark.parametrize("skeleton", SKELETONS)
def test_synthetic_bones_are_rigid_at_any_rate(tmp_path, skeleton):
    definition = get_skeleton(skeleton)
    for rate in (None, 30.0, 50.0, 240.0):
        clip = walker(tmp_path, skeleton=skeleton, rate=rate)
        lengths = _bone_lengths(clip)
        for k in _limb_bones(definition):
            assert np.ptp(lengths[:, k]) <= 1e-9 * lengths[:, k].max(), (
                rate, definition.joint_names[definition.bones[k, 1]])


def test_resampling_picks_the_source_frames_where_they_fall_on_the_grid(tmp_path):
    native = walker(tmp_path, rate=None)
    assert native.metadata["rate"] == pytest.approx(120.0)
    at_30 = walker(tmp_path, rate=30.0)
    assert at_30.n_frames == (native.n_frames - 1) // 4 + 1
    np.testing.assert_allclose(at_30.positions, native.positions[::4], atol=1e-9)
    np.testing.assert_allclose(at_30.facing, native.facing[::4], atol=1e-9)


@pytest.mark.parametrize("rate", [0.0, -30.0, float("nan")])
def test_a_bad_rate_is_refused(tmp_path, rate):
    with pytest.raises(InputError, match="rate"):
        walker(tmp_path, rate=rate)


@pytest.mark.parametrize("skeleton", SKELETONS)
def test_every_sensor_skeleton_gets_every_joint(tmp_path, skeleton):
    clip = walker(tmp_path, skeleton=skeleton)
    definition = get_skeleton(skeleton)
    assert clip.skeleton is definition
    assert clip.positions.shape == (clip.n_frames, definition.n_joints, 3)
    assert np.isfinite(clip.positions).all()


def test_kinect_v1_and_azure_agree_with_kinect_v2_where_joints_coincide(tmp_path):
    v2 = walker(tmp_path)
    for skeleton in (KINECT_V1, AZURE_KINECT):
        other = walker(tmp_path, skeleton=skeleton.name)
        for name in ("ElbowLeft", "WristRight", "KneeLeft", "AnkleRight"):
            joint = name.upper().replace("LEFT", "_LEFT").replace("RIGHT", "_RIGHT")
            target = name if skeleton is KINECT_V1 else joint
            np.testing.assert_allclose(other.joint(target), v2.joint(name), atol=1e-9)


def test_a_single_frame_clip_loads(tmp_path):
    clip = walker(tmp_path, frames=1)
    assert clip.n_frames == 1 and clip.timestamps.tolist() == [0.0]
    assert np.isfinite(clip.positions).all()


def test_a_skeleton_without_a_placement_is_refused(tmp_path):
    tail = SkeletonDefinition("tail", "Tail", (("Base", None, "torso", 0.0),
                                               ("Tip", "Base", "torso", 0.5)))
    with pytest.raises(InputError, match="cannot place Tail joints.*kinect_v2"):
        walker(tmp_path, skeleton=tail)


def test_unknown_clips_name_the_shipped_ones():
    with pytest.raises(InputError, match="no such BVH file or shipped clip.*cmu_131_01"):
        load_motion("no-such-clip")


# ----------------------------------------------------------------------------------------
# The shipped sample


def test_the_sample_ships_with_the_package():
    assert "cmu_131_01" in shipped_clips()
    clip = load_motion("cmu_131_01")
    assert clip.name == "cmu_131_01"
    assert Path(clip.source).name == "cmu_131_01.bvh"
    assert clip.metadata["unit"] == "cgspeed"
    assert clip.n_frames == 249 and clip.rate == 30.0
    assert clip.duration == pytest.approx(248 / 30)
    assert Path(clip.source).stat().st_size < 250_000
    sample = load_motion("sample", "azure")
    assert sample.positions.shape == (249, 32, 3)


def test_the_sample_matches_the_clip_it_was_cut_from():
    original = load_motion(shared("bvh", "cmu", "131_01.bvh"))
    sample = load_motion("cmu_131_01")
    assert sample.n_frames == original.n_frames
    np.testing.assert_allclose(sample.positions, original.positions, atol=2e-3)


# ----------------------------------------------------------------------------------------
# The shared clips, on every sensor skeleton

SAMPLE = "cmu_131_01"
WALKS = {SAMPLE, "02_01.bvh", "131_01.bvh", "dataset-1_walk_normal_001.bvh",
         "dataset-1_walk-left_normal_001.bvh", "dataset-1_walk-right_normal_001.bvh",
         "dataset-2_walk-turn-left_normal_001.bvh", "dataset-2_run_active_001.bvh"}


def _clips() -> list[str]:
    """The shared clips (a placeholder that skips when they are absent) and the sample."""
    if not SHARED_DATA.exists():
        return ["(shared data absent)", SAMPLE]
    found = sorted(SHARED_DATA.glob("bvh/*/*.bvh"))
    return [str(p.relative_to(SHARED_DATA)) for p in found] + [SAMPLE]


def _bone_lengths(clip: MotionClip) -> np.ndarray:
    bones = clip.skeleton.bones
    return np.linalg.norm(clip.positions[:, bones[:, 1]] - clip.positions[:, bones[:, 0]],
                          axis=-1)


def _is_girdle(name: str) -> bool:
    key = name.lower()
    return "shoulder" in key or "hip" in key or "clavicle" in key


def _limb_bones(skeleton) -> list[int]:
    """Bones inside the arms, legs, hands and feet (not the shoulder and hip girdles)."""
    return [k for k, (_, child) in enumerate(skeleton.bones)
            if skeleton.groups[child] in ("arm", "leg", "hand", "foot")
            and not _is_girdle(skeleton.joint_names[child])]


def _foot_joints(skeleton) -> list[int]:
    return [i for i, g in enumerate(skeleton.groups) if g == "foot"] + [
        i for i, n in enumerate(skeleton.joint_names) if "ankle" in n.lower()]


@pytest.fixture(scope="module")
def loaded():
    cache: dict[tuple[str, str], MotionClip] = {}

    def load(relative: str, skeleton: str) -> MotionClip:
        if (relative, skeleton) not in cache:
            clip = relative if relative == SAMPLE else shared(relative)
            cache[relative, skeleton] = load_motion(clip, skeleton)
        return cache[relative, skeleton]

    return load


@pytest.mark.parametrize("skeleton", SKELETONS)
@pytest.mark.parametrize("relative", _clips())
def test_shared_clips_give_a_plausible_person(loaded, relative, skeleton):
    clip = loaded(relative, skeleton)
    definition = clip.skeleton
    unit = "cm" if "bandai" in relative else "cgspeed"  # CMU's, and the sample's
    assert clip.metadata["unit"] == unit
    assert 1.5 < clip.metadata["stature"] < 1.85
    assert np.isfinite(clip.positions).all()
    pelvis = clip.positions[:, definition.root]
    head = clip.joint("HEAD" if definition is AZURE_KINECT else "Head")
    # standing pelvis height, head above the pelvis, feet on the floor
    assert 0.8 < np.percentile(pelvis[:, 1], 90) < 1.1
    assert np.all(head[:, 1] > pelvis[:, 1] + 0.2)
    feet = clip.positions[:, _foot_joints(definition), 1]
    assert -0.03 < feet.min() < 0.08
    assert np.percentile(feet.min(axis=1), 90) < 0.2
    # limb bones rigid and near the sensor's typical lengths; the rest within reason
    lengths = _bone_lengths(clip)
    median = np.median(lengths, axis=0)
    limbs = _limb_bones(definition)
    for k, (_, child) in enumerate(definition.bones):
        name = definition.joint_names[child]
        ratio = median[k] / definition.bone_lengths[k]
        if k in limbs:
            assert np.ptp(lengths[:, k]) <= 1e-9 * median[k], name
            assert 0.65 <= ratio <= 1.35, (name, median[k])
        else:
            assert np.ptp(lengths[:, k]) <= 0.5 * median[k], name
            assert 0.5 <= ratio <= 1.6, (name, median[k])


@pytest.mark.parametrize("relative", _clips())
def test_shared_clips_face_where_their_toes_point_and_walk(loaded, relative):
    clip = loaded(relative, "kinect_v2")
    agreement = []
    for side in ("Left", "Right"):
        foot, ankle = clip.joint(f"Foot{side}"), clip.joint(f"Ankle{side}")
        speed = np.linalg.norm(np.gradient(foot[:, [0, 2]], axis=0), axis=-1) * clip.rate
        planted = (speed < 0.2) & (foot[:, 1] < 0.1)
        toes = (foot - ankle)[planted][:, [0, 2]]
        toes /= np.linalg.norm(toes, axis=-1, keepdims=True)
        agreement.append(np.sum(toes * clip.facing[planted][:, [0, 2]], axis=-1))
    agreement = np.concatenate(agreement)
    assert len(agreement) >= 10
    assert np.median(agreement) > 0.9  # feet turn out a little
    if Path(relative).name not in WALKS:
        return
    half_second = int(clip.rate / 2)
    pelvis = clip.joint("SpineBase")[:, [0, 2]]
    step = pelvis[half_second:] - pelvis[:-half_second]
    speed = np.linalg.norm(step, axis=-1) * 2
    moving = speed > 0.5
    assert moving.sum() >= 10
    facing = clip.facing[half_second // 2 : half_second // 2 + len(step), [0, 2]]
    along = np.sum(step * facing, axis=-1)[moving] / np.linalg.norm(step[moving], axis=-1)
    assert np.median(along) > 0.8


def test_the_cmu_walk_is_recognised_as_cgspeed():
    motion = read_bvh(shared("bvh", "cmu", "02_01.bvh"))
    roles = find_roles(motion, forward_kinematics(motion))
    assert roles.layout == "cmu-cgspeed"
    assert motion.joint_names[roles.left.shoulder] == "LeftArm"  # LeftShoulder: the collar
    assert motion.joint_names[roles.left.finger] == "LeftHandIndex1"
    assert roles.left.thumb_tip == -1  # cgspeed's thumbs have no length


def test_the_older_cmu_layout_maps_by_name():
    motion = read_bvh(shared("bvh", "cmu", "131_01.bvh"))
    roles = find_roles(motion, forward_kinematics(motion))
    assert roles.layout == "generic"
    names = {role: motion.joint_names[j] for role, j in vars(roles.left).items() if j >= 0}
    assert names == {"hip": "LeftHip", "knee": "LeftKnee", "ankle": "LeftAnkle",
                     "toe": "LeftToe", "shoulder": "LeftShoulder", "elbow": "LeftElbow",
                     "wrist": "LeftWrist", "finger": "LFingers", "finger_tip": "LFingers_End",
                     "thumb_tip": "LThumb_End"}


def test_kinect_v2_limbs_of_the_shared_clips_fit_the_typical_lengths(loaded):
    """The brief's check: limbs within ±35 % of KINECT_V2.bone_lengths (all clips pooled)."""
    relatives = [r for r in _clips() if r.endswith(".bvh") or r == SAMPLE]
    if not relatives:
        pytest.skip("real data not present")
    pooled = np.median([np.median(_bone_lengths(loaded(r, "kinect_v2")), axis=0)
                        for r in relatives], axis=0)
    for k in _limb_bones(KINECT_V2):
        assert 0.65 <= pooled[k] / KINECT_V2.bone_lengths[k] <= 1.35, k
