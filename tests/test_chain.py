"""Long performances from short clips (the calibration tests' motion)."""

from __future__ import annotations

import numpy as np
import pytest

from skelfuse.errors import InputError
from skelfuse.sim.chain import chain_motion
from skelfuse.sim.retarget import load_motion

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False


def test_a_chain_fills_the_time_without_teleporting_or_leaving_the_area():
    motion = chain_motion(["sample"], 30.0, seed=0)
    assert motion.n_frames == 900 and motion.rate == 30.0
    root = motion.positions[:, motion.skeleton.root]
    steps = np.linalg.norm(np.diff(motion.positions, axis=0), axis=-1)
    clip = load_motion("sample")
    own = np.linalg.norm(np.diff(clip.positions, axis=0), axis=-1).max(axis=0)
    # no joint moves faster than it does somewhere in the clip itself: nothing teleports
    assert (steps.max(axis=0) <= own * 1.05 + 0.01).all()
    assert np.abs(root[:, [0, 2]]).max() < 3.0
    assert np.allclose(np.linalg.norm(motion.facing, axis=1), 1.0)
    assert motion.positions[..., 1].min() > -0.05  # on the floor, not through it
    again = chain_motion(["sample"], 30.0, seed=0)
    assert np.array_equal(again.positions, motion.positions)


def test_a_chain_needs_clips_and_time():
    with pytest.raises(InputError):
        chain_motion([], 10.0)
    with pytest.raises(InputError):
        chain_motion(["sample"], 0.0)
