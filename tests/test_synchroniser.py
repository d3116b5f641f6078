"""The incremental synchroniser: frames pushed one at a time, late or out of order, come out
as the same framesets as the offline sync stage, on a deadline, with every fault counted."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import make_stream, shared
from skelfuse.errors import InputError
from skelfuse.io.source import StreamSource
from skelfuse.model.frames import CameraFrame
from skelfuse.model.recording import CameraStream
from skelfuse.sync.framesets import frames_for_ticks, frames_from_frameset
from skelfuse.sync.grid import grid_period, tick_count, tick_grid
from skelfuse.sync.match import default_tolerance
from skelfuse.sync.synchroniser import Synchroniser

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

RATE = 30.0
PERIOD = 1 / RATE


def _frame(time: float, marker: float = 0.0) -> CameraFrame:
    """A one-body Kinect v2 frame whose positions all hold ``marker``."""
    return CameraFrame(np.full((1, 25, 3), marker), np.full((1, 25), 2, np.uint8),
                       np.array([1]), time)


def _pair(**kwargs) -> Synchroniser:
    return Synchroniser(["a", "b"], rate=RATE, **kwargs)


# ----- the same frames as offline -----------------------------------------------------------
def _subset(stream: CameraStream, keep: np.ndarray, shift: float = 0.0) -> CameraStream:
    return CameraStream(stream.name, stream.skeleton, stream.timestamps[keep] + shift,
                        stream.positions[keep], stream.states[keep], stream.body_ids[keep])


@pytest.fixture(scope="module")
def faulty_rig():
    """A simulated front-3 rig whose first camera drops a tenth of its frames and a run of
    eight, whose second runs at 15 Hz, and whose third's clock is 7.25 s further off."""
    from skelfuse.sim.simulate import simulate

    recording = simulate("cmu_131_01", "front-3", "kinect2", 3).recording
    first, second, third = recording.streams()
    rng = np.random.default_rng(11)
    keep = rng.random(first.n_frames) >= 0.1
    keep[100:108] = False
    calibration = recording.calibration
    calibration.cameras[third.name].time_offset -= 7.25
    streams = [_subset(first, keep), _subset(second, np.arange(0, second.n_frames, 2)),
               _subset(third, np.arange(third.n_frames), 7.25)]
    offsets = [calibration.camera(s.name).time_offset for s in streams]
    return streams, offsets


def _azure(session: str):
    from skelfuse.io import read_recording

    recording = read_recording([
        f"master={shared('azure_kinect_dual', f'{session}_master', 'positions_3d.csv')}",
        f"sub={shared('azure_kinect_dual', f'{session}_sub', 'positions_3d.csv')}",
    ])
    return recording.streams()


