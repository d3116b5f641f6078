"""The hub over a stand-in transport: the live parts need only the small interface of
``skelfuse.live.transport``, so an in-memory network runs the node and the hub in one
process, and what the hub published is what its recording replays to."""

from __future__ import annotations

import threading
import time
from collections import deque

import numpy as np

from conftest import framesets
from skelfuse.live.hub import Hub, HubOptions
from skelfuse.live.node import replay
from skelfuse.live.transport import Found
from skelfuse.sinks.memory import MemorySink


class _Inlet:
    def __init__(self, xml: str, samples: deque, channels: int) -> None:
        self.xml, self._samples, self._channels = xml, samples, channels

    def pull(self):
        got = [self._samples.popleft() for _ in range(len(self._samples))]
        if not got:
            return np.empty((0, self._channels), np.float32), np.empty(0)
        return np.stack([v for v, _ in got]), np.array([t for _, t in got])

    def clock_offset(self):
        return 0.0

    def close(self) -> None:
        pass


class _Outlet:
    def __init__(self, network, uid: str) -> None:
        self.network, self.uid = network, uid

    def push(self, sample, timestamp) -> None:
        for samples in self.network.readers.get(self.uid, []):
            samples.append((np.asarray(sample), float(timestamp)))

    def close(self) -> None:
        self.network.streams.pop(self.uid, None)


class MemoryNetwork:
    """A :class:`~skelfuse.live.transport.Transport` inside one process."""

    def __init__(self) -> None:
        self.streams: dict[str, tuple] = {}
        self.readers: dict[str, list[deque]] = {}
        self._lock = threading.Lock()

    def clock(self) -> float:
        return time.monotonic()

    def outlet(self, name, source_id, description, rate):
        with self._lock:
            uid = f"uid-{len(self.streams)}-{name}"
            self.streams[uid] = (name, source_id, description, rate)
        return _Outlet(self, uid)

    def discover(self):
        with self._lock:
            return [Found(name, source, uid, d.channel_count, rate, "memory", uid)
                    for uid, (name, source, d, rate) in self.streams.items()]

    def open(self, found):
        name, source, description, rate = self.streams[found.uid]
        samples: deque = deque(maxlen=1000)
        self.readers.setdefault(found.uid, []).append(samples)
        return _Inlet(description.xml(name, rate, source), samples, description.channel_count)


def test_the_hub_runs_on_any_transport_and_its_recording_replays_exactly(tmp_path):
    from skelfuse.fusion.config import FusionConfig
    from skelfuse.live.recorder import LiveRecorder
    from skelfuse.live.replay import replay as replay_recording
    from skelfuse.sim.simulate import simulate

    recording = simulate("cmu_131_01", "front-3", seed=0).recording
    network = MemoryNetwork()
    config = FusionConfig().with_changes(filter={"fixed_lag": 0})
    memory = MemorySink()
    frames = []
    memory.write = lambda frame, _write=memory.write: (frames.append(frame), _write(frame))
    path = tmp_path / "session.skf"

    def recorder(cameras, calibration, config, skeleton):
        return LiveRecorder(path, cameras, calibration, config, skeleton)

    hub = Hub(network, HubOptions(calibration=recording.calibration, duration=6.0,
                                  config=config), [memory], recorder=recorder)
    node = threading.Thread(target=replay, args=(network, recording),
                            kwargs={"duration": 5.0, "announce": lambda text: None},
                            daemon=True)
    node.start()
    hub.run()
    node.join(5)
    assert hub.ticks > 100 and len(frames) == hub.published
    assert sorted(c.name for c in hub.cameras.values()) == ["cam1", "cam2", "cam3"]
    people = [len(f.person_ids) for f in frames if np.isfinite(f.positions).any()]
    assert people and max(people) == 1
    again = list(replay_recording(path))
    assert len(again) == len(frames)
    for live, replayed in zip(frames, again, strict=True):
        assert live.time == replayed.time
        np.testing.assert_array_equal(live.person_ids, replayed.person_ids)
        np.testing.assert_array_equal(live.positions, replayed.positions)


def test_a_camera_that_joins_late_with_another_skeleton_is_mapped_and_fused():
    """The hub starts with two of three calibrated cameras; the third arrives later as a
    Kinect v1 stream of two body slots: its joints are carried onto the Kinect v2 skeleton
    the session assumed for it, its frames padded to the session's slots, and it is fused."""
    from skelfuse.fusion.config import FusionConfig
    from skelfuse.live.node import NodeCamera, Publisher
    from skelfuse.model.frames import CameraFrame
    from skelfuse.model.skeletons import joint_mapping, map_joints
    from skelfuse.sim.simulate import simulate

    recording = simulate("cmu_131_01", "front-3", seed=0).recording
    network = MemoryNetwork()
    frames = []
    memory = MemorySink()
    memory.write = lambda frame, _write=memory.write: (frames.append(frame), _write(frame))
    hub = Hub(network, HubOptions(calibration=recording.calibration, duration=5.0, wait=0.5,
                                  config=FusionConfig().with_changes(filter={"fixed_lag": 0})),
              [memory])
    to_v1 = joint_mapping("kinect_v2", "kinect_v1")

    def publish():
        start = time.monotonic()
        streams = {name: recording.cameras[name] for name in ("cam1", "cam2", "cam3")}
        outlets = {name: Publisher(network, NodeCamera(name, f"dev-{name}", "kinect_v2", 1, 30))
                   for name in ("cam1", "cam2")}
        i = 0
        while time.monotonic() - start < 4.5:
            if i == 45:  # 1.5 s in: the third camera, a Kinect v1 with two slots
                outlets["cam3"] = Publisher(network, NodeCamera("cam3", "dev-cam3",
                                                                "kinect_v1", 2, 30))
            for name, outlet in outlets.items():
                s = streams[name]
                k = i % s.n_frames
                positions, states = s.positions[k], s.states[k]
                ids = s.body_ids[k]
                if name == "cam3":
                    positions, states = map_joints(positions, states, to_v1)
                    positions = np.concatenate([positions, np.full_like(positions, np.nan)])
                    states = np.concatenate([states, np.zeros_like(states)])
                    ids = np.array([ids[0], -1])
                outlet.push(CameraFrame(positions, states, ids), network.clock())
            i += 1
            time.sleep(1 / 30)

    node = threading.Thread(target=publish, daemon=True)
    node.start()
    hub.run()
    node.join(5)
    cameras = {c.name: c for c in hub.cameras.values()}
    assert set(cameras) == {"cam1", "cam2", "cam3"}
    assert hub.fuser.cameras == ["cam1", "cam2", "cam3"]
    assert cameras["cam3"].layout.skeleton.name == "kinect_v1"
    assert cameras["cam3"].mapping is not None  # v1 joints onto the session's Kinect v2
    assert cameras["cam3"].counts.received > 60
    filled = hub.sync.counts.cameras["cam3"].filled
    assert filled > 60  # its frames stood for ticks
    assert max(len(f.person_ids) for f in frames) == 1


