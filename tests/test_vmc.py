"""VMC over OSC (``skelfuse.animation.osc``, ``.vmc``, ``skelfuse.sinks.vmc``, ``skelfuse
stream``): python-osc decodes every bone of every frame a receiver on loopback gets, the
struct encoder writes python-osc's own bytes, no datagram is over 1472 bytes, one avatar per
port, and ``stream`` of a fused CSV sends what the sink sent live."""

from __future__ import annotations

import numpy as np
import pytest
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from skelfuse.animation.osc import BUNDLE_LIMIT, bundles, message
from skelfuse.animation.rig import rig_for
from skelfuse.animation.vmc import VmcEncoder, continue_pose
from skelfuse.errors import InputError
from skelfuse.model.frames import FusedFrame
from skelfuse.sinks import open_sink
from skelfuse.sinks.vmc import VmcSink
from udp import Receiver

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False


@pytest.fixture
def receivers():
    made: list[Receiver] = []

    def make(port: int = 0) -> Receiver:
        made.append(Receiver(port))
        return made[-1]

    yield make
    for receiver in made:
        receiver.close()


def walk_frames(n: int = 60):
    """A walking person's fused frames (the shipped clip's truth), person id 3."""
    from skelfuse.sim.retarget import load_motion

    clip = load_motion("sample")
    return [FusedFrame(float(clip.timestamps[k]), clip.positions[k][None], np.array([3]))
            for k in range(n)], clip


def sent_to(receiver: Receiver, frames, clip) -> list[bytes]:
    """``frames`` through a :class:`VmcSink` to ``receiver``: the datagrams it got, every
    one the sink sent."""
    sink = VmcSink(f"127.0.0.1:{receiver.port}")
    with open_sink(sink, clip.skeleton, rate=30.0):
        for frame in frames:
            sink.write(frame)
    assert sink.frames == len(frames)
    return receiver.wait(sink.bundles)


def decode(datagrams: list[bytes]) -> list[list[tuple[str, list]]]:
    """The VMC frames in ``datagrams``: each a list of ``(address, params)``, split at
    ``/VMC/Ext/T``."""
    frames, current = [], []
    for datagram in datagrams:
        assert OscBundle.dgram_is_bundle(datagram)
        for element in OscBundle(datagram):
            current.append((element.address, element.params))
            if element.address == "/VMC/Ext/T":
                frames.append(current)
                current = []
    assert not current, "a frame was cut short"
    return frames


def test_the_struct_encoder_writes_python_oscs_bytes():
    built = OscMessageBuilder("/VMC/Ext/Bone/Pos")
    args = ["LeftUpperArm", 0.1, -0.2, 0.3, 0.0, 0.0, -0.70710678, 0.70710678]
    for arg in args:
        built.add_arg(arg, "s" if isinstance(arg, str) else "f")
    assert message("/VMC/Ext/Bone/Pos", *args) == built.build().dgram
    ok = OscMessageBuilder("/VMC/Ext/OK")
    ok.add_arg(1, "i")
    assert message("/VMC/Ext/OK", 1) == ok.build().dgram
    bundle = OscBundleBuilder(IMMEDIATELY)
    bundle.add_content(built.build())
    bundle.add_content(ok.build())
    assert bundles([message("/VMC/Ext/Bone/Pos", *args), message("/VMC/Ext/OK", 1)]) == [
        bundle.build().dgram]
    with pytest.raises(TypeError, match="expected str, int or float"):
        message("/x", [1])


def test_a_frame_is_split_into_bundles_of_at_most_1472_bytes_in_order():
    encoder = VmcEncoder(rig_for("azure_kinect"))
    pose = continue_pose(np.full((len(encoder.names), 7), np.nan), None)
    datagrams = encoder.encode(pose, 12.5)
    assert len(datagrams) >= 2 and sum(map(len, datagrams)) > BUNDLE_LIMIT
    assert all(len(d) <= BUNDLE_LIMIT for d in datagrams)
    (frame,) = decode(datagrams)
    addresses = [a for a, _ in frame]
    assert addresses[0] == "/VMC/Ext/Root/Pos" and addresses[-2:] == ["/VMC/Ext/OK",
                                                                      "/VMC/Ext/T"]
    assert [p[0] for a, p in frame if a == "/VMC/Ext/Bone/Pos"] == list(encoder.names)
    assert frame[-1][1] == [12.5] and frame[-2][1] == [1]
    with pytest.raises(ValueError, match="fits no bundle"):
        bundles([b"x" * 2000])


