"""Bone rotations from joint positions (``skelfuse.animation``): the identity at the
T-pose, known poses give known angles (in Unity's convention too), round trips through
forward kinematics return the joints of the shared motion-capture clips, and a straightening
arm never flips."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import SHARED_DATA, shared
from skelfuse.animation.rest import learn_rest, typical_rest
from skelfuse.animation.rig import rig_for
from skelfuse.animation.rotations import (
    forward_kinematics,
    local_rotations,
    matrix_from_quaternion,
    quaternion_from_matrix,
    solve,
)
from skelfuse.animation.vmc import VmcEncoder

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

SKELETONS = ["kinect_v2", "kinect_v1", "azure_kinect"]
#: Round-trip tolerance of the issue: mean joint error over a clip, metres.
ROUND_TRIP = 0.005


def t_pose(skeleton: str) -> np.ndarray:
    """A T-pose built by hand, not from the rig's rest directions: spine and neck straight
    up, arms straight out sideways, legs straight down, the hips and clavicles, feet,
    thumbs and face where the rig's neutral pose puts them (their rest is measured, not an
    axis), the person facing -z with their right at +x, 1 m up."""
    rig = rig_for(skeleton)
    lengths = rig.skeleton.bone_lengths
    axes = {"up": (0, 1, 0), "down": (0, -1, 0), "left": (-1, 0, 0), "right": (1, 0, 0)}
    positions = np.zeros((rig.skeleton.n_joints, 3))
    positions[rig.skeleton.root] = (0.0, 1.0, 0.0)
    for b, spec in enumerate(rig.specs):
        name = spec.name
        if spec.rest is None:
            direction = rig.rest[b]
        elif name in ("Spine", "Chest", "UpperChest", "Neck", "Head"):
            direction = axes["up"]
        elif "Arm" in name or "Hand" in name:
            direction = axes["left" if name.startswith("Left") else "right"]
        else:
            direction = axes["down"]
        positions[rig.tails[b]] = positions[rig.heads[b]] + lengths[b] * np.asarray(direction)
    return positions


def angle_degrees(rotations: np.ndarray) -> np.ndarray:
    """The rotation angle of ``(..., 3, 3)`` rotations, degrees."""
    cos = (np.trace(rotations, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


@pytest.mark.parametrize("skeleton", SKELETONS)
def test_a_t_pose_gives_the_identity_for_every_bone(skeleton):
    rig = rig_for(skeleton)
    pose = solve(t_pose(skeleton), rig)
    assert angle_degrees(pose.root) < 1e-6
    assert np.max(angle_degrees(local_rotations(pose, rig))) < 1e-6
    # and over VMC: every local quaternion is (0, 0, 0, 1)
    unity = VmcEncoder(rig).poses(t_pose(skeleton))
    np.testing.assert_allclose(unity[:, 3:], np.tile([0, 0, 0, 1.0], (len(unity), 1)),
                               atol=1e-9)


def test_a_raised_left_arm_turns_about_unitys_forward_axis_by_minus_90_degrees():
    """The left arm raised sideways to straight up: the upper arm turns 90° about the
    body's front-back axis. In Unity (left-handed, +z forward, the avatar's left at -x) that
    is Quaternion.AngleAxis(-90, Vector3.forward), taking -x to +y; the right arm raised is
    +90°."""
    rig = rig_for("kinect_v2")
    skeleton = rig.skeleton
    pose = t_pose("kinect_v2")
    for side in ("Left", "Right"):
        shoulder = pose[skeleton.index(f"Shoulder{side}")]
        for joint, height in (("Elbow", 0.26), ("Wrist", 0.50), ("Hand", 0.56),
                              ("HandTip", 0.62)):
            pose[skeleton.index(f"{joint}{side}")] = shoulder + (0.0, height, 0.0)
        thumb = pose[skeleton.index(f"Wrist{side}")] + (0.0, 0.06, -0.06)  # still in front
        pose[skeleton.index(f"Thumb{side}")] = thumb
    unity = VmcEncoder(rig).poses(pose)
    names = VmcEncoder(rig).names
    half = np.sqrt(0.5)
    left = unity[names.index("LeftUpperArm"), 3:]
    right = unity[names.index("RightUpperArm"), 3:]
    np.testing.assert_allclose(left, [0.0, 0.0, -half, half], atol=1e-6)
    np.testing.assert_allclose(right, [0.0, 0.0, half, half], atol=1e-6)
    # the rotation takes the rest direction (Unity's -x) onto Unity's +y
    turned = matrix_from_quaternion(left) @ np.array([-1.0, 0.0, 0.0])
    np.testing.assert_allclose(turned, [0.0, 1.0, 0.0], atol=1e-6)
    # everything else stays at the identity
    others = [i for i, n in enumerate(names) if "Arm" not in n and "Hand" not in n]
    np.testing.assert_allclose(np.abs(unity[others, 6]), 1.0, atol=1e-9)


def test_a_bent_elbow_sets_the_upper_arms_twist_and_a_known_bend_angle():
    """The left forearm bent 90° straight up from the T-pose (the upper arm turned a
    quarter about itself, elbow pit up): the forearm's local rotation is 90° and the upper
    arm's a quarter turn about its own axis, -x."""
    rig = rig_for("kinect_v2")
    s = rig.skeleton
    pose = t_pose("kinect_v2")
    elbow = pose[s.index("ElbowLeft")]
    pose[s.index("WristLeft")] = elbow + (0.0, 0.24, 0.0)
    pose[s.index("HandLeft")] = elbow + (0.0, 0.30, 0.0)
    pose[s.index("HandTipLeft")] = elbow + (0.0, 0.36, 0.0)
    pose[s.index("ThumbLeft")] = pose[s.index("WristLeft")] + (0.04, 0.04, 0.0)
    local = local_rotations(solve(pose, rig), rig)
    upper = local[rig.bone("LeftUpperArm")]
    fore = local[rig.bone("LeftLowerArm")]
    assert angle_degrees(upper) == pytest.approx(90.0, abs=1e-6)
    np.testing.assert_allclose(upper @ [-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-9)
    assert angle_degrees(fore) == pytest.approx(90.0, abs=1e-6)


def test_a_straightening_arm_eases_into_the_swing_and_never_flips():
    """An elbow opening from 60° to straight and 10° past it, in 1° steps: the upper arm's
    twist, well defined while bent, fades to the swing's as the bend plane vanishes;
    between any two steps no bone turns more than a few degrees."""
    rig = rig_for("kinect_v2")
    s = rig.skeleton
    frames = []
    for bend in np.arange(60.0, -11.0, -1.0):
        pose = t_pose("kinect_v2")
        elbow = pose[s.index("ElbowLeft")]
        a = np.radians(bend)
        forearm = np.array([-np.cos(a), 0.0, -np.sin(a)])  # bending forward, -z
        for joint, length in (("WristLeft", 0.24), ("HandLeft", 0.30), ("HandTipLeft", 0.36)):
            pose[s.index(joint)] = elbow + length * forearm
        pose[s.index("ThumbLeft")] = pose[s.index("WristLeft")] + (0.0, -0.02, -0.06)
        frames.append(pose)
    local = local_rotations(solve(np.array(frames), rig), rig)
    steps = angle_degrees(np.swapaxes(local[:-1], -1, -2) @ local[1:])
    assert np.max(steps) < 5.0
    assert np.isfinite(local).all()


def test_missing_joints_leave_their_bones_and_descendants_unsolved_only():
    rig = rig_for("kinect_v2")
    pose = t_pose("kinect_v2")
    pose[rig.skeleton.index("ElbowLeft")] = np.nan
    solved = solve(pose, rig)
    bad = ~np.isfinite(solved.bones).all(axis=(1, 2))
    assert set(np.array(rig.names)[bad]) == {"LeftUpperArm", "LeftLowerArm", "LeftHand",
                                             "LeftHandTip", "LeftThumb"}


def test_quaternions_convert_both_ways_at_every_angle():
    from scipy.spatial.transform import Rotation

    rotations = Rotation.random(500, random_state=1).as_matrix()
    rotations[0] = np.diag([1.0, -1.0, -1.0])  # half turns: the hard cases
    rotations[1] = np.diag([-1.0, -1.0, 1.0])
    q = quaternion_from_matrix(rotations)
    assert (q[:, 3] >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(matrix_from_quaternion(q), rotations, atol=1e-12)
    # scipy's (x, y, z, w) is the same convention
    expected = Rotation.from_matrix(rotations[2:]).as_quat()
    expected *= np.sign(expected[:, 3:])
    np.testing.assert_allclose(q[2:], expected, atol=1e-12)


def _clips():
    found = sorted(SHARED_DATA.glob("bvh/*/*.bvh"))
    return [pytest.param(p, id=p.stem[:24]) for p in found] or [
        pytest.param(None, id="no-shared-clips")]


@pytest.mark.parametrize("skeleton", SKELETONS)
@pytest.mark.parametrize("clip", _clips())
def test_round_trip_through_rotations_returns_the_clips_joints(clip, skeleton):
    """positions → rotations → forward kinematics on the person's rest skeleton: within
    5 mm on average over every shared clip, and exact (1 µm) with each frame's own bone
    lengths — what is left is only how far the sensor skeleton's bones stretch."""
    from skelfuse.sim.retarget import load_motion

    if clip is None:
        shared("bvh")
    rig = rig_for(skeleton)
    positions = load_motion(clip, skeleton).positions
    rest = learn_rest(positions, rig)
    pose = solve(positions, rig, rest.directions)
    root = positions[:, rig.skeleton.root]
    back = forward_kinematics(root, pose.bones, rig, rest.lengths, rest.directions)
    error = np.linalg.norm(back - positions, axis=-1)
    assert error.mean() < ROUND_TRIP
    lengths = np.linalg.norm(positions[:, rig.tails] - positions[:, rig.heads], axis=-1)
    exact = forward_kinematics(root, pose.bones, rig, lengths, rest.directions)
    assert np.max(np.abs(exact - positions)) < 1e-6


def test_the_learned_rest_skeleton_has_the_persons_lengths_and_neutral_directions():
    """A person 10 % taller than typical, standing in the T-pose with both shoulders
    shrugged: the learned rest has their lengths and their shrug as the clavicles'
    neutral, against which those clavicles turn by nothing."""
    rig = rig_for("kinect_v2")
    pose = t_pose("kinect_v2")
    root = pose[rig.skeleton.root]
    tilted = root + 1.1 * (pose - root)
    for side, sign in (("Left", -1.0), ("Right", 1.0)):
        clavicle = rig.bone(f"{side}Shoulder")
        head, tail = rig.heads[clavicle], rig.tails[clavicle]
        length = 1.1 * rig.skeleton.bone_lengths[clavicle]
        offset = tilted[head] + length * np.array([0.8 * sign, 0.6, 0.0]) - tilted[tail]
        for b in range(rig.n_bones):  # the arm follows its clavicle
            if rig.names[b].startswith(side) and ("Arm" in rig.names[b]
                                                  or "Hand" in rig.names[b]
                                                  or rig.names[b].endswith(("Shoulder",
                                                                            "Thumb"))):
                tilted[rig.tails[b]] += offset
    rest = learn_rest(np.repeat(tilted[None], 5, axis=0), rig)
    np.testing.assert_allclose(rest.lengths, 1.1 * typical_rest(rig).lengths, rtol=1e-9)
    shrug = rig.bone("LeftShoulder")
    np.testing.assert_allclose(rest.directions[shrug], [-0.8, 0.6, 0.0], atol=1e-9)
    local = local_rotations(solve(tilted, rig, rest.directions), rig)
    assert angle_degrees(local[shrug]) < 1e-6


def test_every_rig_drives_the_unity_humanoid_bones_parents_first():
    for skeleton in SKELETONS:
        rig = rig_for(skeleton)
        names = VmcEncoder(rig).names
        assert names[0] == "Hips"
        for limb in ("UpperArm", "LowerArm", "Hand", "UpperLeg", "LowerLeg", "Foot"):
            assert f"Left{limb}" in names and f"Right{limb}" in names
        parents = rig.unity_parents
        for i, name in enumerate(names[1:], 1):
            assert names.index(parents[name]) < i
