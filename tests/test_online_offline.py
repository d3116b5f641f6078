"""One code path online and offline: a session of ``Fuser.step`` calls gives exactly what
``Fuser.run`` gives over the same recording, for every filter, with and without the
one-frame fixed lag."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import framesets
from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.fuser import Fuser
from skelfuse.fusion.observe import CameraFrame, frames_from_recording
from skelfuse.model.frames import FusedChunk, PoseCollector
from skelfuse.sim.simulate import simulate

FILTERS = {
    "kalman": {"filter": {"kind": "kalman"}},
    "particle": {"filter": {"kind": "particle"}, "particles": {"count": 200}},
    "holt": {"filter": {"kind": "holt"}},
    "one-euro": {"filter": {"kind": "one-euro"}},
    "none": {"filter": {"kind": "none"}},
}

#: Offline bone lengths as online learns them (``run`` otherwise first learns them from the
#: whole recording, which ``step`` cannot: test_bone_lengths.py)
RUNNING = {"lengths": "running"}


@pytest.fixture(scope="module")
def thesis90():
    """Two people on the thesis's two cameras at 90 degrees: ids, labels and a camera that
    sees backs all take part."""
    return simulate("cmu_131_01", "thesis-90", "kinect2", 5, people=2).recording


def raw_ticks(recording) -> np.ndarray:
    return frames_from_recording(recording, recording.calibration).tick_times


def _stepped(fuser: Fuser, recording) -> tuple[list, object]:
    """Every fused frame a session of steps returns, gathered as ``run`` gathers chunks."""
    collector = PoseCollector(fuser.skeleton)
    frames = [fuser.step(time, frameset) for time, frameset in framesets(recording)]
    while (last := fuser.flush()) is not None:  # the ticks held for the lag
        frames.append(last)
    frames.append(None)
    for frame in frames:
        if frame is not None:
            collector.add(FusedChunk(np.array([frame.time]), frame.positions[None],
                                     frame.person_ids[None]))
    return frames, collector.sequence()


@pytest.mark.parametrize(("kind", "lag"), [(kind, lag) for kind in FILTERS for lag in (0, 1)]
                         + [("kalman", 3), ("particle", 3)])
def test_steps_give_exactly_what_run_gives(thesis90, kind, lag):
    config = FusionConfig().with_changes(**FILTERS[kind]).with_changes(
        filter={"fixed_lag": lag}, constraints=RUNNING)
    fuser = Fuser(thesis90.camera_names, [s.skeleton for s in thesis90.streams()],
                  thesis90.calibration, config)
    offline = fuser.run(thesis90)
    fuser.reset()
    frames, online = _stepped(fuser, thesis90)
    # with the lag the first steps have nothing final yet, and flush hands over the last
    assert all(frame is None for frame in frames[:lag])
    assert frames[lag] is not None
    held = [frame for frame in frames[len(raw_ticks(thesis90)):] if frame is not None]
    assert len(held) == lag  # flush hands over every tick held, one per call
    assert fuser.flush() is None and fuser.flush_all() == []
    fuser.reset()  # flush_all hands over the same ticks at once
    steps = [fuser.step(time, frameset) for time, frameset in framesets(thesis90)]
    assert [f.time for f in fuser.flush_all()] == [f.time for f in held]
    assert [f is None for f in steps] == [f is None for f in frames[:len(steps)]]
    np.testing.assert_array_equal(online.timestamps, offline.timestamps)
    np.testing.assert_array_equal(online.person_ids, offline.person_ids)
    np.testing.assert_array_equal(online.positions, offline.positions)
    assert np.isfinite(offline.positions).mean() > 0.5  # the comparison is not of empties


def test_the_unfiltered_kind_reports_the_fused_measurement(thesis90):
    """'none' is a real branch: each tick's estimate is that tick's reports fused, with no
    motion model, so a camera's jump shows at once (no filter lag)."""
    config = FusionConfig().with_changes(filter={"kind": "none", "fixed_lag": 0})
    none = Fuser(thesis90.camera_names, [s.skeleton for s in thesis90.streams()],
                 thesis90.calibration, config).run(thesis90)
    kalman = Fuser(thesis90.camera_names, [s.skeleton for s in thesis90.streams()],
                   thesis90.calibration,
                   FusionConfig().with_changes(filter={"fixed_lag": 0})).run(thesis90)
    # frame-to-frame motion: the filter smooths, the unfiltered estimate does not
    def jitter(seq):
        return np.nanmedian(np.linalg.norm(np.diff(seq.positions[:, 0], axis=0), axis=-1))
    assert jitter(none) > jitter(kalman)


# ----- retuning a running fuser --------------------------------------------------------------

RETUNES = {
    "noise and gates": {"filter": {"process_noise": 3.0}, "outliers": {"gate": 20.0}},
    "rule": {"rule": {"rule": "weighted-average"}},
    "constraints off": {"constraints": {"enabled": False}},
    "motion model": {"filter": {"motion": "zero-velocity"}},
    "more people": {"association": {"max_people": 8}},
    "to particles": {"filter": {"kind": "particle"}, "particles": {"count": 300}},
}


