"""The native .skf recording: exact round trips, integrity checks, versioning."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from conftest import make_stream
from skelfuse.errors import InputError
from skelfuse.io import detect_format, read_file, write
from skelfuse.io.native import read_native, write_native
from skelfuse.model.calibration import Calibration, CameraCalibration
from skelfuse.model.recording import PoseSequence, Recording

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False


def _recording() -> Recording:
    a = make_stream("a", n_frames=9, n_bodies=2, seed=4)
    a.orientations = np.random.default_rng(5).normal(size=(*a.states.shape, 4))
    b = make_stream("b", n_frames=9, skeleton="kinect_v1", seed=6)
    pose = np.eye(4)
    pose[:3, 3] = (1.0, 2.0, 3.0)
    calibration = Calibration({"a": CameraCalibration(np.eye(4)),
                               "b": CameraCalibration(pose, 0.25)},
                              floor_normal=np.array([0.0, 1.0, 0.0]), floor_d=0.0)
    truth = PoseSequence(np.arange(9) / 30, np.random.default_rng(7).normal(size=(9, 1, 25, 3)),
                        np.array([0]), "kinect_v2")
    return Recording.from_streams([a, b], calibration=calibration, truth=truth,
                                  metadata={"rig": "test"})


@pytest.mark.parametrize("compress", [False, True])
def test_round_trip_is_exact_with_calibration_and_truth(tmp_path, compress):
    recording = _recording()
    path = tmp_path / "rec.skf"
    write_native(recording, path, compress=compress)
    assert detect_format(path) == "native"
    back = read_native(path)
    assert back.equals(recording)
    assert back.metadata == {"rig": "test"}
    np.testing.assert_array_equal(back.truth.positions, recording.truth.positions)
    assert back.calibration.camera("b").time_offset == 0.25
    np.testing.assert_array_equal(back.calibration.camera("b").world_from_camera,
                                  recording.calibration.camera("b").world_from_camera)
    # the arrays are ordinary writable numpy arrays
    back.streams()[0].positions[0, 0, 0, 0] = 1.0


def test_any_extension_reads_by_content(tmp_path):
    path = tmp_path / "rec.data"
    write_native(_recording(), path)
    assert read_file(path).camera_names == ["a", "b"]
    with pytest.raises(InputError, match=r"rec2.data: cannot write \.data: name the output"):
        write(_recording(), tmp_path / "rec2.data")  # writing, the extension picks the format


def test_truncated_files_are_refused_at_every_length(tmp_path):
    path = tmp_path / "rec.skf"
    write_native(_recording(), path)
    data = path.read_bytes()
    cut = tmp_path / "cut.skf"
    for length in range(0, len(data) - 1, max(1, len(data) // 60)):
        cut.write_bytes(data[:length])
        with pytest.raises(InputError, match="cut.skf"):
            read_file(cut)


def test_a_flipped_byte_fails_the_crc(tmp_path):
    path = tmp_path / "rec.skf"
    write_native(_recording(), path)
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo("cameras/0/positions.npy")
    data[info.header_offset + 200] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match="CRC"):
        read_native(path)


def test_newer_versions_and_foreign_zips_are_refused(tmp_path):
    path = tmp_path / "rec.skf"
    write_native(_recording(), path)
    with zipfile.ZipFile(path) as archive:
        members = {n: archive.read(n) for n in archive.namelist()}
    manifest = json.loads(members["skelfuse.json"])
    manifest["version"] = 99
    members["skelfuse.json"] = json.dumps(manifest).encode()
    newer = tmp_path / "newer.skf"
    with zipfile.ZipFile(newer, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    with pytest.raises(InputError, match="format version 99.*upgrade skelfuse"):
        read_native(newer)
    foreign = tmp_path / "foreign.skf"
    with zipfile.ZipFile(foreign, "w") as archive:
        archive.writestr("hello.txt", "hi")
    with pytest.raises(InputError, match="unrecognised format"):
        read_file(foreign)


def test_a_failed_write_leaves_the_old_file_whole(tmp_path):
    path = tmp_path / "rec.skf"
    write_native(_recording(), path)
    before = path.read_bytes()
    bad = _recording()
    bad.metadata = {"not json": object()}
    with pytest.raises(InputError, match="metadata cannot be stored as JSON"):
        write_native(bad, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.skf"]
