"""The live recorder: a session driven as the hub drives it (frames arriving jittered, some
dropped, ticks on a deadline) is recorded, and the file gives back the frames exactly, the
replay gives exactly the fused frames the hub published, and ``skelfuse fuse`` on it writes
the CSV the hub's CSV sink wrote, byte for byte. A recorder killed mid-session leaves a file
that reads (recovered) up to its last second; a damaged file is one line of InputError."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from skelfuse.errors import InputError
from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.fuser import Fuser
from skelfuse.io.live_file import order_frames, read_live
from skelfuse.io.native import read_native
from skelfuse.live.recorder import LiveRecorder
from skelfuse.live.replay import replay
from skelfuse.model.frames import CameraFrame
from skelfuse.sinks.csv import CsvSink
from skelfuse.sync.synchroniser import Synchroniser

CONFIG = FusionConfig().with_changes(rule={"rule": "average"})


@pytest.fixture(scope="module")
def rig():
    from skelfuse.sim.simulate import simulate

    return simulate("cmu_131_01", "front-3", seed=0).recording


def _arrivals(recording, rng, seconds: float | None = None):
    """``(arrival time, camera, frame)`` of every frame a live hub would receive, in arrival
    order: 5 % dropped, each delayed 5-40 ms, a few swapped in order by the delay."""
    events = []
    for stream in recording.streams():
        frames = stream.n_frames if seconds is None else int(np.searchsorted(
            stream.timestamps, stream.timestamps[0] + seconds))
        for i in range(frames):
            if rng.random() < 0.05:
                continue
            delay = rng.uniform(0.005, 0.04)
            frame = CameraFrame(stream.positions[i], stream.states[i], stream.body_ids[i],
                                float(stream.timestamps[i]))
            events.append((float(stream.timestamps[i]) + delay, stream.name, frame))
    events.sort(key=lambda e: e[0])
    return events


def _live_session(recording, path: Path, rng, csv: Path | None = None, flush_every=0.2):
    """Run a hub: a synchroniser on a deadline with ``due(now)`` at irregular times, the
    fuser stepped per tick, everything recorded. Returns the fused frames published and
    each camera's frames as received."""
    names = recording.camera_names
    fuser = Fuser(names, [s.skeleton for s in recording.streams()], recording.calibration,
                  CONFIG)
    sync = Synchroniser.from_calibration(names, recording.calibration, rate=30.0,
                                         deadline=0.06, reorder=0.03)
    cameras = [(s.name, s.skeleton, s.n_bodies) for s in recording.streams()]
    sink = CsvSink(csv) if csv is not None else None
    if sink is not None:
        sink.open(fuser.skeleton)
    published, received = [], {name: [] for name in names}
    index_of: dict[int, int] = {}
    with LiveRecorder(path, cameras, recording.calibration, CONFIG, fuser.skeleton,
                      metadata={"test": True}, flush_every=flush_every) as rec:

        def publish(frame):
            if frame is not None:
                published.append(frame)
                rec.fused(frame)
                if sink is not None:
                    sink.write(frame)

        def run(ticks):
            for tick_time, frameset in ticks:
                rec.tick(tick_time, [-1 if frameset[n] is None else index_of[id(frameset[n])]
                                     for n in names])
                publish(fuser.step(tick_time, frameset))

        next_poll = 0.0
        for now, name, frame in _arrivals(recording, rng):
            index_of[id(frame)] = rec.frame(name, frame)
            received[name].append(frame)
            sync.push(name, frame)
            if now >= next_poll:
                run(sync.due(now))
                next_poll = now + rng.uniform(0.0, 0.08)
        run(sync.flush())
        publish(fuser.flush())
    if sink is not None:
        sink.close()
    return published, received


def _same_frames(a, b) -> bool:
    return len(a) == len(b) and all(
        x.time == y.time and np.array_equal(x.positions, y.positions, equal_nan=True)
        and np.array_equal(x.person_ids, y.person_ids) for x, y in zip(a, b, strict=True))


@pytest.fixture(scope="module")
def session(rig, tmp_path_factory):
    folder = tmp_path_factory.mktemp("live")
    path, csv = folder / "live.skf", folder / "live.csv"
    published, received = _live_session(rig, path, np.random.default_rng(3), csv)
    return path, csv, published, received