def test_a_receiver_on_loopback_decodes_every_bone_of_every_frame(receivers):
    frames, clip = walk_frames(60)
    decoded = decode(sent_to(receivers(), frames, clip))
    names = VmcEncoder(rig_for(clip.skeleton)).names
    assert len(decoded) == len(frames)
    for frame, sent in zip(decoded, frames, strict=True):
        bones = {p[0]: p[1:] for a, p in frame if a == "/VMC/Ext/Bone/Pos"}
        assert list(bones) == list(names)
        hips = np.array(bones["Hips"][:3])
        root = sent.positions[0, clip.skeleton.root]
        np.testing.assert_allclose(hips, root * [1, 1, -1], atol=1e-5)  # Unity: z flips
        q = np.array([b[3:] for b in bones.values()])
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
        assert frame[-1][1][0] == pytest.approx(sent.time, abs=1e-4)


def test_unity_forward_kinematics_of_the_received_bones_gives_back_the_joints(receivers):
    """What a receiver gets is enough to rebuild the person: composing the local poses
    down Unity's hierarchy returns each bone's start, in Unity's frame, within 5 mm."""
    from skelfuse.animation.rotations import matrix_from_quaternion

    frames, clip = walk_frames(40)
    received = sent_to(receivers(), frames, clip)
    rig = rig_for(clip.skeleton)
    heads = dict(zip((name for name, _, _ in rig.unity), rig.unity_heads, strict=True))
    parents = rig.unity_parents
    errors = []
    for frame, sent in zip(decode(received), frames, strict=True):
        world: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for address, params in frame:
            if address != "/VMC/Ext/Bone/Pos":
                continue
            name, position, q = params[0], np.array(params[1:4]), np.array(params[4:])
            rotation = matrix_from_quaternion(q)
            if name == "Hips":
                world[name] = (position, rotation)
            else:
                origin, turn = world[parents[name]]
                world[name] = (origin + turn @ position, turn @ rotation)
            joint = sent.positions[0, heads[name]] * [1, 1, -1]
            errors.append(np.linalg.norm(world[name][0] - joint))
    assert max(errors) < 0.005


def test_one_avatar_per_port_and_a_person_keeps_theirs(receivers):
    frames, clip = walk_frames(10)
    first = second = None
    for _ in range(50):  # two ports that follow each other
        first = receivers()
        try:
            second = receivers(first.port + 1)
            break
        except OSError:
            continue
    assert second is not None, "no two free consecutive UDP ports on loopback"
    sink = VmcSink(f"127.0.0.1:{first.port}", people=2)
    with open_sink(sink, clip.skeleton):
        for k, frame in enumerate(frames):
            # person 9 joins at frame 3; person 3 is lost for frames 5-6 (under a second)
            ids, positions = [3, 9], np.concatenate([frame.positions, frame.positions + 1.0])
            keep = [k not in (5, 6), k >= 3]
            sink.write(FusedFrame(frame.time, positions[keep], np.array(ids)[keep]))
    a, b = decode(first.wait(16)), decode(second.wait(14))
    assert len(a) == 8 and len(b) == 7  # person 3 on the first port, 9 on the second

    def hips_x(frames_):
        return {f[-1][1][0]: next(p[1] for addr, p in f if p and p[0] == "Hips")
                for f in frames_}

    x3, x9 = hips_x(a), hips_x(b)
    shared_times = sorted(set(x3) & set(x9))
    assert len(shared_times) == 5
    for t in shared_times:  # person 9 stands a metre to person 3's right
        assert x9[t] - x3[t] == pytest.approx(1.0, abs=1e-5)


