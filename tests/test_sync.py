"""The sync stage: each output tick takes the camera frame nearest in time, or none."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skelfuse.sync.match import NO_FRAME, match_frames, median_period, take_frames

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

RATE = 30.0


def test_each_tick_takes_the_nearest_frame():
    camera = np.arange(10) / RATE
    ticks = camera + 0.004  # a little after each frame
    np.testing.assert_array_equal(match_frames(camera, ticks), np.arange(10))
    # between two frames: the nearer one; exactly half way: the earlier one
    ticks = np.array([0.30, 1.3 / RATE, 1.7 / RATE])
    np.testing.assert_array_equal(match_frames(camera, ticks), [9, 1, 2])
    quarters = np.arange(4) / 4.0  # exact in binary, so half way is exactly half way
    np.testing.assert_array_equal(match_frames(quarters, np.array([0.125, 0.625])), [0, 2])


def test_the_time_offset_moves_the_camera_onto_the_world_clock():
    camera = np.arange(10) / RATE + 100.0  # the camera's clock started at 100 s
    ticks = np.arange(10) / RATE
    assert (match_frames(camera, ticks) == NO_FRAME).all()
    np.testing.assert_array_equal(match_frames(camera, ticks, time_offset=-100.0), np.arange(10))
    # an offset of two frames: tick k is camera frame k - 2
    shifted = match_frames(np.arange(10) / RATE, ticks, time_offset=2 / RATE)
    np.testing.assert_array_equal(shifted, [-1, -1, 0, 1, 2, 3, 4, 5, 6, 7])


def test_a_dropped_frame_leaves_its_tick_empty():
    ticks = np.arange(10) / RATE
    camera = np.delete(ticks, 4)
    index = match_frames(camera, ticks)
    np.testing.assert_array_equal(index, [0, 1, 2, 3, -1, 4, 5, 6, 7, 8])
    # ticks before the first and after the last frame find nothing either
    assert list(match_frames(camera, np.array([-1.0, 5.0]))) == [-1, -1]


def test_jittered_timestamps_still_find_their_own_frame():
    rng = np.random.default_rng(3)
    ticks = np.arange(300) / RATE
    camera = ticks + rng.uniform(-0.4, 0.4, ticks.size) / RATE  # up to 40 % of a period
    np.testing.assert_array_equal(match_frames(camera, ticks), np.arange(300))


def test_a_given_tolerance_replaces_half_the_period():
    camera = np.arange(10) / RATE
    ticks = camera + 0.01  # 10 ms late: inside half a period (16.7 ms), outside 5 ms
    assert (match_frames(camera, ticks) >= 0).all()
    assert (match_frames(camera, ticks, tolerance=0.005) == NO_FRAME).all()
    with pytest.raises(ValueError, match="tolerance"):
        match_frames(camera, ticks, tolerance=-1.0)


def test_empty_and_single_frame_cameras():
    ticks = np.arange(3) / RATE
    assert (match_frames(np.array([]), ticks) == NO_FRAME).all()
    # one frame has no period: 30 Hz is assumed, so the tolerance is 1/60 s
    np.testing.assert_array_equal(match_frames(np.array([1 / RATE]), ticks), [-1, 0, -1])
    assert median_period(np.array([0.5])) == pytest.approx(1 / RATE)
    with pytest.raises(ValueError, match=r"expected \(T,\)"):
        match_frames(np.zeros((2, 2)), ticks)


def test_take_frames_fills_missing_ticks():
    values = np.arange(12.0).reshape(4, 3)
    out = take_frames(values, np.array([2, -1, 0]))
    np.testing.assert_array_equal(out, [[6, 7, 8], [np.nan] * 3, [0, 1, 2]])
    states = take_frames(np.full((4, 3), 2, np.uint8), np.array([-1, 1]), 0)
    assert states.dtype == np.uint8 and states.tolist() == [[0, 0, 0], [2, 2, 2]]
    assert take_frames(np.zeros((0, 3)), np.array([-1, -1])).shape == (2, 3)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.001, 0.2), min_size=1, max_size=40),
    st.lists(st.floats(-1.0, 5.0), min_size=1, max_size=40),
    st.floats(-1.0, 1.0),
)
def test_matches_a_brute_force_search(steps, ticks, offset):
    camera = np.cumsum(steps)
    ticks = np.array(ticks)
    tolerance = 0.5 * median_period(camera)
    index = match_frames(camera, ticks, offset, tolerance)
    gaps = np.abs(camera[None, :] + offset - ticks[:, None])
    nearest = gaps.argmin(axis=1)  # argmin takes the first (earlier) of equal gaps
    expected = np.where(gaps.min(axis=1) <= tolerance, nearest, -1)
    np.testing.assert_array_equal(index, expected)
