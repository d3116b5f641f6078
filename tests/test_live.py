"""The live hub with real processes on loopback: camera nodes publish, ``skelfuse live``
fuses on a deadline, and each fault of the issue (a node killed, back, frozen; two streams of
one device; malformed streams; clocks far off; a flood) leaves it fusing the rest."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from live_processes import Command, clock, people_in, tick_gaps, write_rig

pytest.importorskip("pylsl", reason="the live extra (pylsl) is not installed")

#: Seconds a camera may stay silent before the hub calls it lost (the hub's default).
STALL = 0.2
#: Slack for the hub's loop and a busy two-core machine on top of a stated bound.
SLACK = 0.06


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """A simulated three-camera rig (front-3, one person), a file per camera."""
    from skelfuse.sim.simulate import simulate

    folder = tmp_path_factory.mktemp("rig")
    result = simulate("cmu_131_01", "front-3", seed=0)
    return {"skf": write_rig(result.recording, folder),
            "calibration": folder / "calibration.json",
            "recording": result.recording, "folder": folder}


def _nodes(rig, *names, extra=()):
    return {name: _node(rig, name, *extra) for name in names}


def _node(rig, name, *extra):
    return Command("node", rig["skf"], "--camera", name, "--loop", *extra)


def _hub(rig, tmp_path, seconds, *extra):
    return Command("live", "--calibration", rig["calibration"], "--duration", seconds,
                   "--status-json", "--csv", tmp_path / "live.csv", *extra)


def _stop(*commands):
    for command in commands:
        if isinstance(command, dict):
            _stop(*command.values())
        else:
            command.stop()


def _fusing(hub):
    return hub.events("fusing")


def _end_when(hub, condition, timeout: float) -> int:
    """Stop the hub (``hub.stop``) as soon as ``condition()`` holds, or let it run to its
    ``--duration`` (at most ``timeout`` s): a slow machine gets the whole run, as before,
    and the test's assertions decide; its exit status. A test stops its hub once what it
    waits for has happened, so ``--duration`` only bounds a test that goes wrong."""
    end = time.monotonic() + timeout
    while hub.process.poll() is None and time.monotonic() < end:
        if condition():
            return hub.stop(40)
        time.sleep(0.05)
    return hub.finish(40)


def _newest(hub, ticks: int = 0) -> dict | None:
    """The hub's newest status, once it has fused more than ``ticks`` ticks."""
    statuses = hub.statuses()
    if not statuses or statuses[-1]["fused"]["ticks"] <= ticks:
        return None
    return statuses[-1]


def _all_live(hub, ticks: int = 0, rate: float = 0.0):
    """The newest status, once every camera in it is live at more than ``rate`` Hz and the
    hub has fused more than ``ticks`` ticks."""
    last = _newest(hub, ticks)
    cameras = [] if last is None else last["cameras"]
    ready = cameras and all(c["state"] == "live" and c["rate"] > rate for c in cameras)
    return last if ready else None


def test_hub_started_first_fuses_nodes_that_come_later(rig, tmp_path):
    hub = _hub(rig, tmp_path, 14)
    try:
        time.sleep(1.5)  # the hub waits for streams that do not exist yet
        nodes = _nodes(rig, "cam1", "cam2")
        hub.wait_for(lambda: _fusing(hub), 20, "the hub starts fusing")
        time.sleep(2.0)
        late = _nodes(rig, "cam3")  # a node added to a running fusion
        hub.wait_for(lambda: hub.events("found", camera="cam3"), 10, "cam3 is found")
        def ready():
            last = _all_live(hub, 230, 20)
            return last is not None and len(last["cameras"]) == 3

        assert _end_when(hub, ready, 40) == 0, hub.stderr()
    finally:
        _stop(hub, nodes, late)
    last = hub.statuses()[-1]
    states = {c["camera"]: c for c in last["cameras"]}
    assert set(states) == {"cam1", "cam2", "cam3"}
    assert all(c["state"] == "live" and c["rate"] > 20 for c in states.values()), states
    counts = [s["fused"]["people"] for s in hub.statuses()]
    assert last["fused"]["people"] == 1, (counts, people_in(tmp_path / "live.csv"),
                                          hub.stderr())
    gaps = tick_gaps(tmp_path / "live.csv")
    assert len(gaps) > 200 and np.median(gaps) == pytest.approx(1 / 30, abs=2e-3)