def test_the_file_gives_back_every_frame_as_received(session, rig):
    path, _, _, received = session
    recording = read_native(path)
    assert recording.camera_names == rig.camera_names
    assert recording.metadata["live"]["recovered"] is False
    assert recording.metadata["test"] is True
    assert recording.calibration.to_json() == rig.calibration.to_json()
    for stream in recording.streams():
        frames = sorted(received[stream.name], key=lambda f: f.time)
        assert stream.n_frames == len(frames) > 0
        assert np.array_equal(stream.timestamps, [f.time for f in frames])
        assert np.array_equal(stream.positions, np.stack([f.positions for f in frames]),
                              equal_nan=True)
        assert np.array_equal(stream.states, np.stack([f.states for f in frames]))
        assert np.array_equal(stream.body_ids, np.stack([f.body_ids for f in frames]))


def test_the_replay_is_exactly_what_the_hub_published(session):
    path, _, published, _ = session
    data = read_live(path)
    assert _same_frames(data.fused_frames(), published)
    assert _same_frames(list(replay(path)), published)


def test_fuse_on_a_live_recording_writes_the_hubs_csv(session, tmp_path, capsys):
    from skelfuse.commands.main import main

    path, csv, _, _ = session
    out = tmp_path / "fused.csv"
    assert main(["fuse", str(path), "-o", str(out)]) == 0
    assert out.read_bytes() == csv.read_bytes()
    assert "live recording" in capsys.readouterr().err
    # another parameter changes the output: the flags do apply on top of the stored config
    other = tmp_path / "other.csv"
    assert main(["fuse", str(path), "-o", str(other), "--rule", "best-camera"]) == 0
    assert other.read_bytes() != csv.read_bytes()


def test_info_and_convert_read_a_live_recording(session, tmp_path, capsys):
    from skelfuse.commands.main import main

    path = session[0]
    assert main(["info", str(path)]) == 0
    assert main(["convert", str(path), "-o", str(tmp_path / "cams.csv")]) == 0


def test_frames_out_of_order_are_sorted_and_the_ticks_follow():
    times = np.array([0.0, 2.0, 1.0, 2.0, 3.0])
    used = np.array([False, False, True, True, False])
    keep, index = order_frames(times, used)
    assert keep.tolist() == [0, 2, 3, 4]  # of the two at 2.0, the one a tick took
    assert index.tolist() == [0, 2, 1, 2, 3]


def test_the_recorder_refuses_what_it_cannot_store(rig, tmp_path):
    stream = rig.streams()[0]
    cameras = [(s.name, s.skeleton, s.n_bodies) for s in rig.streams()]
    with LiveRecorder(tmp_path / "r.skf", cameras, rig.calibration, CONFIG, "kinect_v2") as rec:
        good = CameraFrame(stream.positions[0], stream.states[0], stream.body_ids[0], 1.0)
        with pytest.raises(InputError, match="unknown camera"):
            rec.frame("nobody", good)
        with pytest.raises(InputError, match="finite"):
            rec.frame(stream.name, CameraFrame(good.positions, good.states, good.body_ids))
        with pytest.raises(InputError, match="expected positions"):
            rec.frame(stream.name, CameraFrame(good.positions[:, :3], good.states,
                                               good.body_ids, 1.0))
        assert rec.frame(stream.name, good) == 0
        with pytest.raises(InputError, match="names frames"):
            rec.tick(0.0, [1, -1, -1])
        rec.tick(0.0, [0, -1, -1])
    data = read_live(tmp_path / "r.skf")
    assert data.chosen.tolist() == [[0, -1, -1]]


_CHILD = textwrap.dedent("""
    import signal, sys, time
    import numpy as np
    from skelfuse.fusion.config import FusionConfig
    from skelfuse.live.recorder import LiveRecorder
    from skelfuse.model.frames import CameraFrame, FusedFrame
    from skelfuse.sim.simulate import simulate

    class Terminated(Exception):
        pass

    def terminate(*_):
        raise Terminated
    signal.signal(signal.SIGTERM, terminate)
    recording = simulate("cmu_131_01", "front-3", seed=0).recording
    streams = recording.streams()
    cameras = [(s.name, s.skeleton, s.n_bodies) for s in streams]
    rec = LiveRecorder(sys.argv[1], cameras, recording.calibration, FusionConfig(),
                       "kinect_v2", flush_every=0.5)
    try:
        begin = time.monotonic()
        for i in range(10**9):
            t = i / 30
            k = i % streams[0].n_frames
            chosen = [rec.frame(s.name, CameraFrame(s.positions[k], s.states[k],
                                                    s.body_ids[k], t)) for s in streams]
            rec.tick(t, chosen)
            rec.fused(FusedFrame(t, np.zeros((1, 25, 3)) + t, np.array([7])))
            if i == 5:
                print("recording", flush=True)
            time.sleep(max(0.0, begin + t + 1 / 30 - time.monotonic()))
    finally:
        rec.close(sys.exc_info()[1])
""")


