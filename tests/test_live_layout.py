"""Camera stream descriptions (INTERFACES.md, "Camera stream"): any channel order, units and
convention read the same; malformed descriptions get one clear error; values round-trip."""

from __future__ import annotations

import numpy as np
import pytest

from skelfuse.errors import InputError
from skelfuse.live.layout import decode, describe, encode, parse_layout
from skelfuse.model.frames import CameraFrame
from skelfuse.model.skeletons import get_skeleton

#: Never fuses: runs while the suite compiles the kernels.
USES_KERNELS = False


def _frame(rng, slots=2, joints=25):
    positions = rng.normal(size=(slots, joints, 3)) + [0.0, 0.0, 2.5]
    states = rng.integers(0, 3, (slots, joints)).astype(np.uint8)
    ids = np.arange(1, slots + 1, dtype=np.int64)
    return CameraFrame(positions, states, ids)


def _foreign_xml(channels: list[dict], acquisition: dict | None = None) -> str:
    """A description as another program might write it."""
    parts = ["<info><name>x</name><type>MoCap</type><desc><channels>"]
    for entry in channels:
        parts.append("<channel>" + "".join(f"<{k}>{v}</{k}>" for k, v in entry.items())
                     + "</channel>")
    parts.append("</channels>")
    if acquisition:
        parts.append("<acquisition>" + "".join(f"<{k}>{v}</{k}>" for k, v in
                                                acquisition.items()) + "</acquisition>")
    parts.append("</desc></info>")
    return "".join(parts)


def test_what_a_node_writes_the_hub_reads_back():
    rng = np.random.default_rng(1)
    frame = _frame(rng)
    frame.body_ids[1] = -1  # an empty slot
    frame.states[1] = 0
    description = describe("kinect_v2", 2)
    layout = parse_layout(description.xml("cam"), description.channel_count, stream="cam")
    positions, states, ids, bad = decode(layout, encode(layout, frame)[None])
    tracked = frame.states[0] > 0
    np.testing.assert_allclose(positions[0, 0][tracked], frame.positions[0][tracked], atol=1e-6)
    assert np.isnan(positions[0, 0][~tracked]).all()
    np.testing.assert_array_equal(states[0, 0], frame.states[0])
    assert ids[0].tolist() == [1, -1]
    assert np.isnan(positions[0, 1]).all() and (states[0, 1] == 0).all()
    assert bad.tolist() == [0]
    sample = encode(layout, CameraFrame(frame.positions, np.full((2, 25), 2, np.uint8),
                                        np.array([1, 2])))
    sample[layout.body_id[0]] = np.nan  # NaN, like 0, is an empty slot
    _, states, ids, _ = decode(layout, sample[None])
    assert ids[0].tolist() == [-1, 2] and (states[0, 0] == 0).all()


def test_any_channel_order_units_and_the_azure_convention():
    """A stream in millimetres, in the Azure camera convention (x right, y down), with its
    channels shuffled, a single body and no body id channel, decodes to metres in the Kinect
    v2 convention."""
    skeleton = get_skeleton("azure_kinect")
    channels = []
    for joint in skeleton.joint_names:
        channels += [{"type": f"Position{a}", "marker": joint.upper(), "unit": "millimeters"}
                     for a in "XYZ"]
        channels.append({"type": "Confidence", "marker": joint, "unit": "normalized"})
    order = np.random.default_rng(2).permutation(len(channels))
    shuffled = [channels[i] for i in order]
    layout = parse_layout(_foreign_xml(shuffled, {"skeleton": "azure",
                                                  "coordinates": "azure-camera"}),
                          len(shuffled), stream="other")
    assert layout.skeleton is skeleton and layout.n_slots == 1
    sample = np.zeros(len(shuffled))
    where = {(c["type"], c["marker"].lower()): k for k, c in enumerate(shuffled)}
    head = "head"
    sample[where[("PositionX", head)]] = 100.0   # 10 cm to the camera's right
    sample[where[("PositionY", head)]] = -500.0  # 50 cm up (y down)
    sample[where[("PositionZ", head)]] = 2000.0
    sample[where[("Confidence", head)]] = 0.5
    positions, states, ids, _ = decode(layout, sample[None])
    j = skeleton.index("HEAD")
    np.testing.assert_allclose(positions[0, 0, j], [-0.1, 0.5, 2.0])
    assert states[0, 0, j] == 1  # 0.5: inferred
    assert ids[0].tolist() == [1]