def _offline_indices(streams, offsets) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Ticks of ``tick_grid`` and the frame ``frames_for_ticks`` picks for each camera at
    each (-1 for none), read back from sources whose frame ``i`` holds the number ``i``."""
    coded = []
    for s in streams:
        def read(start, stop, s=s):
            index = np.arange(start, stop, dtype=np.float64)
            positions = np.broadcast_to(index[:, None, None, None],
                                        (stop - start, *s.positions.shape[1:])).copy()
            return positions, s.states[start:stop]
        coded.append(StreamSource(s.name, s.skeleton, s.timestamps, s.body_ids, read))
    ticks = tick_grid(coded, offsets, 0.0)
    raw = frames_for_ticks(coded, ticks, offsets)
    picked = {}
    for c, s in enumerate(streams):
        first = raw.positions[c][:, 0, 0, 0]
        picked[s.name] = np.where(np.isnan(first), -1, np.nan_to_num(first)).astype(int)
    return ticks, picked


def _feed(streams, offsets, delay: float = 0.0, seed: int = 0, asked: float = 1.0, **kwargs):
    """Push every frame of ``streams`` into a synchroniser, each arriving ``U(0, delay)``
    seconds after its capture (world clock), cameras interleaved in arrival order; ``due``
    after a share ``asked`` of the pushes, ``flush`` at the end. Returns the synchroniser,
    the ticks handed out, the frame index each camera had at each tick, and what it handed
    out."""
    sync = Synchroniser(
        [s.name for s in streams], period=grid_period(streams, 0.0),
        offsets={s.name: o for s, o in zip(streams, offsets, strict=True)},
        tolerances={s.name: default_tolerance(s.timestamps) for s in streams}, **kwargs)
    rng = np.random.default_rng(seed)
    arrivals, which = [], {}
    for s, offset in zip(streams, offsets, strict=True):
        for i, time in enumerate(s.timestamps):
            frame = CameraFrame(s.positions[i], s.states[i], s.body_ids[i], time)
            which[id(frame)] = i
            arrivals.append((time + offset + delay * rng.random(), s.name, frame))
    arrivals.sort(key=lambda a: a[0])
    out = []
    for now, name, frame in arrivals:
        sync.push(name, frame)
        if rng.random() < asked:
            out += sync.due(now)
    out += sync.flush()
    ticks = np.array([t for t, _ in out])
    picked = {s.name: np.array([-1 if f[s.name] is None else which[id(f[s.name])]
                                for _, f in out]) for s in streams}
    return sync, ticks, picked, out


def _assert_same_as_offline(streams, offsets, **kwargs):
    ticks, offline = _offline_indices(streams, offsets)
    sync, live_ticks, live, _ = _feed(streams, offsets, **kwargs)
    np.testing.assert_array_equal(live_ticks, ticks)  # same ticks, to the last bit, once each
    for name in offline:
        np.testing.assert_array_equal(live[name], offline[name], err_msg=name)
    counts = sync.counts
    for name, c in counts.cameras.items():
        assert c.late == c.dropped == 0, (name, c)
        assert c.filled == (offline[name] >= 0).sum()
    return counts


def test_frames_pushed_in_time_order_give_the_offline_framesets(faulty_rig):
    streams, offsets = faulty_rig
    counts = _assert_same_as_offline(streams, offsets)
    # a healthy rig is not held to the deadline: nearly every tick goes out early
    assert counts.early >= 0.9 * counts.ticks


@pytest.mark.parametrize("seed", [1, 2])
def test_frames_shuffled_within_the_deadline_give_the_offline_framesets(faulty_rig, seed):
    streams, offsets = faulty_rig
    # up to 50 ms of network delay each, so frames of one camera overtake each other; the
    # deadline (100 ms) exceeds that plus the widest tolerance (33 ms, the 15 Hz camera)
    _assert_same_as_offline(streams, offsets, delay=0.05, seed=seed, reorder=0.05,
                            deadline=0.1)


def test_what_the_fuser_receives_is_the_offline_input(faulty_rig):
    """Stacked through ``frames_from_frameset`` (what ``Fuser.step`` does), the live framesets
    are the arrays ``frames_for_ticks`` gives offline."""
    streams, offsets = faulty_rig
    sources = [StreamSource.from_stream(s) for s in streams]
    offline = frames_for_ticks(sources, tick_grid(sources, offsets, 0.0), offsets)
    *_, out = _feed(streams, offsets, delay=0.03, seed=5, reorder=0.03)
    names, skeletons = [s.name for s in streams], [s.skeleton for s in streams]
    for k in (0, 57, 101, 104, len(out) - 1):
        time, frameset = out[k]
        live = frames_from_frameset(time, frameset, names, skeletons)
        for c in range(len(streams)):
            b = live.positions[c].shape[1]
            np.testing.assert_array_equal(live.positions[c][0], offline.positions[c][k, :b])
            np.testing.assert_array_equal(live.body_ids[c][0], offline.body_ids[c][k, :b])
            assert b or (offline.body_ids[c][k] < 0).all()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.lists(st.floats(0.02, 0.05), min_size=1, max_size=60), min_size=1,
                max_size=3),
       st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3),
       st.floats(0.0, 0.05), st.floats(0.05, 1.0), st.integers(0, 2**16))
def test_any_arrival_order_and_polling_gives_each_offline_tick_once(steps, offsets, delay,
                                                                   asked, seed):
    """Cameras at irregular rates, clock offsets, network delays up to 50 ms and ``due``
    asked after only some pushes: still every offline tick once, in order, same frames."""
    streams = []
    for c, camera_steps in enumerate(steps):
        stream = make_stream(f"cam{c}", len(camera_steps), seed=c)
        stream.timestamps = 3.0 + np.cumsum(camera_steps)
        streams.append(stream)
    _assert_same_as_offline(streams, offsets[:len(streams)], delay=delay, seed=seed,
                            asked=asked, reorder=0.05, deadline=0.1)


@pytest.mark.parametrize("session", ["01", "02"])
def test_the_real_azure_pair_gives_the_offline_framesets(session):
    streams = _azure(session)
    _assert_same_as_offline(streams, [0.0, 0.0])
    _assert_same_as_offline(streams, [0.0, -0.0123], delay=0.04, reorder=0.04)


# ----- the deadline -------------------------------------------------------------------------
def test_a_tick_goes_out_early_once_every_camera_is_past_it():
    sync = _pair()
    a0, b0 = _frame(0.0), _frame(0.001)
    sync.push("a", a0)
    assert sync.due(0.0) == []  # b may still send a frame for tick 0
    sync.push("b", b0)
    out = sync.due(0.002)  # 98 ms before the deadline: both cameras are at or past tick 0
    assert [t for t, _ in out] == [0.0]
    assert out[0][1]["a"] is a0 and out[0][1]["b"] is b0  # the frames pushed, as they are
    assert sync.counts.early == 1
    sync.push("a", _frame(PERIOD))
    assert sync.due(PERIOD + 0.01) == []  # b is not yet past tick 1
    sync.push("b", _frame(PERIOD + 0.001))
    assert len(sync.due(PERIOD + 0.011)) == 1


def test_a_dead_camera_never_blocks():
    """b stops after its first frame: each later tick comes out on its deadline with b's
    slot empty, and once b has been silent for ``dead_after``, as soon as a is past it."""
    sync = _pair(deadline=0.1, dead_after=0.5)
    sync.push("b", _frame(0.0))
    handed = []
    for k in range(60):
        now = k * PERIOD
        sync.push("a", _frame(now))
        for time, frameset in sync.due(now):
            handed.append((time, now, frameset["b"]))
    times = np.array([t for t, _, _ in handed])
    np.testing.assert_allclose(times, np.arange(times.size) * PERIOD)  # every tick, once
    assert handed[0][2] is not None and all(b is None for _, _, b in handed[1:])
    waited = np.array([now - time for time, now, _ in handed])
    assert (waited[(times > 0.05) & (times < 0.35)] >= 0.1 - PERIOD).all()  # the deadline
    assert (waited[times > 0.5] < 1e-9).all()  # b is taken for dead: no more waiting
    status = sync.status(now=59 * PERIOD)
    assert "b: 1 received, 0 late, 0 dropped, newest frame 2.0 s old" in status


def test_a_camera_that_never_sends_holds_ticks_only_to_their_deadline():
    sync = _pair(dead_after=None)
    for k in range(30):
        sync.push("a", _frame(k * PERIOD))
    assert sync.due(29 * PERIOD) != []  # the ticks older than the deadline
    out = sync.due(10.0)
    assert out and all(f["b"] is None and f["a"] is not None for _, f in out)
    assert sync.counts.ticks == 30 and sync.counts.early == 0
    assert sync.counts.cameras["b"].newest is None and sync.counts.cameras["b"].filled == 0


def test_a_late_frame_is_dropped_and_counted_never_reemitted():
    sync = _pair()
    for k in range(4):
        sync.push("a", _frame(k * PERIOD))
    first = sync.due(3 * PERIOD + 0.1)  # ticks 0..3 on the deadline, b missing
    assert [f["b"] for _, f in first] == [None] * 4
    sync.push("b", _frame(PERIOD))  # b's frame for tick 1, too late
    assert sync.counts.cameras["b"].late == 1 and sync.held == 0
    sync.push("a", _frame(4 * PERIOD))
    sync.push("b", _frame(4 * PERIOD))
    later = sync.due(4 * PERIOD)
    assert [t for t, _ in later] == pytest.approx([4 * PERIOD])  # tick 4 only, 0..3 once
    assert later[0][1]["b"] is not None


def test_frames_out_of_order_within_the_deadline_land_at_their_ticks():
    sync = _pair(reorder=0.05)
    frames = {k: _frame(k * PERIOD + 0.002, marker=k) for k in range(4)}
    for k in (2, 0, 3, 1):  # a's frames arrive shuffled
        sync.push("a", frames[k])
    for k in range(4):
        sync.push("b", _frame(k * PERIOD))
    out = sync.due(3 * PERIOD + 0.01) + sync.flush()
    assert [f["a"] for _, f in out] == [frames[k] for k in range(4)]
    assert sync.counts.cameras["a"].late == 0


def test_the_clock_offset_moves_a_camera_onto_the_world_clock():
    # b's clock reads 100 s more than the world's; its offset takes that back
    sync = _pair(offsets={"b": -100.0})
    for k in range(5):
        sync.push("a", _frame(k * PERIOD, marker=k))
        sync.push("b", _frame(100.0 + k * PERIOD, marker=10 + k))
    out = sync.due(4 * PERIOD) + sync.flush()
    assert [t for t, _ in out] == pytest.approx(np.arange(5) * PERIOD)
    assert [f["b"].positions[0, 0, 0] for _, f in out] == [10, 11, 12, 13, 14]


def test_a_flooding_camera_keeps_the_buffer_bounded():
    sync = _pair(max_frames=64)
    for k in range(10_000):  # a sends 10 000 frames a second, nobody takes ticks
        sync.push("a", _frame(k * 1e-4))
    counts = sync.counts.cameras["a"]
    assert sync.held == 64
    assert counts.overflow == 10_000 - 64 and counts.dropped == counts.overflow
    sync.push("b", _frame(1.0))
    assert sync.due(2.0)  # and the ticks still come, with the frames kept
    assert sync.held <= 2 * 64


def test_flush_hands_out_every_remaining_tick_once():
    sync = _pair()
    for k in range(10):
        sync.push("a", _frame(k * PERIOD))
        sync.push("b", _frame(k * PERIOD + 0.003))
    early = sync.due(5 * PERIOD)
    rest = sync.flush()
    times = [t for t, _ in early + rest]
    assert len(times) == tick_count(0.0, 9 * PERIOD + 0.003, PERIOD) == 10
    assert times == pytest.approx(np.arange(10) * PERIOD)
    assert all(f["a"] is not None and f["b"] is not None for _, f in rest)
    assert sync.flush() == [] and sync.due(100.0) == []


def test_the_grid_starts_at_the_earliest_frame_pushed_before_the_first_tick():
    sync = _pair()
    sync.push("b", _frame(0.5))
    sync.push("a", _frame(0.48))  # earlier, and before any tick was due
    sync.push("b", _frame(0.5 + PERIOD))
    sync.push("a", _frame(0.48 + PERIOD))
    assert sync.due(0.6)[0][0] == 0.48


def test_a_clock_reset_and_a_repeated_frame_are_dropped_and_counted():
    sync = _pair()
    sync.push("a", _frame(10.0))
    sync.push("a", _frame(10.0))  # the same capture twice
    sync.push("a", _frame(2.0))  # the camera's clock went back 8 s
    sync.push("a", _frame(10.0 - 0.05))  # out of order within the deadline: kept
    counts = sync.counts.cameras["a"]
    assert (counts.received, counts.duplicate, counts.backwards, counts.dropped) == (4, 1, 1, 2)
    assert sync.held == 2
    assert "a: 4 received, 0 late, 2 dropped (1 clock reset)" in sync.status()


def test_a_tolerance_is_given_by_the_nominal_period_or_learned():
    sync = Synchroniser(["fast", "slow", "given"], rate=RATE, periods={"fast": 1 / 60},
                        tolerances={"given": 0.004})
    assert sync.tolerance("fast") == pytest.approx(1 / 120)
    assert sync.tolerance("given") == 0.004
    assert sync.tolerance("slow") == pytest.approx(PERIOD / 2)  # before two frames
    for k in range(6):
        sync.push("slow", _frame(k / 15))
    assert sync.tolerance("slow") == pytest.approx(1 / 30)  # half its median step
    # ... so the 15 Hz camera's frames stand for every 30 Hz tick, as offline
    for k in range(11):
        sync.push("fast", _frame(k * PERIOD))
        sync.push("given", _frame(k * PERIOD))
    out = sync.due(1.0)
    assert all(f["slow"] is not None for _, f in out)


def test_bad_input_is_refused_with_one_clear_line():
    sync = _pair()
    with pytest.raises(InputError, match=r"unknown camera 'zed'; the synchroniser's cameras "
                                         r"are a, b"):
        sync.push("zed", _frame(0.0))
    with pytest.raises(InputError, match=r"camera 'a': frame time is nan; expected finite "
                                         r"seconds on the camera's clock"):
        sync.push("a", _frame(float("nan")))
    with pytest.raises(InputError, match="camera 'a': expected a CameraFrame, got dict"):
        sync.push("a", {"time": 0.0})
    with pytest.raises(InputError, match="now must be finite seconds, got inf"):
        sync.due(float("inf"))
    assert sync.counts.cameras["a"].received == 0
    with pytest.raises(InputError, match="one of period .seconds. or rate"):
        Synchroniser(["a"], period=0.1, rate=10.0)
    with pytest.raises(InputError, match=r"offsets names camera 'c', which is not one of the "
                                         r"synchroniser's cameras \(a, b\)"):
        _pair(offsets={"c": 1.0})
    with pytest.raises(InputError, match=r"reorder \(0.5 s\) must not exceed the deadline"):
        _pair(reorder=0.5)
    with pytest.raises(InputError, match="deadline must be more than 0, got -1"):
        _pair(deadline=-1)
    with pytest.raises(InputError, match="distinct camera names"):
        Synchroniser(["a", "a"], rate=RATE)
