"""The live Azure Kinect source: SDK bodies to camera frames, and the device loop's wiring.

The conversion is checked on the real recorded Body Tracking SDK output in
``../shared/data/azure_kinect_dual`` (rebuilt here, frame by frame, into the bodies the SDK
hands over, from the raw text and not through skelfuse's reader) against what the recording
readers make of the same data. The device loop runs against a fake ``pykinect_azure``: no
camera is needed, and none was used.
"""

from __future__ import annotations

import json
import subprocess
import sys
import types
from itertools import islice

import numpy as np
import pytest

from conftest import shared
from skelfuse.errors import InputError
from skelfuse.io import azure_csv, azure_json
from skelfuse.live import azure
from skelfuse.live.azure import AzureCamera, BodySlots, SdkBody, frame_from_bodies
from skelfuse.model.recording import assign_slots
from skelfuse.model.skeletons import AZURE_KINECT

#: Never fuses: runs while the suite compiles the kernels.
USES_KERNELS = False

#: ``k4abt_joint_id_t`` of the Body Tracking SDK (k4abttypes.h), in enum order.
K4ABT_JOINTS = (
    "PELVIS", "SPINE_NAVEL", "SPINE_CHEST", "NECK", "CLAVICLE_LEFT", "SHOULDER_LEFT",
    "ELBOW_LEFT", "WRIST_LEFT", "HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT", "CLAVICLE_RIGHT",
    "SHOULDER_RIGHT", "ELBOW_RIGHT", "WRIST_RIGHT", "HAND_RIGHT", "HANDTIP_RIGHT",
    "THUMB_RIGHT", "HIP_LEFT", "KNEE_LEFT", "ANKLE_LEFT", "FOOT_LEFT", "HIP_RIGHT",
    "KNEE_RIGHT", "ANKLE_RIGHT", "FOOT_RIGHT", "HEAD", "NOSE", "EYE_LEFT", "EAR_LEFT",
    "EYE_RIGHT", "EAR_RIGHT",
)

POSITION_FILES = ["01_master", "01_sub", "02_master", "02_sub"]


def test_skeleton_is_in_sdk_joint_order():
    # the conversion indexes joints as the SDK numbers them, with no reordering
    assert tuple(AZURE_KINECT.joint_names) == K4ABT_JOINTS


# --------------------------------------------------------------------------------------
# The real recordings


def sdk_bodies_from_csv(path) -> tuple[list[float], list[list[SdkBody]]]:
    """Per frame, the SDK's bodies as the recorder wrote them: rows sharing a timestamp
    are one capture; ``J (c)``, ``J (x)``, ``J (y)``, ``J (z)`` columns per joint."""
    lines = path.read_text().splitlines()
    header = [name.strip() for name in lines[0].split(";")]
    column = {name: i for i, name in enumerate(header)}
    times: list[float] = []
    frames: list[list[SdkBody]] = []
    for line in lines[1:]:
        fields = line.split(";")
        stamp = int(fields[0]) / 1e6
        if not times or times[-1] != stamp:
            times.append(stamp)
            frames.append([])
        positions = [[float(fields[column[f"{j} ({c})"]]) for c in "xyz"] for j in K4ABT_JOINTS]
        confidence = [int(fields[column[f"{j} (c)"]]) for j in K4ABT_JOINTS]
        frames[-1].append(SdkBody(int(fields[1]), positions, confidence))
    return times, frames


@pytest.mark.parametrize("take", POSITION_FILES)
def test_recorded_sdk_output_converts_as_the_reader_reads_it(take):
    path = shared("azure_kinect_dual", take, "positions_3d.csv")
    times, captures = sdk_bodies_from_csv(path)
    (stream,) = azure_csv.read(str(path), None)
    assert len(captures) == stream.n_frames
    slots = BodySlots()
    n = stream.n_bodies
    seen_levels = set()
    for k, (time, bodies) in enumerate(zip(times, captures, strict=True)):
        frame = frame_from_bodies(bodies, slots, time)
        assert frame.time == stream.timestamps[k]
        assert frame.positions.shape == (6, 32, 3)
        np.testing.assert_array_equal(frame.positions[:n], stream.positions[k])
        np.testing.assert_array_equal(frame.states[:n], stream.states[k])
        np.testing.assert_array_equal(frame.body_ids[:n], stream.body_ids[k])
        assert np.isnan(frame.positions[n:]).all() and (frame.body_ids[n:] == -1).all()
        seen_levels.update(int(c) for body in bodies for c in body.confidence)
    # the recording holds more than one confidence level, so the state mapping is exercised
    assert {1, 2} <= seen_levels <= {0, 1, 2, 3}
    first = captures[0][0]
    np.testing.assert_allclose(frame_from_bodies([first], BodySlots()).positions[0, 0],
                               np.array(first.positions_mm[0]) * [-1e-3, -1e-3, 1e-3])