def test_the_stream_command_sends_a_fused_csv_as_the_sink_sent_it_live(tmp_path, receivers):
    """The live path (frames to the sink) and ``skelfuse stream`` of the CSV those frames
    make: the same datagrams, byte for byte."""
    from skelfuse.commands.main import main
    from skelfuse.sinks.csv import CsvSink

    frames, clip = walk_frames(45)
    rng = np.random.default_rng(0)
    live, again = receivers(), receivers()
    sink = VmcSink(f"127.0.0.1:{live.port}")
    csv = CsvSink(tmp_path / "live.csv")
    with open_sink(sink, clip.skeleton), open_sink(csv, clip.skeleton):
        for frame in frames:  # positions with more digits than the CSV keeps
            frame = FusedFrame(frame.time + 1e-7, frame.positions + rng.normal(0, 1e-7, (1, 25,
                                                                                     3)),
                               frame.person_ids)
            sink.write(frame)
            csv.write(frame)
    sent = live.wait(sink.bundles)
    assert main(["stream", str(tmp_path / "live.csv"), "--vmc", f"127.0.0.1:{again.port}",
                 "--speed", "20"]) == 0
    assert again.wait(len(sent)) == sent


@pytest.mark.parametrize(("target", "message_"), [
    ("127.0.0.1", "expected HOST:PORT"), ("127.0.0.1:0", "a port from 1 to 65535"),
    (":9000", "expected HOST:PORT"), ("127.0.0.1:x", "expected HOST:PORT")])
def test_a_bad_vmc_target_is_named(target, message_):
    with pytest.raises(InputError, match=message_):
        VmcSink(target)


def test_the_stream_command_refuses_bad_input_with_one_line(tmp_path, capsys):
    from skelfuse.commands.main import main

    cameras = tmp_path / "cameras.csv"
    cameras.write_text("frame,time,body,joint,x,y,z,camera,state\n"
                       "0,0.0,0,SpineBase,0,1,2,a,2\n")
    assert main(["stream", str(cameras), "--vmc", "127.0.0.1:9"]) == 2
    assert "not fused skeletons" in capsys.readouterr().err
    assert main(["stream", str(tmp_path / "missing.csv"), "--vmc"]) == 2
    assert main(["stream", str(cameras)]) == 2  # --vmc is required
    err = capsys.readouterr().err
    assert "--vmc" in err and "Traceback" not in err


def test_live_refuses_a_bad_vmc_target_before_it_starts(capsys):
    from skelfuse.commands.main import main

    pytest.importorskip("pylsl", reason="the live extra (pylsl) is not installed")
    assert main(["live", "--vmc", "localhost", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "--vmc localhost: expected HOST:PORT" in err and err.count("\n") == 1
    assert main(["live", "--vmc", "127.0.0.1:39539", "--vmc-people", "0"]) == 2
    assert "--vmc-people" in capsys.readouterr().err


def test_stream_loops_with_time_going_on_until_interrupted(tmp_path, receivers):
    """``--loop`` sends the file again and again, each pass's times after the last (a
    receiver sees time go on), until SIGINT ends it with status 0."""
    import signal
    import subprocess
    import sys

    from skelfuse.io.fused_csv import write_fused_csv

    _, clip = walk_frames(1)
    write_fused_csv(tmp_path / "short.csv", clip.timestamps[:10], clip.positions[:10, None],
                    np.array([0]), clip.skeleton.joint_names)
    receiver = receivers()
    process = subprocess.Popen([sys.executable, "-m", "skelfuse", "stream",
                                str(tmp_path / "short.csv"), "--vmc",
                                f"127.0.0.1:{receiver.port}", "--speed", "5", "--loop"],
                               stderr=subprocess.PIPE, text=True)
    try:
        receiver.wait(2 * 35, seconds=60)  # three passes and more
    finally:
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=20)
    assert process.returncode == 0, err
    got = receiver.wait(70)
    times = [frame[-1][1][0] for frame in decode(got[: len(got) - len(got) % 2])]
    assert len(times) >= 35 and np.all(np.diff(times) > 0)
    assert "looped" in err
