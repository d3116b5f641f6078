"""A person's estimate swapped as a whole: which earlier ticks are swapped with it."""

from __future__ import annotations

import numpy as np

from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.fixed_lag import DeepLag, mirror_before
from skelfuse.fusion.flips import mirror_before_flips, young_flips
from skelfuse.model.frames import FusedChunk
from skelfuse.model.skeletons import KINECT_V2

USES_KERNELS = False  # nothing here runs the tick loop

TICKS = np.arange(100) / 30.0
LEFT, RIGHT = KINECT_V2.index("HandLeft"), KINECT_V2.index("HandRight")


def test_only_a_swap_while_settling_reaches_back_and_the_lag_was_swapped_already():
    config = FusionConfig()  # fixed lag 1, settling 30 ticks
    flips = [(TICKS[12], 5, 7), (TICKS[80], 6, 31), (TICKS[40], 7, 30)]
    # tick 12 with a lag of one: tick 11 came out swapped already, ticks 0-10 did not
    assert young_flips(flips, TICKS, config) == [(TICKS[11], 5), (TICKS[39], 7)]
    deep = config.with_changes(filter={"fixed_lag": 3})
    assert young_flips(flips[:1], TICKS, deep) == [(TICKS[9], 5)]
    smoothed = config.with_changes(filter={"smooth": True})
    assert young_flips(flips, TICKS, smoothed) == []  # the smoother's window did it all


def _chunk(times, ids):
    positions = np.zeros((len(times), ids.shape[1], KINECT_V2.n_joints, 3))
    positions[..., LEFT, 0] = 1.0  # the left hand at x = 1, the right at x = -1
    positions[..., RIGHT, 0] = -1.0
    spreads = np.zeros(positions.shape[:3])
    spreads[..., LEFT] = 0.01
    return FusedChunk(np.asarray(times), positions, ids, spreads)


def test_the_person_is_mirrored_before_the_swap_and_nobody_else_is():
    ids = np.array([[5, 6]] * 10)
    ids[:3, 0] = -1
    chunk = _chunk(TICKS[:10], ids)
    amended = mirror_before_flips([(TICKS[6], 5)], KINECT_V2)(chunk)
    hands = amended.positions[..., [LEFT, RIGHT], 0]
    np.testing.assert_array_equal(hands[3:6, 0], [[-1.0, 1.0]] * 3)  # person 5 before tick 6
    np.testing.assert_array_equal(hands[6:, 0], [[1.0, -1.0]] * 4)
    np.testing.assert_array_equal(hands[:, 1], [[1.0, -1.0]] * 10)  # person 6 untouched
    assert amended.spreads[4, 0, RIGHT] == 0.01 and amended.spreads[4, 0, LEFT] == 0.0
    assert chunk.positions[4, 0, LEFT, 0] == 1.0  # the chunk given is left as it was


def test_mirror_before_stops_where_the_slot_held_someone_else():
    ids = np.array([[1], [1], [2], [2], [2]])
    values = np.tile(np.arange(KINECT_V2.n_joints, dtype=float), (5, 1, 1))
    mirror_before(4, 0, ids, [values], KINECT_V2.mirror)
    assert (values[2:4, 0] == KINECT_V2.mirror).all()  # person 2's ticks before tick 4
    assert (values[[0, 1, 4], 0] == np.arange(KINECT_V2.n_joints)).all()


def test_the_deep_lag_swaps_the_ticks_it_holds_and_its_copy_keeps_them():
    lag = DeepLag(3, KINECT_V2, FusionConfig().constraints, 2.0, False)
    joints = KINECT_V2.n_joints
    stored = {"xs_f": np.zeros((1, 1, joints, 6)), "ps_f": np.zeros((1, 1, joints, 6, 6)),
              "xs_p": np.zeros((1, 1, joints, 6)), "ps_p": np.zeros((1, 1, joints, 6, 6)),
              "dts": np.zeros((1, 1))}
    stored["xs_f"][..., LEFT, 0] = 1.0
    for k in range(2):
        assert list(lag.push(TICKS[k:k + 1], _chunk(TICKS[:1], np.array([[5]])).positions,
                             np.array([[5]]), stored, None)) == []
    twin = lag.copy()
    flipped = np.array([[4]])
    list(lag.push(TICKS[2:3], _chunk(TICKS[:1], np.array([[5]])).positions, np.array([[5]]),
                  stored, None, flipped))
    for held in list(lag._recent)[:2]:
        assert held[1][0, RIGHT, 0] == 1.0 and held[3]["xs_f"][0, RIGHT, 0] == 1.0
    assert list(lag._recent)[2][1][0, LEFT, 0] == 1.0  # the swapped tick itself, as it came
    for held in twin._recent:  # the copy holds what it held
        assert held[1][0, LEFT, 0] == 1.0 and held[3]["xs_f"][0, LEFT, 0] == 1.0