# --------------------------------------------------------------------------------------
# Synthetic SDK output


def body(body_id, rng, confidence=None) -> SdkBody:
    positions = rng.uniform([-800, -900, 1000], [800, 700, 3500], size=(32, 3))
    levels = rng.integers(0, 4, size=32) if confidence is None else np.full(32, confidence)
    return SdkBody(body_id, positions, levels)


def test_millimetres_axes_and_states():
    positions = np.zeros((32, 3))
    positions[0] = [100.0, -250.0, 2000.0]  # right of, above, 2 m in front of the camera
    levels = np.array([0, 1, 2, 3] * 8)
    frame = frame_from_bodies([(7, positions, levels)], BodySlots(), time=1.5)
    # Kinect v2 convention: x to the sensor's left, y up, metres
    np.testing.assert_allclose(frame.positions[0, 0], [-0.1, 0.25, 2.0])
    np.testing.assert_array_equal(frame.states[0], [0, 1, 2, 2] * 8)
    assert frame.states.dtype == np.uint8 and frame.body_ids.dtype == np.int64
    np.testing.assert_array_equal(frame.body_ids, [7, -1, -1, -1, -1, -1])
    assert np.isnan(frame.positions[1:]).all() and (frame.states[1:] == 0).all()
    assert frame.time == 1.5


def test_bodies_keep_their_slots_as_others_come_and_go():
    rng = np.random.default_rng(3)
    ids_per_frame = [[5], [5, 9], [9, 5, 11], [9, 11], [11, 9, 4], [4], []]
    slots = BodySlots()
    got = [frame_from_bodies([body(i, rng) for i in ids], slots).body_ids
           for ids in ids_per_frame]
    expected, _ = assign_slots(ids_per_frame)
    for k, frame_ids in enumerate(got):
        n = expected.shape[1]
        np.testing.assert_array_equal(frame_ids[:n], expected[k])
        assert (frame_ids[n:] == -1).all()
    assert got[2].tolist()[:3] == [5, 9, 11]  # 5 stays in slot 0 though listed second
    assert got[4].tolist()[:3] == [4, 9, 11]  # 4 takes the slot 5 freed


def test_offline_processor_json_reads_as_the_live_conversion(tmp_path):
    """Bodies written as the SDK's offline_processor JSON (with confidence_level) and read
    by skelfuse.io.azure_json give the same arrays as the live conversion."""
    rng = np.random.default_rng(8)
    ids_per_frame = [[1], [1, 2], [2, 1], [2], [2, 3, 4], [3, 4, 1], [], [6]]
    captures = [[body(i, rng) for i in ids] for ids in ids_per_frame]
    document = {
        "joint_names": [n.replace("SPINE_NAVEL", "SPINE_NAVAL") for n in K4ABT_JOINTS],
        "frames": [
            {"frame_id": k, "num_bodies": len(bodies), "timestamp_usec": 33_333 * (k + 1),
             "bodies": [{"body_id": b.body_id, "joint_positions": b.positions_mm.tolist(),
                         "confidence_level": b.confidence.tolist()} for b in bodies]}
            for k, bodies in enumerate(captures)
        ],
    }
    path = tmp_path / "offline.json"
    path.write_text(json.dumps(document))
    (stream,) = azure_json.read(str(path))
    slots = BodySlots()
    n = stream.n_bodies
    assert n == 3
    for k, bodies in enumerate(captures):
        frame = frame_from_bodies(bodies, slots, 33_333 * (k + 1) / 1e6)
        assert frame.time == stream.timestamps[k]
        np.testing.assert_array_equal(frame.positions[:n], stream.positions[k])
        np.testing.assert_array_equal(frame.states[:n], stream.states[k])
        np.testing.assert_array_equal(frame.body_ids[:n], stream.body_ids[k])


def test_more_bodies_than_slots_drops_the_newcomers(caplog):
    rng = np.random.default_rng(1)
    slots = BodySlots(2)
    frame_from_bodies([body(1, rng), body(2, rng)], slots)
    frame = frame_from_bodies([body(3, rng), body(2, rng), body(1, rng)], slots)
    np.testing.assert_array_equal(frame.body_ids, [1, 2])
    assert "body 3 dropped: all 2 body slots are taken" in caplog.text
    frame = frame_from_bodies([body(3, rng), body(2, rng)], slots)  # 1 left: 3 gets slot 0
    np.testing.assert_array_equal(frame.body_ids, [3, 2])
    seven = [body(i, rng) for i in range(10, 17)]
    assert (frame_from_bodies(seven, BodySlots()).body_ids == np.arange(10, 16)).all()