@pytest.mark.parametrize("change", list(RETUNES))
def test_a_retuned_fuser_keeps_its_people_without_a_jump(thesis90, change):
    """Mid-stream, ``set_config`` changes the parameters: from then on the output follows
    the new ones, but nobody's id changes and no joint jumps at the switch."""
    cameras, skeletons = thesis90.camera_names, [s.skeleton for s in thesis90.streams()]
    config = FusionConfig().with_changes(filter={"fixed_lag": 0})
    steady = Fuser(cameras, skeletons, thesis90.calibration, config)
    retuned = Fuser(cameras, skeletons, thesis90.calibration, config)
    ticks = list(framesets(thesis90))
    switch = len(ticks) // 2
    before, after = [], []
    for k, (time, frameset) in enumerate(ticks):
        if k == switch:
            retuned.set_config(config.with_changes(**RETUNES[change]))
            assert retuned.config == config.with_changes(**RETUNES[change])
        a, b = steady.step(time, frameset), retuned.step(time, frameset)
        np.testing.assert_array_equal(a.person_ids, b.person_ids)  # nobody is renamed
        if switch - 1 <= k <= switch + 1:
            before.append(a.positions)
            after.append(b.positions)
    assert len(after[1]) == 2  # both people are there at the switch
    # at the switch and the tick after, the retuned estimate is where the steady one is
    for steady_pose, new_pose in zip(before[1:], after[1:], strict=True):
        gap = np.linalg.norm(steady_pose - new_pose, axis=-1)
        assert np.nanmax(gap) < 0.1, change
        assert np.nanmedian(gap) < 0.02, change
    # and the retuned fuser moves as far from one tick to the next as the people do
    step = np.linalg.norm(after[2] - after[1], axis=-1)
    usual = np.linalg.norm(before[2] - before[1], axis=-1)
    assert np.nanmax(step) < np.nanmax(usual) + 0.05, change


def test_a_retune_changes_what_follows(thesis90):
    """The new parameters do take effect: after a switch to the plain average the output
    differs from the untouched fuser's."""
    cameras, skeletons = thesis90.camera_names, [s.skeleton for s in thesis90.streams()]
    config = FusionConfig().with_changes(filter={"fixed_lag": 0})
    retuned = Fuser(cameras, skeletons, thesis90.calibration, config)
    steady = Fuser(cameras, skeletons, thesis90.calibration, config)
    ticks = list(framesets(thesis90))
    switch = len(ticks) // 3
    differ = False
    for k, (time, frameset) in enumerate(ticks):
        if k == switch:
            retuned.set_config(config.with_changes(rule={"rule": "average"}))
        a, b = steady.step(time, frameset), retuned.step(time, frameset)
        if k > switch + 5 and not np.allclose(a.positions, b.positions, equal_nan=True):
            differ = True
    assert differ


# ----- frames one at a time, stamped on each camera's clock ------------------------------------

def test_frames_pushed_one_at_a_time_give_what_run_gives(thesis90):
    """Live, frames arrive one by one on each camera's own clock, a little out of order; the
    fuser applies the clock offsets, groups them into ticks and fuses them: the same
    estimates as ``run`` over the recording."""
    from skelfuse.sync import default_tolerance, grid_period

    cameras, skeletons = thesis90.camera_names, [s.skeleton for s in thesis90.streams()]
    fuser = Fuser(cameras, skeletons, thesis90.calibration,
                  FusionConfig().with_changes(constraints=RUNNING))
    offline = fuser.run(thesis90)
    fuser.reset()
    streams = thesis90.streams()
    fuser.listen(period=grid_period(streams, 0.0), deadline=0.2, reorder=0.05,
                 tolerances={s.name: default_tolerance(s.timestamps) for s in streams})
    arrivals = []  # (arrival time on the world clock, camera, frame)
    rng = np.random.default_rng(1)
    for stream in streams:
        offset = thesis90.calibration.camera(stream.name).time_offset
        for t in range(stream.n_frames):
            frame = CameraFrame(stream.positions[t], stream.states[t], stream.body_ids[t],
                                time=float(stream.timestamps[t]))
            delay = rng.uniform(0.0, 0.04)  # network jitter: frames overtake each other
            arrivals.append((stream.timestamps[t] + offset + delay, stream.name, frame))
    arrivals.sort(key=lambda a: a[0])
    collector = PoseCollector(fuser.skeleton)
    frames = []
    for now, camera, frame in arrivals:
        fuser.push(camera, frame)
        frames += fuser.poll(now)
    frames += fuser.finish()
    for frame in frames:
        collector.add(FusedChunk(np.array([frame.time]), frame.positions[None],
                                 frame.person_ids[None]))
    online = collector.sequence()
    np.testing.assert_array_equal(online.timestamps, offline.timestamps)
    np.testing.assert_array_equal(online.positions, offline.positions)
