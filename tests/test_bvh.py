"""BVH reading, writing and forward kinematics (``skelfuse.sim.bvh``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import SHARED_DATA, shared
from skelfuse.errors import InputError
from skelfuse.sim.bvh import (
    BvhMotion,
    format_bvh,
    forward_kinematics,
    global_transforms,
    parse_bvh,
    read_bvh,
    write_bvh,
)

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

#: A small valid file: two chains, End Sites, mixed channel orders and subsets (13 channels).
SMALL = """\
HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Leg
  {
    OFFSET 3 -2 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT Shin
    {
      OFFSET 0 -8 1
      CHANNELS 1 Xrotation
      End Site
      {
        OFFSET 0 -7 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.5
1 2 3 0 0 0 0 0 0 0 0 0 0
1 2 4 10 20 30 5 -5 15 40 0 10 -30
1 2 5 -90 45 0 90 0 0 0 90 0 45
"""
SMALL_LINES = SMALL.splitlines()


def _line_of(text: str, needle: str) -> int:
    """1-based number of the first line containing ``needle``."""
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


def rotation(axis: str, degrees: float) -> np.ndarray:
    """A rotation matrix written out by hand, independent of the module's own."""
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    return {
        "X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def one_joint_bvh(channels: str, values: str, child_offset: str = "0 1 0") -> str:
    n = len(channels.split())
    return (
        "HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n"
        f" CHANNELS {n} {channels}\n End Site\n {{\n  OFFSET {child_offset}\n }}\n}}\n"
        f"MOTION\nFrames: 1\nFrame Time: 0.1\n{values}\n"
    )


# ----------------------------------------------------------------------------------------
# Structure and kinematics


def test_small_file_parses_into_joints_channels_and_frames():
    motion = parse_bvh(SMALL, "small.bvh")
    assert motion.joint_names == ("Hips", "Chest", "Chest_End", "Leg", "Shin", "Shin_End")
    assert motion.parents.tolist() == [-1, 0, 1, 0, 3, 4]
    assert motion.end_site.tolist() == [False, False, True, False, False, True]
    assert motion.channels[0] == ("Xposition", "Yposition", "Zposition",
                                  "Zrotation", "Xrotation", "Yrotation")
    assert motion.channels[4] == ("Xrotation",)
    assert motion.channels[2] == ()
    assert motion.channel_start.tolist() == [0, 6, 9, 9, 12, 13]
    np.testing.assert_array_equal(motion.offsets[4], [0, -8, 1])
    assert motion.frame_time == 0.5
    assert motion.motion.shape == (3, 13) and motion.motion.dtype == np.float64
    assert motion.motion[1, 12] == -30


def test_rest_pose_is_the_offsets_added_up():
    positions = forward_kinematics(parse_bvh(SMALL))
    root = np.array([1.0, 2.0, 3.0])
    expected = root + np.array([[0, 0, 0], [0, 10, 0], [0, 15, 0],
                                [3, -2, 0], [3, -10, 1], [3, -17, 1]])
    np.testing.assert_allclose(positions[0], expected, atol=1e-12)


@pytest.mark.parametrize(
    ("channels", "values", "child", "expected"),
    [
        # one quarter turn about z takes +x to +y
        ("Zrotation", "90", "1 0 0", (0, 1, 0)),
        # listed order is the order applied: R = Rz Rx (first listed outermost)
        ("Zrotation Xrotation Yrotation", "90 90 0", "0 1 0", (0, 0, 1)),
        ("Xrotation Yrotation Zrotation", "90 0 90", "0 1 0", (-1, 0, 0)),
        ("Yrotation Zrotation", "90 90", "1 0 0", (0, 1, 0)),
        ("Zrotation Yrotation", "90 90", "1 0 0", (0, 0, -1)),
    ],
)
def test_rotation_order_follows_the_channel_order(channels, values, child, expected):
    positions = forward_kinematics(parse_bvh(one_joint_bvh(channels, values, child)))
    np.testing.assert_allclose(positions[0, 1], expected, atol=1e-12)


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_every_euler_order_is_intrinsic_in_listed_order(order):
    rng = np.random.default_rng(len(order) + ord(order[0]))
    angles = rng.uniform(-180, 180, size=3)
    channels = " ".join(f"{axis}rotation" for axis in order)
    values = " ".join(f"{a:.6f}" for a in angles)
    positions = forward_kinematics(parse_bvh(one_joint_bvh(channels, values, "0.3 -1 2")))
    matrix = rotation(order[0], angles[0]) @ rotation(order[1], angles[1]) @ rotation(
        order[2], angles[2])
    np.testing.assert_allclose(positions[0, 1], matrix @ [0.3, -1, 2], atol=1e-9)


def test_position_channels_replace_the_offset_along_their_axis():
    text = one_joint_bvh("Yposition Zrotation", "5 90", "1 0 0").replace(
        " OFFSET 0 0 0", " OFFSET 1 2 3", 1)
    positions = forward_kinematics(parse_bvh(text))
    np.testing.assert_allclose(positions[0, 0], [1, 5, 3])
    np.testing.assert_allclose(positions[0, 1], [1, 6, 3], atol=1e-12)


def test_global_rotations_compose_down_the_chain():
    motion = parse_bvh(SMALL)
    rotations, positions = global_transforms(motion)
    assert rotations.shape == (3, 6, 3, 3) and positions.shape == (3, 6, 3)
    # frame 2: Hips R = Rz(-90) Rx(45); Leg R_local = Rx(0)Ry(90)Rz(0); Shin Rx(45)
    hips = rotation("Z", -90) @ rotation("X", 45)
    shin = hips @ rotation("Y", 90) @ rotation("X", 45)
    np.testing.assert_allclose(rotations[2, 4], shin, atol=1e-12)
    np.testing.assert_allclose(positions[2, 5], positions[2, 4] + shin @ [0, -7, 0],
                               atol=1e-12)


def test_forward_kinematics_keeps_every_bone_rigid():
    motion = parse_bvh(SMALL)
    rng = np.random.default_rng(1)
    values = rng.uniform(-180, 180, size=(500, motion.n_channels))
    values[:, :3] = rng.normal(size=(500, 3)) * 100  # root translation
    moving = dataclasses.replace(motion, motion=values)
    positions = forward_kinematics(moving)
    for joint in range(1, moving.n_joints):
        lengths = np.linalg.norm(positions[:, joint] - positions[:, moving.parents[joint]],
                                 axis=-1)
        np.testing.assert_allclose(lengths, np.linalg.norm(moving.offsets[joint]), rtol=1e-12)


def test_write_then_read_gives_the_same_arrays(tmp_path):
    motion = parse_bvh(SMALL)
    rng = np.random.default_rng(2)
    motion = dataclasses.replace(motion, motion=rng.uniform(-99, 99, (40, motion.n_channels)))
    path = tmp_path / "out.bvh"
    write_bvh(motion, path)
    again = read_bvh(path)
    assert again.joint_names == motion.joint_names
    assert again.channels == motion.channels
    np.testing.assert_array_equal(again.parents, motion.parents)
    np.testing.assert_allclose(again.offsets, motion.offsets)
    np.testing.assert_allclose(again.motion, motion.motion, atol=5e-7)
    assert again.frame_time == motion.frame_time
    assert format_bvh(again) == format_bvh(motion)


def test_keywords_line_ends_and_layout_are_tolerated():
    text = (SMALL.replace("End Site", "end site").replace("\n", "\r\n")
            .replace("ROOT Hips\r\n{", "ROOT Hips {").replace("Frames: 3", "Frames:\t3"))
    motion = parse_bvh(text)
    np.testing.assert_array_equal(motion.motion, parse_bvh(SMALL).motion)


def test_duplicate_joint_names_are_made_unique():
    text = SMALL.replace("JOINT Shin", "JOINT Leg")
    assert parse_bvh(text).joint_names[3:5] == ("Leg", "Leg_2")


def test_bvh_motion_checks_its_shapes():
    motion = parse_bvh(SMALL)
    with pytest.raises(ValueError, match="motion"):
        dataclasses.replace(motion, motion=np.zeros((3, 12)))


# ----------------------------------------------------------------------------------------
# Bad files: every one raises InputError naming the line


def _cut_after(needle: str) -> str:
    return SMALL[: SMALL.index(needle) + len(needle)]


LAST = len(SMALL_LINES)
BAD = {
    "truncated mid frame": (SMALL[:-12], LAST, "expected 13 values.*got 8 .truncated"),
    "truncated at a line end": ("\n".join(SMALL_LINES[:-1]) + "\n", LAST, "holds 2 frame"),
    "truncated in the hierarchy": (_cut_after("JOINT Leg"), _line_of(SMALL, "JOINT Leg"),
                                   "file ends where"),
    "truncated in an offset": (_cut_after("OFFSET 3 -2"), _line_of(SMALL, "OFFSET 3 -2"),
                               "file ends"),
    "truncated before MOTION": (SMALL[: SMALL.index("MOTION")], _line_of(SMALL, "MOTION"),
                                "no MOTION"),
    "truncated after MOTION": (_cut_after("MOTION\n"), _line_of(SMALL, "MOTION") + 1,
                               "Frames"),
    "a value too many": (SMALL.replace("0 10 -30", "0 10 -30 7"), LAST - 1, "got 14"),
    "a value too few": (SMALL.replace("1 2 4 10", "1 2 4"), LAST - 1, "got 12"),
    "NaN": (SMALL.replace("40 0 10", "40 nan 10"), LAST - 1, "'nan' is not a finite"),
    "infinity": (SMALL.replace("1 2 5 -90", "1 2 inf -90"), LAST, "not a finite"),
    "text for a number": (SMALL.replace("5 -5 15", "5 abc 15"), LAST - 1,
                          "'abc' is not a number .Chest Xrotation"),
    "text in an offset": (SMALL.replace("OFFSET 0 -8 1", "OFFSET 0 x 1"),
                          _line_of(SMALL, "OFFSET 0 -8 1"), "OFFSET of 'Shin'.*'x'"),
    "zero frames": (SMALL.replace("Frames: 3", "Frames: 0"), _line_of(SMALL, "Frames:"),
                    "no frames"),
    "frames not a number": (SMALL.replace("Frames: 3", "Frames: three"),
                            _line_of(SMALL, "Frames:"), "whole number"),
    "more lines than frames": (SMALL.replace("Frames: 3", "Frames: 2"), LAST, "more frame"),
    "zero frame time": (SMALL.replace("Frame Time: 0.5", "Frame Time: 0"),
                        _line_of(SMALL, "Frame Time"), "positive"),
    "no frame time": (SMALL.replace("Frame Time: 0.5\n", ""), _line_of(SMALL, "Frame Time"),
                      "expected 'Frame Time"),
    "an extra closing brace": (SMALL.replace("}\nMOTION", "}\n}\nMOTION"),
                               _line_of(SMALL, "MOTION"), "expected ROOT or MOTION, got '}'"),
    "a missing closing brace": (SMALL.replace("  }\n}\nMOTION", "}\nMOTION"),
                                _line_of(SMALL, "MOTION") - 1, "ends inside 'Hips'.*missing '}'"),
    "an unopened block": (SMALL.replace("JOINT Chest\n  {", "JOINT Chest\n"),
                          _line_of(SMALL, "JOINT Chest") + 2, "expected '{'.*got 'OFFSET'"),
    "unknown channel": (SMALL.replace("1 Xrotation", "1 Wrotation"),
                        _line_of(SMALL, "1 Xrotation"), "unknown channel 'Wrotation'"),
    "channel count too big": (SMALL.replace("CHANNELS 1 Xrotation", "CHANNELS 2 Xrotation"),
                              _line_of(SMALL, "CHANNELS 1") + 1, "unknown channel 'End'"),
    "a channel twice": (SMALL.replace("Xrotation Yrotation Zrotation",
                                      "Xrotation Xrotation Zrotation"),
                        _line_of(SMALL, "Xrotation Yrotation Zrotation"), "twice"),
    "channels on an End Site": (SMALL.replace("OFFSET 0 -7 0", "OFFSET 0 -7 0 CHANNELS 0"),
                                _line_of(SMALL, "OFFSET 0 -7 0"), "End Site has no CHANNELS"),
    "no offset": (SMALL.replace("    OFFSET 0 -8 1\n", ""),
                  _line_of(SMALL, "OFFSET 0 -8 1") + 1, "'Shin' has no OFFSET"),
    "not a BVH file": ('{"frames": []}\n', 1, "expected HIERARCHY"),
    "blank": ("\n\n", 3, "HIERARCHY"),
    "no root": ("HIERARCHY\nMOTION\nFrames: 1\nFrame Time: 1\n1\n", 2, "no ROOT"),
    "no channels at all": ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\n}\nMOTION\nFrames: 1\n"
                           "Frame Time: 1\n\n", 6, "no CHANNELS"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_files_raise_input_error_naming_the_line(case):
    text, line, pattern = BAD[case]
    with pytest.raises(InputError, match=pattern) as caught:
        parse_bvh(text, "bad.bvh")
    assert caught.value.line == line, str(caught.value)
    assert str(caught.value).startswith(f"bad.bvh: line {line}: ")


def test_a_file_that_is_not_utf8_names_the_line(tmp_path):
    path = tmp_path / "latin1.bvh"
    path.write_bytes(SMALL.replace("Chest", "Br\xfcst").encode("latin-1"))
    with pytest.raises(InputError, match="not UTF-8") as caught:
        read_bvh(path)
    assert caught.value.line == _line_of(SMALL, "Chest")


def test_a_missing_file_or_a_folder_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_bvh(tmp_path / "absent.bvh")
    with pytest.raises(InputError, match="folder"):
        read_bvh(tmp_path)


# ----------------------------------------------------------------------------------------
# Fuzz: whatever the damage, the reader parses or raises InputError with a line

JUNK = st.sampled_from(["{", "}", "JOINT", "End", "Site", "OFFSET", "CHANNELS", "MOTION",
                        "Frames:", "ROOT", "nan", "-inf", "1e999", "²", "٣", "0x1F", "abc",
                        "Xrotation", "6", "-1", "\x00", "", "\t", "1_0", "HIERARCHY"])


@st.composite
def damaged_bvh(draw) -> str:
    lines = list(SMALL_LINES)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["truncate", "delete", "duplicate", "insert", "replace"]))
        if not lines:
            break
        k = draw(st.integers(0, len(lines) - 1))
        if kind == "truncate":
            text = "\n".join(lines)
            return text[: draw(st.integers(0, len(text)))]
        if kind == "delete":
            del lines[k]
        elif kind == "duplicate":
            lines.insert(k, lines[k])
        else:
            tokens = lines[k].split()
            junk = draw(JUNK)
            at = draw(st.integers(0, len(tokens)))
            if kind == "insert" or not tokens:
                tokens.insert(at, junk)
            else:
                tokens[min(at, len(tokens) - 1)] = junk
            lines[k] = " ".join(tokens)
    return "\n".join(lines) + "\n"


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(damaged_bvh())
def test_damaged_files_parse_or_raise_input_error_with_a_line(text):
    try:
        motion = parse_bvh(text, "fuzz.bvh")
    except InputError as error:
        assert error.line is not None and 1 <= error.line <= text.count("\n") + 2, str(error)
        return
    positions = forward_kinematics(motion)
    assert positions.shape == (motion.n_frames, motion.n_joints, 3)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_arbitrary_text_parses_or_raises_input_error(text):
    try:
        parse_bvh(text)
    except InputError as error:
        assert error.line is not None


# ----------------------------------------------------------------------------------------
# The shared clips


def _clips() -> list[str]:
    if not SHARED_DATA.exists():
        return ["(shared data absent)"]
    return [str(p.relative_to(SHARED_DATA)) for p in sorted(SHARED_DATA.glob("bvh/*/*.bvh"))]


@pytest.mark.parametrize("relative", _clips())
def test_shared_clips_parse_and_keep_their_bones_rigid(relative):
    motion = read_bvh(shared(relative))
    assert motion.n_frames > 50
    assert motion.motion.shape == (motion.n_frames, motion.n_channels)
    positions = forward_kinematics(motion)
    assert np.isfinite(positions).all()
    for joint in range(motion.n_joints):
        parent = motion.parents[joint]
        if parent < 0:
            continue
        lengths = np.linalg.norm(positions[:, joint] - positions[:, parent], axis=-1)
        start = motion.channel_start[joint]
        columns = [start + k for k, c in enumerate(motion.channels[joint])
                   if c.endswith("position")]
        if not columns:  # a bone without position channels is exactly its offset long
            np.testing.assert_allclose(lengths, np.linalg.norm(motion.offsets[joint]),
                                       rtol=1e-9, atol=1e-9)
        elif np.ptp(motion.motion[:, columns], axis=0).max() < 1e-6:
            # the Bandai files repeat constant offsets in position channels
            assert np.ptp(lengths) <= 1e-6 * lengths.max(), motion.joint_names[joint]


def test_the_cmu_clips_have_the_layouts_and_rates_the_readme_gives():
    walk = read_bvh(shared("bvh", "cmu", "02_01.bvh"))
    assert walk.n_joints - int(walk.end_site.sum()) == 31
    assert walk.frame_rate == pytest.approx(120, rel=1e-3)
    start_walk_stop = read_bvh(shared("bvh", "cmu", "131_01.bvh"))
    assert start_walk_stop.n_frames == 994
    # the arms there turn Z X Y while the legs turn Z Y X
    assert start_walk_stop.channels[start_walk_stop.index("LeftElbow")] == (
        "Zrotation", "Xrotation", "Yrotation")
    assert start_walk_stop.channels[start_walk_stop.index("LeftKnee")] == (
        "Zrotation", "Yrotation", "Xrotation")


def test_bvh_motion_is_a_frozen_dataclass():
    motion = parse_bvh(SMALL)
    assert isinstance(motion, BvhMotion)
    with pytest.raises(dataclasses.FrozenInstanceError):
        motion.frame_time = 1.0  # type: ignore[misc]