def test_a_killed_node_is_lost_at_once_and_readmitted_when_it_returns(rig, tmp_path):
    nodes = _nodes(rig, "cam1", "cam2", "cam3")
    hub = _hub(rig, tmp_path, 16)
    try:
        hub.wait_for(lambda: _fusing(hub), 30, "the hub starts fusing")
        hub.wait_for(lambda: _all_live(hub), 10, "every camera live")
        killed = nodes["cam2"].signal(signal.SIGKILL)
        lost = hub.wait_for(lambda: hub.events("lost", camera="cam2"), 5, "cam2 lost")[0]
        time.sleep(2.0)
        restarted = clock()
        nodes["cam2"] = _node(rig, "cam2")
        back = hub.wait_for(lambda: hub.events("live", camera="cam2"), 15, "cam2 back")[0]
        published = nodes["cam2"].wait_for(lambda: [t for t, line in nodes["cam2"].errors
                                                    if "origin" in line], 10, "node starts")
        assert hub.stop(40) == 0, hub.stderr()
    finally:
        _stop(hub, nodes)
    # lost within the stall timeout of the last sample, which came before the kill
    assert lost["time"] - killed <= STALL + SLACK
    assert lost["time"] - lost["last_sample"] == pytest.approx(STALL, abs=SLACK)
    # re-admitted within 2 s of the restarted node publishing (its start-up aside)
    assert back["time"] - max(published[0], restarted) <= 2.0
    # the others kept being fused: no tick missing around the kill
    times = np.unique(np.loadtxt(tmp_path / "live.csv", delimiter=",", skiprows=1,
                                 usecols=1))
    around = times[(times > killed - 1) & (times < killed + 2)]
    assert len(around) > 60 and np.diff(around).max() <= 2.5 / 30


def test_a_frozen_node_counts_as_lost_after_the_stall_timeout(rig, tmp_path):
    nodes = _nodes(rig, "cam1", "cam2")
    hub = _hub(rig, tmp_path, 10, "--camera", "cam1", "--camera", "cam2")
    try:
        hub.wait_for(lambda: hub.events("fusing"), 30, "the hub starts fusing")
        time.sleep(1.0)
        frozen = nodes["cam1"].signal(signal.SIGSTOP)
        lost = hub.wait_for(lambda: hub.events("lost", camera="cam1"), 5, "cam1 lost")[0]
        time.sleep(1.0)
        nodes["cam1"].signal(signal.SIGCONT)
        hub.wait_for(lambda: hub.events("live", camera="cam1"), 5, "cam1 live again")
        assert hub.stop(40) == 0, hub.stderr()
    finally:
        nodes["cam1"].signal(signal.SIGCONT)
        _stop(hub, nodes)
    assert lost["time"] - frozen <= STALL + SLACK
    assert hub.events("lost", camera="cam2") == []


def test_two_streams_of_one_device_are_refused(rig, tmp_path):
    nodes = _nodes(rig, "cam1", "cam2")
    hub = _hub(rig, tmp_path, 8)
    try:
        hub.wait_for(lambda: hub.events("found", camera="cam1"), 30, "cam1 found")
        twin = _node(rig, "cam1")  # the same source id
        warning = hub.wait_for(lambda: hub.events("warning", key="refused"), 10,
                               "the twin refused")[0]
        assert hub.stop(40) == 0, hub.stderr()
    finally:
        _stop(hub, nodes, twin)
    assert warning["stream"] == "cam1"
    assert "source id" in hub.stderr() and "refused" in hub.stderr()
    assert len(hub.events("found", camera="cam1")) == 1