@pytest.mark.parametrize(("bad", "pattern"), [
    ((1, np.zeros((33, 3)), np.zeros(32, int)), r"body 1: positions expected \(32, 3\).*\(33, 3\)"),
    ((1, np.zeros((32, 2)), np.zeros(32, int)), r"expected \(32, 3\) millimetres, got \(32, 2\)"),
    ((1, np.zeros((32, 3)), np.zeros(33, int)), r"confidence expected \(32,\) levels, got \(33,\)"),
    ((1, np.zeros((32, 3)), np.full(32, 4)), r"must be 0 \(none\), 1 \(low\).*got \[4, 4"),
    ((1, np.zeros((32, 3)), np.full(32, 1.5)), r"confidence levels must be 0"),
    ((1, np.full((32, 3), np.nan), np.zeros(32, int)), r"position of PELVIS is not finite"),
    ((-2, np.zeros((32, 3)), np.zeros(32, int)), r"has id -2, expected a whole number"),
    ((1, np.zeros((32, 3))), r"is not \(body_id, positions_mm, confidence\)"),
])
def test_bad_bodies_are_input_errors(bad, pattern):
    with pytest.raises(InputError, match=pattern):
        frame_from_bodies([bad], BodySlots())


def test_an_id_listed_twice_is_an_input_error():
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match="body id 4 appears twice"):
        frame_from_bodies([body(4, rng), body(4, rng)], BodySlots())


# --------------------------------------------------------------------------------------
# The device loop, against a fake pykinect_azure


class FakeSdk:
    """The parts of ``pykinect_azure`` the loop uses, recording what was called."""

    def __init__(self, captures, fail_at=None, interrupt_at=None, old_timestamp=False):
        self.captures = captures  # per capture, a list of SdkBody
        self.fail_at, self.interrupt_at = fail_at, interrupt_at
        self.old_timestamp = old_timestamp
        self.calls: list = []
        self.opened = self.closed = self.destroyed = 0
        module = types.ModuleType("pykinect_azure")
        module.K4A_COLOR_RESOLUTION_OFF = "color-off"
        module.K4A_DEPTH_MODE_NFOV_UNBINNED = "nfov-unbinned"
        for fps in (5, 15, 30):
            setattr(module, f"K4A_FRAMES_PER_SECOND_{fps}", f"fps-{fps}")
        module.default_configuration = types.SimpleNamespace()
        module.initialize_libraries = self.initialize_libraries
        module.Device = self.device
        module.start_device = self.start_device
        module.start_body_tracker = self.start_body_tracker
        self.module = module

    def initialize_libraries(self, module_k4a_path=None, module_k4abt_path=None,
                             track_body=False):
        self.calls.append(("initialize", module_k4a_path, module_k4abt_path, track_body))

    def device(self, index=0):
        self.opened += 1
        sdk = self

        class Device:
            count = 0

            def get_serialnum(self):
                return "000123456712"

            def close(self):
                sdk.closed += 1

            def update(self):
                k = Device.count
                Device.count += 1
                if k == sdk.interrupt_at:
                    raise KeyboardInterrupt
                if k == sdk.fail_at:
                    print("Get capture failed!")
                    sys.exit(1)
                return types.SimpleNamespace(index=k, get_depth_image_object=lambda: (
                    types.SimpleNamespace(get_device_timestamp_usec=lambda: 1000 + 33_333 * k)))

        return Device()

    def start_device(self, device_index=0, config=None):
        self.calls.append(("start", device_index, vars(config).copy()))
        return self.device(device_index)

    def start_body_tracker(self):
        sdk = self

        class Tracker:
            def update(self, capture):
                bodies = sdk.captures[capture.index]

                def get_body(i):
                    joints = [types.SimpleNamespace(
                        position=types.SimpleNamespace(x=p[0], y=p[1], z=p[2]),
                        confidence_level=c)
                        for p, c in zip(bodies[i].positions_mm, bodies[i].confidence,
                                        strict=True)]
                    return types.SimpleNamespace(joints=joints)

                stamp = (object() if sdk.old_timestamp else 1000 + 33_333 * capture.index)
                return types.SimpleNamespace(
                    get_num_bodies=lambda: len(bodies), get_body=get_body,
                    get_body_id=lambda i: bodies[i].body_id,
                    get_device_timestamp_usec=lambda: stamp)

            def destroy(self):
                sdk.destroyed += 1

        return Tracker()


@pytest.fixture
def captures():
    rng = np.random.default_rng(5)
    return [[body(1, rng)], [body(1, rng), body(2, rng)], [body(2, rng)], [], [body(3, rng)]]


