"""Northwestern-UCLA Multiview JSON reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import assert_input_error
from skelfuse.io import detect_format, nwucla, read_file
from skelfuse.model.skeletons import KINECT_V1

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
NW_UCLA = DATA / "nw_ucla"

HIP_CENTER = KINECT_V1.index("HipCenter")
HEAD = KINECT_V1.index("Head")
SHOULDER_LEFT = KINECT_V1.index("ShoulderLeft")
SHOULDER_RIGHT = KINECT_V1.index("ShoulderRight")


def shared_files() -> list[Path]:
    files = sorted(NW_UCLA.glob("*.json"))
    if not files:
        pytest.skip(f"../shared/data not present: no {NW_UCLA}/*.json")
    return files


def test_shared_files_read():
    files = shared_files()
    assert len(files) == 153  # 51 triplets of subject 1
    left_of_right = []
    for path in files:
        assert nwucla.sniff(path.read_bytes()[:4096], str(path)), path
        (stream,) = nwucla.read(str(path), None)
        document = json.loads(path.read_text())
        assert stream.name == path.stem
        assert stream.source_format == "nw-ucla"
        assert stream.timestamps_nominal
        assert stream.n_joints == 20
        assert stream.n_frames == len(document["skeletons"]) > 0
        assert stream.n_bodies == 1
        np.testing.assert_allclose(stream.timestamps, np.arange(stream.n_frames) / 30.0)
        assert (stream.body_ids == 0).all()  # no frame of the release is empty
        # every joint tracked, except joints at exactly the origin (missing data)
        at_origin = (np.array(document["skeletons"]) == 0).all(axis=-1)
        np.testing.assert_array_equal(stream.states[:, 0] == 2, ~at_origin)
        assert np.isfinite(stream.positions[:, 0][~at_origin]).all()
        positions = stream.positions[:, 0]
        assert np.mean(positions[:, HEAD, 1] > positions[:, HIP_CENTER, 1]) > 0.9
        left_of_right.append(
            np.mean(positions[:, SHOULDER_LEFT, 0] < positions[:, SHOULDER_RIGHT, 0])
        )
        assert stream.metadata["file_name"] == path.stem
        assert stream.metadata["label"] == document["label"]
        assert stream.metadata["path"] == str(path)
    # Kinect v2 convention (x to the sensor's left): facing the camera, the left shoulder
    # is at smaller x. Some views see the person turned away for part of the action.
    assert np.median(left_of_right) > 0.95


def test_shared_zero_joints_are_not_tracked():
    path = NW_UCLA / "a04_s01_e01_v01.json"
    if not path.is_file():
        pytest.skip(f"../shared/data not present: {path} is missing")
    (stream,) = nwucla.read(str(path), None)
    not_tracked = np.argwhere(stream.states[:, 0] == 0)
    assert set(not_tracked[:, 0]) == {34}
    assert len(not_tracked) == 6
    assert np.isnan(stream.positions[34, 0, not_tracked[:, 1]]).all()


# --------------------------------------------------------------------------------------
# Synthetic files


def skeleton_frame(k: int) -> list[list[float]]:
    return [[0.1 * j - 0.5, 0.05 * j, 3.0 + 0.01 * k] for j in range(20)]


def write_ucla(tmp_path: Path, skeletons, name: str = "a01_s01_e00_v01.json", **extra):
    path = tmp_path / name
    document = {"file_name": path.stem, "skeletons": skeletons, "label": 1, **extra}
    path.write_text(json.dumps(document))
    return path


def test_synthetic_reads(tmp_path):
    path = write_ucla(tmp_path, [skeleton_frame(k) for k in range(3)])
    (stream,) = nwucla.read(str(path), "view1")
    assert stream.name == "view1"
    np.testing.assert_allclose(stream.positions[2, 0, 4], [-0.1, 0.2, 3.02])
    assert (stream.states == 2).all()
    np.testing.assert_allclose(stream.timestamps, [0, 1 / 30, 2 / 30])
    assert stream.metadata == {"path": str(path), "file_name": path.stem, "label": 1}


def test_all_zero_frame_has_no_body(tmp_path):
    frames = [skeleton_frame(0), [[0, 0, 0]] * 20, skeleton_frame(2)]
    (stream,) = nwucla.read(str(write_ucla(tmp_path, frames)), None)
    np.testing.assert_array_equal(stream.body_ids[:, 0], [0, -1, 0])
    assert np.isnan(stream.positions[1]).all()
    assert (stream.states[1] == 0).all()
    assert (stream.states[[0, 2]] == 2).all()


def test_only_empty_frames(tmp_path):
    (stream,) = nwucla.read(str(write_ucla(tmp_path, [[[0, 0, 0]] * 20] * 2)), None)
    assert stream.n_frames == 2
    assert stream.n_bodies == 0


def test_sniff():
    assert nwucla.sniff(b'{"file_name": "a01", "skeletons": [[[0.1, 0.2', "a.json")
    assert nwucla.sniff(b'\xef\xbb\xbf\n{ "skeletons" : []}', "a")
    assert not nwucla.sniff(b'{"frames": [{"bodies": [{"skeletons": 1}]}]}', "a.json")
    assert not nwucla.sniff(b'[{"skeletons": []}]', "a.json")
    assert not nwucla.sniff(b"", "a.json")
    assert not nwucla.sniff(b'{"skel', "a.json")


def ucla_error(path: Path, *patterns: str, frame: int | None = None, line: int | None = None):
    assert_input_error(lambda p: nwucla.read(p, None), path, *patterns, frame=frame, line=line)


def test_truncated(tmp_path):
    path = tmp_path / "cut.json"
    text = json.dumps({"file_name": "cut", "skeletons": [skeleton_frame(k) for k in range(4)]})
    path.write_text(text[:-50])
    ucla_error(path, "not valid JSON", line=1)


def test_truncated_multiline(tmp_path):
    path = tmp_path / "cut.json"
    text = json.dumps({"skeletons": [skeleton_frame(k) for k in range(4)]}, indent=2)
    cut = text[: len(text) // 3]
    path.write_text(cut)
    ucla_error(path, "not valid JSON", line=cut.count("\n") + 1)


def test_wrong_joint_count(tmp_path):
    frames = [skeleton_frame(0), skeleton_frame(1)[:19]]
    ucla_error(write_ucla(tmp_path, frames), "expected 20 joints, got 19", frame=1)


def test_joint_with_two_numbers(tmp_path):
    frames = [skeleton_frame(0) for _ in range(3)]
    frames[2][7] = [0.1, 0.2]
    ucla_error(write_ucla(tmp_path, frames), "joint HandLeft", "expected 3 numbers", frame=2)


@pytest.mark.parametrize("value", [float("nan"), float("-inf")])
def test_non_finite(tmp_path, value):
    frames = [skeleton_frame(0) for _ in range(2)]
    frames[1][3][2] = value
    ucla_error(write_ucla(tmp_path, frames), "joint Head", "not finite", frame=1)


def test_huge_integer(tmp_path):
    path = tmp_path / "big.json"
    frames = json.dumps([skeleton_frame(0)]).replace("3.0", "1" + "0" * 400, 1)
    path.write_text(f'{{"skeletons": {frames}}}')
    ucla_error(path, "joint HipCenter", "not finite", frame=0)


def test_text_where_a_number_belongs(tmp_path):
    frames = [skeleton_frame(0)]
    frames[0][0][0] = "0.5"
    ucla_error(write_ucla(tmp_path, frames), "joint HipCenter", "expected 3 numbers", frame=0)


def test_number_where_a_list_belongs(tmp_path):
    ucla_error(write_ucla(tmp_path, [skeleton_frame(0), 5]), "frame is 5", frame=1)
    ucla_error(write_ucla(tmp_path, 5, name="b.json"), "skeletons is not a list")


def test_no_skeletons_key(tmp_path):
    path = tmp_path / "other.json"
    path.write_text('{"file_name": "x"}')
    ucla_error(path, "no skeletons")


def test_top_level_not_an_object(tmp_path):
    path = tmp_path / "list.json"
    path.write_text("[[[0.1, 0.2, 0.3]]]")
    ucla_error(path, "expected a JSON object")


def test_empty_file(tmp_path):
    path = tmp_path / "empty.json"
    path.write_bytes(b"")
    ucla_error(path, "empty file")


def test_no_frames(tmp_path):
    ucla_error(write_ucla(tmp_path, []), "no frames")


def test_bad_utf8(tmp_path):
    path = tmp_path / "latin.json"
    path.write_bytes(b'{"file_name": "\xe9",\n "skeletons": []}')
    ucla_error(path, "not UTF-8", line=1)


@given(st.binary(max_size=300))
def test_sniff_never_raises(head):
    assert nwucla.sniff(head, "x.json") in (True, False)
    assert nwucla.sniff(b'{"' + head, "x.json") in (True, False)


def test_detect_format_picks_nwucla(tmp_path):
    path = write_ucla(tmp_path, [skeleton_frame(0), skeleton_frame(1)])
    assert detect_format(path) == "nw-ucla"
    recording = read_file(path)
    assert recording.camera_names == [path.stem]
    assert recording.streams()[0].source_format == "nw-ucla"