def _child(path: Path) -> subprocess.Popen:
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE,
                             text=True)
    assert child.stdout.readline().strip() == "recording"
    return child


def test_a_killed_recorder_leaves_a_file_readable_to_its_last_second(tmp_path, caplog):
    path = tmp_path / "killed.skf"
    child = _child(path)
    time.sleep(2.5)
    child.send_signal(signal.SIGKILL)
    child.wait()
    with pytest.raises(zipfile.BadZipFile):
        zipfile.ZipFile(path)  # no central directory: a plain ZIP reader refuses it
    recording = read_native(path)
    assert "recovered an unfinished live recording" in caplog.text
    assert recording.metadata["live"]["recovered"] is True
    newest = recording.streams()[0].timestamps[-1]
    assert 1.2 <= newest <= 2.6  # lost at most about a flush (0.5 s) of the ~2.5 s
    data = read_live(path)
    assert data.chosen.shape[0] > 30 and (data.chosen >= 0).all()
    assert len(data.fused_frames()) == data.chosen.shape[0]
    frames = list(replay(data))
    assert len(frames) == data.chosen.shape[0]  # the default one-frame lag, then flush


def test_a_terminated_recorder_leaves_a_complete_file(tmp_path):
    path = tmp_path / "terminated.skf"
    child = _child(path)
    time.sleep(1.0)
    child.send_signal(signal.SIGTERM)
    child.wait(timeout=30)
    with zipfile.ZipFile(path) as archive:  # a whole ZIP again
        assert archive.testzip() is None
    data = read_live(path)
    assert data.recovered is False and data.chosen.shape[0] >= 20


def test_damaged_recordings_are_one_line_of_input_error(session, tmp_path):
    from skelfuse.commands.main import main

    whole = session[0].read_bytes()
    rng = np.random.default_rng(0)
    cuts = [0, 10, 100, len(whole) // 2, len(whole) - 30, *rng.integers(0, len(whole), 5)]
    for cut in cuts:
        damaged = tmp_path / f"cut{cut}.skf"
        damaged.write_bytes(whole[:cut])
        for read in (read_native, read_live):
            with pytest.raises(InputError, match=str(damaged)):
                read(damaged)
    garbage = tmp_path / "garbage.skf"
    garbage.write_bytes(b"PK\x03\x04" + bytes(rng.integers(0, 256, 5000, dtype=np.uint8)))
    with pytest.raises(InputError, match="garbage.skf"):
        read_native(garbage)
    assert main(["info", str(garbage)]) == 2


def test_truncated_journals_read_up_to_their_last_whole_chunk(rig, tmp_path):
    path = tmp_path / "journal.skf"
    stream = rig.streams()[0]
    cameras = [(s.name, s.skeleton, s.n_bodies) for s in rig.streams()]
    rec = LiveRecorder(path, cameras, rig.calibration, CONFIG, "kinect_v2", flush_every=60)
    for i in range(20):
        rec.frame(stream.name, CameraFrame(stream.positions[i], stream.states[i],
                                           stream.body_ids[i], i / 30))
        if i % 5 == 4:
            rec._flush()  # four chunks of five frames
    journal = path.read_bytes()
    rec._stop.set()  # left unfinished, as a kill leaves it
    rec._thread.join()
    for cut in range(200, len(journal), max(1, len(journal) // 40)):
        damaged = tmp_path / "cut.skf"
        damaged.write_bytes(journal[:cut])
        try:
            recording = read_native(damaged)
        except InputError as error:
            assert str(damaged) in str(error)
            continue
        assert recording.streams()[0].n_frames % 5 == 0
    os.remove(tmp_path / "cut.skf")
