"""skelfuse info's judgements: synchronisation of timestamped cameras, shares of states."""

from __future__ import annotations

import pytest

from conftest import make_stream
from skelfuse.evaluation.summary import describe_camera, sync_report
from skelfuse.model.recording import Recording

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False


def _pair(shift_b: float, rate_b: float = 30.0, frames_b: int = 60) -> dict:
    a = make_stream("a", n_frames=60)
    b = make_stream("b", n_frames=frames_b, rate=rate_b)
    b.timestamps = b.timestamps + shift_b
    (pair,) = sync_report(Recording.from_streams([a, b]))
    return pair


def test_hardware_synchronised_cameras_pair_frames_even_if_one_starts_early():
    pair = _pair(-2 / 30 + 0.001)
    assert pair["synchronised"] and "b starts 2 frame(s) earlier" in pair["reason"]


@pytest.mark.parametrize("shift, rate, expected", [
    (0.015, 30.0, "out of phase"),
    (0.0, 25.0, "rates differ"),
    (500.0, 30.0, "overlap little"),
])
def test_unsynchronised_cameras_are_told_apart_with_the_reason(shift, rate, expected):
    pair = _pair(shift, rate)
    assert not pair["synchronised"] and expected in pair["reason"]


def test_camera_description_counts_bodies_states_and_dropped_frames():
    stream = make_stream(n_frames=10, n_bodies=2)
    stream.timestamps[5:] += 1 / 30  # one frame lost between 4 and 5
    stream.body_ids[3, 1] = -1
    stream.states[3, 1] = 0
    facts = describe_camera(stream)
    assert facts["frames"] == 10 and facts["dropped_frames"] == 1
    assert facts["bodies_per_frame"]["histogram"] == {1: 1, 2: 9}
    shares = facts["joint_states"]
    assert shares["tracked"] + shares["inferred"] + shares["not_tracked"] == pytest.approx(1)