def test_confidence_cuts_and_bad_values():
    description = describe("kinect_v1", 1)
    layout = parse_layout(description.xml(), description.channel_count, stream="c")
    sample = np.full(description.channel_count, 1.0)
    conf = layout.confidence[0]
    sample[conf[:4]] = [0.1, 0.3, 0.8, np.nan]
    sample[layout.position[0, 5, 0]] = np.inf
    sample[layout.position[0, 6, 1]] = np.nan  # one coordinate missing
    positions, states, _, bad = decode(layout, sample[None])
    assert states[0, 0, :4].tolist() == [0, 1, 2, 0]
    assert states[0, 0, 5] == 0 and states[0, 0, 6] == 0
    assert np.isnan(positions[0, 0, [3, 5, 6]]).all()
    assert bad[0] == 3  # NaN confidence, an infinity, a half-present joint


@pytest.mark.parametrize("xml, channels, problem", [
    ("<info><desc/></info>", 4, "no channel description"),
    (_foreign_xml([{"type": "PositionX", "marker": "Head"}]), 2, "describes 1 channels"),
    (_foreign_xml([{"type": "PositionX", "marker": "Tail"}, {"type": "PositionY",
                   "marker": "Tail"}]), 2, "unknown joint name 'Tail'"),
    (_foreign_xml([{"type": "Velocity", "marker": "Head"}]), 1, "has type 'Velocity'"),
    (_foreign_xml([{"type": "PositionX", "marker": "Head", "unit": "inches"}]), 1,
     "unknown unit"),
    (_foreign_xml([{"type": "PositionX", "marker": "Head"}]), 1, "lacks a coordinate"),
    ("not xml", 1, "not XML"),
])
def test_a_malformed_description_is_one_clear_error(xml, channels, problem):
    with pytest.raises(InputError, match=problem) as caught:
        parse_layout(xml, channels, stream="bad")
    assert "stream 'bad'" in str(caught.value) and "\n" not in str(caught.value)


@pytest.mark.parametrize("argv, problem", [
    (["live", "--rate", "0"], "--rate must be positive"),
    (["live", "--deadline", "-5"], "--deadline must be positive"),
    (["live", "--record", "x.csv"], "--record: name the file .skf"),
    (["live", "--csv", "a.csv", "--record", "a.csv"], "name the file .skf"),
    (["live", "--calibration", "/nonexistent/c.json"], "cannot read"),
    (["live", "--lsl-config", "/nonexistent/lsl.cfg"], "no such liblsl configuration"),
    (["live", "--filter", "holt", "--process-noise", "2"], "--filter holt does not use it"),
    (["live", "--calibration", "c.json", "--save-calibration", "d.json"], "gives one"),
    (["node"], "give recordings to replay, or --simulate, or --azure"),
    (["node", "--simulate", "--rig", "bogus", "--duration", "1"], "unknown rig 'bogus'"),
    (["node", "--azure"], "pip install 'skelfuse[azure]'"),
])
def test_the_live_commands_refuse_bad_values_in_one_line(argv, problem, capsys):
    from skelfuse.commands.main import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert problem in err and "\n" not in err and "Traceback" not in err


def test_a_websocket_port_in_use_is_refused_before_the_hub_starts(capsys):
    import socket

    from skelfuse.commands.main import main

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["live", "--websocket", str(port), "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"--websocket {port}: cannot serve there" in err and "\n" not in err