def _outlet(pylsl, name: str, channels: list[dict], source: str, count: int | None = None):
    count = count or max(1, len(channels))
    info = pylsl.StreamInfo(name, "MoCap", count, 30, pylsl.cf_float32, source)
    if channels:
        listed = info.desc().append_child("channels")
        for entry in channels:
            channel = listed.append_child("channel")
            for key, value in entry.items():
                channel.append_child_value(key, value)
    return pylsl.StreamOutlet(info)


def _camera_outlet(pylsl, name: str, source: str):
    """An outlet described as skelfuse's node describes a one-body Kinect v2 camera; its
    layout."""
    from skelfuse.live.layout import describe

    good = describe("kinect_v2", 1)
    return _outlet(pylsl, name, list(good.channels), source), good.layout(name)


def _pushed_session(hub, seconds: float, push, *others, done=None) -> None:
    """Call ``push(i)`` at 30 Hz for ``seconds``, until the hub exits or until ``done(hub)``
    (then the hub is stopped), and the hub must end with status 0; the hub and ``others``
    are stopped whatever happens."""
    try:
        end = time.monotonic() + seconds
        i = 0
        while time.monotonic() < end and hub.process.poll() is None:
            push(i)
            i += 1
            if done is not None and i % 15 == 0 and done(hub):
                hub.signal(signal.SIGTERM)
                break
            time.sleep(1 / 30)
        assert hub.finish(40) == 0, hub.stderr()
    finally:
        _stop(hub, *others)


def _camera_status(hub, name: str, ticks: int) -> dict | None:
    """Camera ``name`` in the newest status, once the hub has fused more than ``ticks``."""
    last = _newest(hub, ticks)
    return None if last is None else {c["camera"]: c for c in last["cameras"]}.get(name)


def _frame(stream, i: int):
    """Frame ``i`` of ``stream`` (round and round) as a one-body camera frame."""
    from skelfuse.model.frames import CameraFrame

    k = i % stream.n_frames
    return CameraFrame(stream.positions[k], stream.states[k], np.array([1]))


def test_malformed_streams_get_one_warning_each_and_the_hub_goes_on(rig, tmp_path):
    """No description, an unknown joint, a description that disagrees with the channel
    count, and a well-described camera sending NaN and infinities, beside a good node."""
    import pylsl

    from skelfuse.live.layout import describe, encode

    nodes = _nodes(rig, "cam1")
    good = describe("kinect_v2", 1)
    outlets = [
        _outlet(pylsl, "bare", [], "t-bare"),
        _outlet(pylsl, "tail", [{"type": "PositionX", "marker": "Tail"}] * 3, "t-tail"),
        _outlet(pylsl, "short", list(good.channels)[:10], "t-short", good.channel_count),
    ]
    # cam2 of the calibration, but its values are NaN and infinite in places
    nan_outlet, layout = _camera_outlet(pylsl, "cam2", "t-nan")
    stream = rig["recording"].cameras["cam2"]

    def push(i):
        sample = encode(layout, _frame(stream, i))
        sample[layout.position[0, 3, 0]] = np.inf
        sample[layout.confidence[0, 4]] = np.nan
        nan_outlet.push_sample(sample, pylsl.local_clock())
        for outlet in outlets:
            outlet.push_sample(np.zeros(outlet.channel_count, np.float32))

    def done(hub):
        cam2 = _camera_status(hub, "cam2", 130)
        return (cam2 is not None and cam2["state"] == "live" and cam2["bad_values"] > 100
                and len(hub.events("warning", key="refused")) == 3)

    hub = _hub(rig, tmp_path, 9)
    _pushed_session(hub, 11, push, nodes, done=done)
    warnings = hub.events("warning")
    refused = {w["stream"] for w in warnings if w["key"] == "refused"}
    assert refused == {"bare", "tail", "short"}, hub.stderr()
    assert len(hub.events("warning", key="values", camera="cam2")) == 1
    text = hub.stderr()
    assert "no channel description" in text and "unknown joint name 'Tail'" in text
    assert "describes 10 channels but carries" in text
    status = {c["camera"]: c for c in hub.statuses()[-1]["cameras"]}
    assert status["cam2"]["state"] == "live" and status["cam2"]["bad_values"] > 100
    # still fusing (cam2's frames here are not in step with cam1's node: maybe two people)
    assert hub.statuses()[-1]["fused"]["people"] >= 1
    assert len(tick_gaps(tmp_path / "live.csv")) > 100


