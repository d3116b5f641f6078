"""Skeleton definitions: topology is sound, mirror pairs are right, mappings carry joints."""

from __future__ import annotations

import numpy as np
import pytest

from skelfuse.errors import InputError
from skelfuse.model.skeletons import (
    AZURE_KINECT,
    KINECT_V1,
    KINECT_V2,
    SKELETONS,
    get_skeleton,
    joint_mapping,
    map_joints,
    skeleton_for_joint_names,
)

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

ALL = list(SKELETONS.values())


def test_joint_counts_and_sdk_order():
    assert (KINECT_V1.n_joints, KINECT_V2.n_joints, AZURE_KINECT.n_joints) == (20, 25, 32)
    # the SDK enums' order: indices are what files store
    assert KINECT_V2.joint_names[0] == "SpineBase"
    assert KINECT_V2.joint_names[20] == "SpineShoulder"
    assert KINECT_V2.joint_names[24] == "ThumbRight"
    assert KINECT_V1.joint_names[2] == "ShoulderCenter"
    assert AZURE_KINECT.joint_names[26] == "HEAD"
    assert AZURE_KINECT.joint_names[31] == "EAR_RIGHT"


@pytest.mark.parametrize("skeleton", ALL, ids=lambda s: s.name)
def test_hierarchy_is_a_tree_rooted_at_the_pelvis(skeleton):
    assert skeleton.parents[skeleton.root] == -1
    assert skeleton.joint_names[skeleton.root] in ("SpineBase", "HipCenter", "PELVIS")
    # every joint reaches the root, bones number J - 1, parents precede children
    assert skeleton.bones.shape == (skeleton.n_joints - 1, 2)
    seen = {skeleton.root}
    for parent, child in skeleton.bones:
        assert parent in seen
        seen.add(child)
    assert seen == set(range(skeleton.n_joints))


@pytest.mark.parametrize("skeleton", ALL, ids=lambda s: s.name)
def test_mirror_pairs_swap_left_and_right(skeleton):
    mirror = skeleton.mirror
    assert np.array_equal(mirror[mirror], np.arange(skeleton.n_joints))  # an involution
    for left, right in skeleton.mirror_pairs:
        assert skeleton.sides[left] == "left" and skeleton.sides[right] == "right"
        assert skeleton.joint_names[left].lower().replace("left", "right") == \
            skeleton.joint_names[right].lower()
    centre = [i for i, s in enumerate(skeleton.sides) if s == "centre"]
    assert all(mirror[i] == i for i in centre)
    # mirroring maps the hierarchy onto itself
    parents = skeleton.parents
    for j in range(skeleton.n_joints):
        if parents[j] >= 0:
            assert parents[mirror[j]] == mirror[parents[j]]


@pytest.mark.parametrize("skeleton", ALL, ids=lambda s: s.name)
def test_bone_lengths_are_symmetric_and_human(skeleton):
    lengths = dict(zip(map(tuple, skeleton.bones.tolist()), skeleton.bone_lengths, strict=True))
    mirror = skeleton.mirror
    for (parent, child), length in lengths.items():
        assert 0.03 <= length <= 0.5
        assert lengths[(int(mirror[parent]), int(mirror[child]))] == length
    # standing height from the root's leg and spine chains is that of an adult
    def chain(joint):
        total = 0.0
        while skeleton.parents[joint] >= 0:
            total += lengths[(int(skeleton.parents[joint]), joint)]
            joint = int(skeleton.parents[joint])
        return total
    foot = next(i for i, n in enumerate(skeleton.joint_names) if n.lower() == "footleft"
                or n == "FOOT_LEFT")
    head = next(i for i, n in enumerate(skeleton.joint_names) if n.lower() == "head")
    assert 1.3 < chain(foot) + chain(head) < 1.9


def test_names_are_looked_up_forgivingly_and_unknown_ones_are_named():
    assert AZURE_KINECT.index("SPINE_NAVAL") == AZURE_KINECT.index("SPINE_NAVEL") == 1
    assert KINECT_V2.index("spinebase") == 0
    with pytest.raises(InputError, match="unknown joint name 'Tail'.*SpineBase"):
        KINECT_V2.index("Tail")


def test_skeleton_registry_and_detection_from_names():
    assert get_skeleton("kinect2") is KINECT_V2
    assert get_skeleton("azure") is AZURE_KINECT
    with pytest.raises(InputError, match="unknown skeleton 'kinect9'.*kinect_v2"):
        get_skeleton("kinect9")
    assert skeleton_for_joint_names(["SpineBase", "ThumbLeft"]) is KINECT_V2
    assert skeleton_for_joint_names(["HipCenter"]) is KINECT_V1
    assert skeleton_for_joint_names(["PELVIS", "EAR_LEFT"]) is AZURE_KINECT
    with pytest.raises(InputError, match="'Wing'"):
        skeleton_for_joint_names(["SpineBase", "Wing"])


def test_azure_maps_onto_every_kinect_v2_joint():
    mapping = joint_mapping(AZURE_KINECT, KINECT_V2)
    assert mapping.complete
    rng = np.random.default_rng(1)
    positions = rng.normal(size=(4, 2, 32, 3))
    states = rng.integers(0, 3, size=(4, 2, 32)).astype(np.uint8)
    out, out_states = map_joints(positions, states, mapping)
    assert out.shape == (4, 2, 25, 3)
    for name, azure in (("SpineBase", "PELVIS"), ("HandTipRight", "HANDTIP_RIGHT"),
                        ("Head", "HEAD"), ("FootLeft", "FOOT_LEFT")):
        np.testing.assert_array_equal(out[..., KINECT_V2.index(name), :],
                                      positions[..., AZURE_KINECT.index(azure), :])
        np.testing.assert_array_equal(out_states[..., KINECT_V2.index(name)],
                                      states[..., AZURE_KINECT.index(azure)])


def test_kinect_v1_and_v2_map_both_ways_and_missing_joints_are_nan():
    v2_to_v1 = joint_mapping("kinect_v2", "kinect_v1")
    v1_to_v2 = joint_mapping("kinect_v1", "kinect_v2")
    assert v2_to_v1.complete and not v1_to_v2.complete
    positions = np.random.default_rng(2).normal(size=(3, 25, 3))
    states = np.full((3, 25), 2, np.uint8)
    v1, v1_states = map_joints(positions, states, v2_to_v1)
    back, back_states = map_joints(v1, v1_states, v1_to_v2)
    have = v1_to_v2.source_index >= 0
    np.testing.assert_array_equal(back[:, have], positions[:, have])
    assert np.isnan(back[:, ~have]).all() and (back_states[:, ~have] == 0).all()
    assert {KINECT_V2.joint_names[j] for j in np.flatnonzero(~have)} == {
        "Neck", "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight"}
    assert joint_mapping("azure", "kinect1").complete


def test_map_joints_rejects_wrong_shapes():
    with pytest.raises(ValueError, match=r"expected positions \(\.\.\., 32, 3\)"):
        map_joints(np.zeros((2, 25, 3)), np.zeros((2, 25)), joint_mapping("azure", "kinect2"))