def fake_sdk(monkeypatch, captures, **options) -> FakeSdk:
    sdk = FakeSdk(captures, **options)
    monkeypatch.setitem(sys.modules, "pykinect_azure", sdk.module)
    return sdk


@pytest.mark.parametrize("old_timestamp", [False, True])
def test_device_loop_converts_each_capture_and_closes(monkeypatch, captures, old_timestamp):
    sdk = fake_sdk(monkeypatch, captures, old_timestamp=old_timestamp)
    camera = AzureCamera(fps=15, k4a_library="/opt/orbbec/libk4a.so", orbbec=True)
    assert sdk.calls == [("initialize", "/opt/orbbec/libk4a.so", None, True)]
    assert (camera.name, camera.source_id, camera.skeleton) == (
        "azure-000123456712", "000123456712", "azure_kinect")
    assert (camera.rate, camera.slots, camera.latency) == (15.0, 6, 0.0)
    assert (camera.manufacturer, camera.model) == ("Orbbec", "Femto (K4A wrapper)")
    assert sdk.opened == sdk.closed == 1  # opened only to read the serial

    stream = camera.frames()
    got = list(islice(stream, 4))
    assert sdk.calls[1] == ("start", 0, {"color_resolution": "color-off",
                                         "depth_mode": "nfov-unbinned", "camera_fps": "fps-15"})
    assert sdk.closed == 1 and sdk.destroyed == 0  # running
    stream.close()
    assert sdk.closed == 2 and sdk.destroyed == 1

    reference = BodySlots()
    for k, (time, frame) in enumerate(got):
        assert time == frame.time == pytest.approx((1000 + 33_333 * k) / 1e6)
        expected = frame_from_bodies(captures[k], reference, time)
        np.testing.assert_array_equal(frame.positions, expected.positions)
        np.testing.assert_array_equal(frame.states, expected.states)
        np.testing.assert_array_equal(frame.body_ids, expected.body_ids)
    assert got[2][1].body_ids.tolist() == [-1, 2, -1, -1, -1, -1]  # 2 kept slot 1


def test_device_closed_on_keyboard_interrupt(monkeypatch, captures):
    sdk = fake_sdk(monkeypatch, captures, interrupt_at=2)
    camera = AzureCamera(name="left")
    assert camera.name == "left" and camera.manufacturer == "Microsoft"
    frames = []
    with pytest.raises(KeyboardInterrupt):
        frames.extend(camera.frames())
    assert len(frames) == 2
    assert sdk.closed == 2 and sdk.destroyed == 1


def test_sdk_failure_mid_stream_is_an_input_error_and_closes(monkeypatch, captures):
    sdk = fake_sdk(monkeypatch, captures, fail_at=1)
    camera = AzureCamera()
    with pytest.raises(InputError, match="azure-000123456712: the SDK stopped delivering"):
        list(camera.frames())
    assert sdk.closed == 2 and sdk.destroyed == 1


def test_missing_wrapper_is_a_one_line_input_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "pykinect_azure", None)  # import raises ImportError
    with pytest.raises(InputError) as caught:
        AzureCamera()
    message = str(caught.value)
    assert "\n" not in message
    for needed in ("Azure Kinect Sensor SDK", "Body Tracking SDK", "Orbbec's K4A wrapper",
                   "pip install 'skelfuse[azure]'"):
        assert needed in message


def test_missing_native_library_is_an_input_error(monkeypatch, capsys):
    sdk = fake_sdk(monkeypatch, [])

    def exits(**_):  # what pykinect_azure does when ctypes cannot load libk4a
        print("Failed to load library", "libk4a.so: cannot open shared object file")
        sys.exit(1)

    sdk.module.initialize_libraries = exits
    with pytest.raises(InputError, match=r"pip install 'skelfuse\[azure\]'; loading the "
                       r"native SDK libraries failed: Failed to load library libk4a.so"):
        AzureCamera()
    assert capsys.readouterr().out == ""  # the wrapper's print went into the error


@pytest.mark.parametrize(("options", "pattern"), [
    ({"fps": 60}, r"fps must be one of 5, 15, 30, got 60"),
    ({"slots": 0}, r"body slots must be a whole number, 1 or more, got 0"),
    ({"latency": -0.1}, r"latency must be 0 or more seconds"),
])
def test_bad_options(monkeypatch, options, pattern):
    fake_sdk(monkeypatch, [])
    with pytest.raises(InputError, match=pattern):
        AzureCamera(**options)


def test_module_does_not_import_the_wrapper():
    code = ("import sys, skelfuse.live.azure; "
            "print('pykinect_azure' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"
    assert azure.WRAPPER_MODULE == "pykinect_azure"