def test_timestamps_far_off_the_hub_clock_are_dropped_and_counted(rig, tmp_path):
    import pylsl

    from skelfuse.live.layout import encode

    nodes = _nodes(rig, "cam1")
    outlet, layout = _camera_outlet(pylsl, "cam3", "t-off")
    stream = rig["recording"].cameras["cam3"]

    def push(i):
        outlet.push_sample(encode(layout, _frame(stream, i)), pylsl.local_clock() + 5.0)

    def done(hub):
        cam3 = _camera_status(hub, "cam3", 130)
        return cam3 is not None and cam3["off_clock"] > 100

    hub = _hub(rig, tmp_path, 8)
    _pushed_session(hub, 10, push, nodes, done=done)  # stamped 5 s ahead of the hub
    assert len(hub.events("warning", key="clock", camera="cam3")) == 1
    status = {c["camera"]: c for c in hub.statuses()[-1]["cameras"]}
    assert status["cam3"]["off_clock"] == status["cam3"]["received"] > 100
    assert status["cam1"]["off_clock"] == 0
    assert len(tick_gaps(tmp_path / "live.csv")) > 100


def test_a_node_pushing_at_300_hz_keeps_memory_bounded_and_newest_frames_used(rig, tmp_path):
    nodes = _nodes(rig, "cam1", extra=("--speed", "10"))  # 30 Hz recording at 300 Hz
    nodes.update(_nodes(rig, "cam2"))
    hub = _hub(rig, tmp_path, 12)
    try:
        assert hub.finish(60) == 0, hub.stderr()
    finally:
        _stop(hub, nodes)
    statuses = hub.statuses()
    fast = [{c["camera"]: c for c in s["cameras"]}.get("cam1") for s in statuses[-6:]]
    assert all(c is not None and c["rate"] > 200 for c in fast), fast
    assert all(c["latency_ms"] < 50 for c in fast)  # fresh frames, not a backlog
    held = [s["fused"]["held"] for s in statuses[-6:]]
    rss = [s["fused"]["rss_mb"] for s in statuses[2:]]
    assert max(held) <= 2 * 256  # the synchroniser's bound per camera
    assert rss[-1] - rss[0] < 20, rss  # no growth over the run


def _websocket_frames(url: str, count: int) -> list[dict]:
    """The hello and ``count`` frames of the hub's WebSocket feed."""
    import asyncio

    import aiohttp

    async def receive():
        async with aiohttp.ClientSession() as session, session.ws_connect(url) as ws:
            got = []
            async for message in ws:
                got.append(message.json())
                if len(got) > count:
                    return got
            return got

    return asyncio.run(asyncio.wait_for(receive(), 20))


