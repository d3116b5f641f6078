"""Every real recording in ../shared/data: info reads it, round trips are exact, lengths fit."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import SHARED_DATA, shared
from skelfuse.evaluation.summary import describe_recording, sync_report
from skelfuse.io import read_file, read_recording, write
from skelfuse.io.csv import read_csv
from skelfuse.io.native import read_native
from skelfuse.model.recording import Recording
from skelfuse.model.skeletons import get_skeleton

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False


def _position_files() -> list[str]:
    if not SHARED_DATA.exists():
        return []
    files = sorted(SHARED_DATA.glob("ntu/*.skeleton"))
    files += sorted(SHARED_DATA.glob("azure_kinect_dual/*/positions_3d.csv"))
    files += sorted(SHARED_DATA.glob("nw_ucla/*.json"))[::10]
    return [str(f.relative_to(SHARED_DATA)) for f in files]


POSITION_FILES = _position_files() or ["(shared data absent)"]


@pytest.mark.parametrize("relative", POSITION_FILES)
def test_native_csv_native_round_trips_are_exact(tmp_path, relative):
    original = read_file(shared(relative), "cam")
    native = tmp_path / "a.skf"
    write(original, native)
    from_native = read_native(native)
    assert from_native.equals(original)
    csv = tmp_path / "a.csv"
    write(from_native, csv)
    from_csv = Recording.from_streams(read_csv(csv))
    assert from_csv.equals(original, orientations=False)
    again = tmp_path / "b.skf"
    write(from_csv, again)
    assert read_native(again).equals(original, orientations=False)
    # and the CSV written from the second native copy is byte-identical
    csv_again = tmp_path / "b.csv"
    write(read_native(again), csv_again)
    assert csv_again.read_bytes() == csv.read_bytes()


def test_the_azure_pair_reads_as_two_named_synchronised_cameras():
    master = shared("azure_kinect_dual", "01_master", "positions_3d.csv")
    sub = shared("azure_kinect_dual", "01_sub", "positions_3d.csv")
    recording = read_recording([f"master={master}", f"sub={sub}"])
    assert recording.camera_names == ["master", "sub"]
    for stream in recording.streams():
        assert stream.n_joints == 32
        steps_us = np.diff(stream.timestamps) * 1e6
        assert np.median(steps_us) == pytest.approx(33_333, abs=15)
        # Azure confidence NONE/LOW/MEDIUM became not tracked / inferred / tracked
        assert set(np.unique(stream.states[stream.present])) <= {0, 1, 2}
        assert stream.state_shares()["tracked"] > 0.5
    (pair,) = sync_report(recording)
    assert pair["synchronised"]
    assert abs(pair["start_difference_ms"]) < 5


def test_northwestern_ucla_views_are_reported_as_cut_separately():
    views = [shared("nw_ucla", f"a01_s01_e00_v0{v}.json") for v in (1, 2, 3)]
    recording = read_recording([str(v) for v in views])
    counts = {s.n_frames for s in recording.streams()}
    report = sync_report(recording)
    if len(counts) > 1:
        assert not all(p["synchronised"] for p in report)
        assert any("need a time offset" in p["reason"] for p in report)


def test_ntu_cameras_of_one_setup_are_taken_as_synchronised_when_counts_match(tmp_path):
    one = shared("ntu", "S001C001P001R001A001.skeleton")
    other = tmp_path / "copy.skeleton"  # the same file twice is refused; a copy is a camera
    other.write_bytes(one.read_bytes())
    recording = read_recording([f"a={one}", f"b={other}"])
    (pair,) = sync_report(recording)
    assert pair["synchronised"] and "frame k" in pair["reason"]


def test_info_describes_every_file_in_the_shared_data():
    files = [p for p in sorted(shared().rglob("*")) if p.is_file()
             and p.suffix in (".skeleton", ".csv", ".json")]
    assert len(files) >= 7 + 6 + 51 * 3 - 10
    for path in files:
        report = describe_recording(read_recording([f"cam={path}"]))
        (camera,) = report["cameras"]
        assert camera["frames"] > 0
        assert camera["rate_hz"] == pytest.approx(30.0, rel=0.01)
        if "orientations" in path.name:
            assert not camera["has_positions"] and camera["has_orientations"]


@pytest.mark.parametrize("pattern, skeleton", [
    ("ntu/*.skeleton", "kinect_v2"),
    ("azure_kinect_dual/*/positions_3d.csv", "azure_kinect"),
    ("nw_ucla/a0[1-3]_*.json", "kinect_v1"),
])
def test_typical_bone_lengths_match_the_real_recordings(pattern, skeleton):
    """The built-in lengths are within 35 % of the median measured on tracked joints."""
    files = sorted(shared().glob(pattern))
    sk = get_skeleton(skeleton)
    measured = [[] for _ in range(len(sk.bones))]
    for path in files:
        stream = read_file(path).streams()[0]
        assert stream.skeleton is sk
        for k, (parent, child) in enumerate(sk.bones):
            both = (stream.states[..., parent] == 2) & (stream.states[..., child] == 2)
            length = np.linalg.norm(stream.positions[..., parent, :] -
                                    stream.positions[..., child, :], axis=-1)
            measured[k].extend(length[both].tolist())
    medians = np.array([np.median(m) for m in measured])
    ratio = medians / sk.bone_lengths
    worst = int(np.argmax(np.abs(np.log(ratio))))
    assert np.all((ratio > 0.65) & (ratio < 1.35)), (
        f"{sk.joint_names[sk.bones[worst, 1]]}: measured {medians[worst]:.3f} m, "
        f"typical {sk.bone_lengths[worst]:.3f} m")