def test_a_retune_reaches_the_running_fusion_keeps_its_tracks_and_replays(tmp_path):
    """``Hub.retune`` from another thread (the viewer's): the next ticks are fused with the
    new configuration by the same fuser (the person keeps the id), the hub says so, and
    the recording replays to exactly what was published, the change at its tick."""
    from skelfuse.fusion.config import FusionConfig
    from skelfuse.live.recorder import LiveRecorder
    from skelfuse.live.replay import replay as replay_recording
    from skelfuse.sim.simulate import simulate

    recording = simulate("cmu_131_01", "front-3", seed=0).recording
    network = MemoryNetwork()
    config = FusionConfig().with_changes(filter={"fixed_lag": 0})
    retuned = config.with_changes(rule={"rule": "average"}, filter={"process_noise": 6.0})
    frames, events, seen = [], [], []
    memory = MemorySink()
    memory.write = lambda frame, _write=memory.write: (frames.append(frame), _write(frame))
    path = tmp_path / "session.skf"

    def recorder(cameras, calibration, config, skeleton):
        return LiveRecorder(path, cameras, calibration, config, skeleton)

    hub = Hub(network, HubOptions(calibration=recording.calibration, duration=6.0,
                                  config=config), [memory], recorder=recorder,
              events=events.append, on_tick=lambda time_, frameset: seen.append(time_))
    node = threading.Thread(target=replay, args=(network, recording),
                            kwargs={"duration": 5.0, "announce": lambda text: None},
                            daemon=True)

    def tune():
        while len(frames) < 60:
            time.sleep(0.01)
        hub.retune(retuned)

    tuner = threading.Thread(target=tune, daemon=True)
    node.start()
    tuner.start()
    hub.run()
    fuser = hub.fuser
    node.join(5)
    tuner.join(5)
    assert fuser.config == retuned
    (event,) = [e for e in events if e["event"] == "retuned"]
    assert 60 <= event["tick"] < hub.ticks - 30
    assert len(seen) == hub.ticks  # the tick watcher saw every tick
    ids = {int(i) for f in frames for i in f.person_ids}
    assert len(ids) == 1  # one person, one track, through the change
    again = list(replay_recording(path))
    assert len(again) == len(frames)
    for live, replayed in zip(frames, again, strict=True):
        np.testing.assert_array_equal(live.positions, replayed.positions)
    # the change mattered: replayed with the first configuration throughout, later frames differ
    unchanged = list(replay_recording(path, config))
    tail = slice(event["tick"] + 5, None)
    assert any(not np.array_equal(a.positions, b.positions) for a, b in
               zip(frames[tail], unchanged[tail], strict=True))


def test_a_person_the_filter_only_predicts_is_not_counted_as_seen():
    """The cameras stop reporting the walker halfway: the filter keeps predicting them for
    up to ``filter.max_prediction``, so the fused output still carries them for a while,
    but the hub's people count, which rests on ``Fuser.people_seen``, drops to 0 at once."""
    from skelfuse.fusion.fuser import Fuser
    from skelfuse.sim.simulate import simulate

    recording = simulate("cmu_131_01", "front-3", seed=0).recording
    fuser = Fuser(recording.camera_names, [s.skeleton for s in recording.streams()],
                  recording.calibration)
    ticks = list(framesets(recording))
    period = float(np.median(np.diff([tick for tick, _ in ticks])))
    gone = len(ticks) // 2
    left = ticks[gone][0]  # the cameras report nobody from then on
    present, seen, times = [], [], []
    for k, (tick, frameset) in enumerate(ticks):
        frame = fuser.step(tick, frameset if k < gone else dict.fromkeys(frameset))
        if frame is not None:
            present.append(int(np.isfinite(frame.positions).any(axis=(1, 2)).sum()))
            seen.append(fuser.people_seen(frame.time - period / 2))
            times.append(frame.time)
    present, seen, times = np.array(present), np.array(seen), np.array(times)
    before, after = times < left - period / 2, times > left
    assert np.all(present[before] == 1) and np.all(seen[before] == 1)
    coasting = after & (present == 1)  # predicted, within filter.max_prediction (0.5 s)
    assert 3 <= coasting.sum() <= 0.5 / period, coasting.sum()
    assert np.all(seen[after] == 0)