def test_a_live_session_streams_records_and_fuse_reproduces_it(rig, tmp_path):
    """The fused LSL stream and the WebSocket feed carry the person while the hub runs;
    after SIGTERM the CSV and the recording are complete, and ``skelfuse fuse`` on the
    recording writes the live CSV byte for byte."""
    import pylsl

    from skelfuse.commands.main import main
    from skelfuse.live.layout import decode, parse_layout

    nodes = _nodes(rig, "cam1", "cam2", "cam3")
    hub = Command("live", "--calibration", rig["calibration"], "--status-json", "--csv",
                  tmp_path / "live.csv", "--record", tmp_path / "live.skf", "--websocket", "0")
    try:
        hub.wait_for(lambda: hub.events("fusing"), 30, "the hub starts fusing")
        url = hub.wait_for(lambda: [t.split(" ", 1)[1] for _, t in hub.lines
                                    if t.startswith("websocket: ")], 10, "the feed's URL")[0]
        assert url.startswith("ws://127.0.0.1:")
        feed = _websocket_frames(url, 10)
        found = pylsl.resolve_byprop("name", "skelfuse", minimum=1, timeout=5)
        assert found, "the fused stream is published"
        inlet = pylsl.StreamInlet(found[0], processing_flags=0)
        info = inlet.info(timeout=5)
        inlet.open_stream(timeout=5)
        time.sleep(1.5)
        samples, stamps = inlet.pull_chunk(timeout=0.0, max_samples=1000)
        time.sleep(2.0)
        stopped = hub.signal(signal.SIGTERM)
        assert hub.finish(20) == 0, hub.stderr()
        assert clock() - stopped < 5
    finally:
        _stop(hub, nodes)
    # the WebSocket feed
    assert feed[0]["type"] == "hello" and feed[0]["joints"][0] == "SpineBase"
    people = [f["people"] for f in feed[1:]]
    assert all(f["type"] == "frame" for f in feed[1:]) and all(len(p) == 1 for p in people)
    assert sum(j is not None for j in people[-1][0]["joints"]) >= 20
    # the fused LSL stream: the description of INTERFACES.md, world frame, one slot per person
    layout = parse_layout(info.as_xml(), info.channel_count(), stream="skelfuse")
    assert layout.metadata["coordinates"] == "world" and layout.n_slots == 6
    positions, _, ids, _ = decode(layout, np.asarray(samples))
    assert len(stamps) >= 20 and np.all(np.diff(stamps) > 0)
    assert (ids[:, 0] >= 1).all() and (ids[:, 1:] == -1).all()
    heights = positions[:, 0, :, 1]  # y up, metres: a standing person
    assert 1.2 < np.nanmax(heights) < 2.2 and np.nanmin(heights) > -0.2
    # the recording, replayed
    assert main(["fuse", str(tmp_path / "live.skf"), "-o", str(tmp_path / "again.csv")]) == 0
    live = (tmp_path / "live.csv").read_bytes()
    assert live.count(b"\n") > 1000
    assert (tmp_path / "again.csv").read_bytes() == live


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    """30 s of unbroken walking seen by the front-3 rig, as one recording: a loop's wrap
    (the person jumping back to the clip's start) inside the calibration window would be a
    motion no camera saw, and one node publishing every camera keeps them in step."""
    from skelfuse.io.native import write_native
    from skelfuse.sim.chain import chain_motion
    from skelfuse.sim.simulate import simulate

    recording = simulate(chain_motion(["cmu_131_01"], 30.0, seed=1), "front-3",
                         seed=0).recording
    path = tmp_path_factory.mktemp("walk") / "walk.skf"
    write_native(recording, path)
    return {"skf": path, "recording": recording}


def test_without_a_calibration_the_hub_calibrates_from_the_walk_then_fuses(walk, tmp_path):
    """The live calibration (``skelfuse calibrate``'s method on what the hub collected)
    comes out near the rig's true poses, with the clocks already in step (LSL mapped them,
    the nodes replay in capture order), is saved, and the hub then fuses."""
    from skelfuse.io.calibration import read_calibration
    from skelfuse.model.geometry import invert, rotation_angle_deg

    saved = tmp_path / "live-calibration.json"
    nodes = Command("node", walk["skf"])
    hub = Command("live", "--calibrate-for", 12, "--save-calibration", saved, "--duration", 22,
                  "--status-json", "--csv", tmp_path / "live.csv")
    try:
        hub.wait_for(lambda: hub.events("calibrating"), 30, "the hub starts calibrating")
        progress = hub.wait_for(lambda: [s["fused"].get("calibration_progress")
                                         for s in hub.statuses()
                                         if s["fused"].get("calibration_progress")], 10,
                                "calibration progress")
        def fused():
            return hub.events("fusing") and _camera_status(hub, "cam1", 130) is not None

        assert _end_when(hub, fused, 60) == 0, hub.stderr()
    finally:
        _stop(hub, nodes)
    assert 0 < progress[0] < 1
    verdicts = [s["fused"].get("calibration_verdict") for s in hub.statuses()]
    assert any(v and not v.startswith("not yet") for v in verdicts), verdicts  # running
    assert "calibrated 3 cameras" in hub.stderr()
    estimate, truth = read_calibration(saved), walk["recording"].calibration
    names = ["cam1", "cam2", "cam3"]
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            est = invert(estimate.camera(a).world_from_camera) @ \
                estimate.camera(b).world_from_camera
            ref = invert(truth.camera(a).world_from_camera) @ truth.camera(b).world_from_camera
            assert rotation_angle_deg(est[:3, :3].T @ ref[:3, :3]) <= 2.0
            assert np.linalg.norm(est[:3, 3] - ref[:3, 3]) <= 0.05
            clock_error = estimate.camera(b).time_offset - estimate.camera(a).time_offset
            assert abs(clock_error) <= 1 / 30
    assert hub.events("fusing") and len(tick_gaps(tmp_path / "live.csv")) > 100


def test_live_vmc_sends_what_stream_of_its_csv_sends(rig, tmp_path):
    """``live --vmc`` beside ``--csv``: a receiver on loopback gets every fused frame as
    VMC, and ``skelfuse stream`` of that CSV, or of the session's recording, sends the same
    datagrams, byte for byte; the recording exports as its CSV does."""
    from skelfuse.commands.main import main
    from udp import Receiver

    live, again, replayed = Receiver(), Receiver(), Receiver()
    nodes = _nodes(rig, "cam1", "cam2", "cam3")
    try:
        hub = _hub(rig, tmp_path, 6, "--vmc", f"127.0.0.1:{live.port}", "--record",
                   tmp_path / "live.skf")
        assert hub.finish(60) == 0, hub.stderr()
        assert f"VMC to udp://127.0.0.1:{live.port}" in hub.stderr()
        sent = live.wait(200)
        time.sleep(0.5)  # the last datagrams
        sent = list(live.datagrams)
        assert main(["stream", str(tmp_path / "live.csv"), "--vmc",
                     f"127.0.0.1:{again.port}", "--speed", "10"]) == 0
        assert again.wait(len(sent)) == sent
        # and of its recording: the ticks fused again give the same datagrams
        assert main(["stream", str(tmp_path / "live.skf"), "--vmc",
                     f"127.0.0.1:{replayed.port}", "--speed", "10"]) == 0
        assert replayed.wait(len(sent)) == sent
        # the live recording exports as the live CSV does
        assert main(["export", str(tmp_path / "live.skf"), "-o", str(tmp_path / "a.trc")]) == 0
        assert main(["export", str(tmp_path / "live.csv"), "-o", str(tmp_path / "b.trc")]) == 0
        a, b = ((tmp_path / name).read_text().splitlines() for name in ("a.trc", "b.trc"))
        assert a[1:5] == b[1:5]  # rates, counts, units, markers
        rows = [np.genfromtxt(lines[6:], delimiter="\t") for lines in (a, b)]
        np.testing.assert_allclose(rows[0], rows[1], atol=1e-3)  # the CSV keeps 1 µm
    finally:
        _stop(nodes)
        for receiver in (live, again, replayed):
            receiver.close()
