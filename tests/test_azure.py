"""Azure Kinect readers: the JSON of the Body Tracking SDK and the ``;``-separated CSV."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import assert_input_error
from skelfuse.errors import InputError
from skelfuse.io import azure_csv, azure_json, detect_format, read_file
from skelfuse.model.skeletons import AZURE_KINECT

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
AZURE = DATA / "azure_kinect_dual"

#: Data rows counted in each shared file (one body per row, one row per frame).
RECORDED_FRAMES = {
    "01_master/positions_3d.csv": 1336,
    "01_master/orientations_3d.csv": 1336,
    "01_sub/positions_3d.csv": 1370,
    "01_sub/orientations_3d.csv": 1370,
    "02_master/positions_3d.csv": 1223,
    "02_sub/positions_3d.csv": 1262,
}

PELVIS = AZURE_KINECT.index("PELVIS")
HEAD = AZURE_KINECT.index("HEAD")
SDK_JOINT_NAMES = [n.replace("SPINE_NAVEL", "SPINE_NAVAL") for n in AZURE_KINECT.joint_names]


def shared_file(relative: str) -> Path:
    path = AZURE / relative
    if not path.is_file():
        pytest.skip(f"../shared/data not present: {path} is missing")
    return path


def count_confidences(path: Path) -> dict[int, int]:
    """Count the values of every ``(c)`` column directly from the text."""
    lines = path.read_text().splitlines()
    header = lines[0].split(";")
    columns = [i for i, name in enumerate(header) if name.endswith("(c)")]
    counts: dict[int, int] = {}
    for line in lines[1:]:
        fields = line.split(";")
        for i in columns:
            level = int(fields[i])
            counts[level] = counts.get(level, 0) + 1
    return counts


# --------------------------------------------------------------------------------------
# The real recordings


@pytest.mark.parametrize("relative", sorted(RECORDED_FRAMES))
def test_shared_csv_reads(relative):
    path = shared_file(relative)
    assert azure_csv.sniff(path.read_bytes()[:4096], str(path))
    (stream,) = azure_csv.read(str(path), None)
    assert stream.name == path.stem
    assert stream.source_format == "azure-csv"
    assert stream.n_frames == RECORDED_FRAMES[relative]
    assert stream.n_joints == 32
    assert stream.n_bodies == 1
    assert (stream.bodies_per_frame() == 1).all()
    step_us = np.median(np.diff(stream.timestamps)) * 1e6
    assert step_us == pytest.approx(33_333, abs=50)
    assert stream.metadata["path"] == str(path)


@pytest.mark.parametrize("relative", [r for r in sorted(RECORDED_FRAMES) if "positions" in r])
def test_shared_positions_metres_and_flip(relative):
    path = shared_file(relative)
    (stream,) = azure_csv.read(str(path), "cam")
    assert stream.name == "cam"
    assert stream.metadata["content"] == "positions"
    positions = stream.positions[:, 0]  # (T, 32, 3), one body
    assert np.isfinite(positions).all()  # NONE joints keep their predicted positions
    assert ((positions[..., 2] > 0.3) & (positions[..., 2] < 6.0)).all()
    assert (np.abs(positions[..., :2]) < 3.0).all()
    # Azure y points down, ours up: the head is above the pelvis in every frame
    assert (positions[:, HEAD, 1] > positions[:, PELVIS, 1]).all()

    counts = count_confidences(path)
    states = stream.states[:, 0]
    assert (states == 0).sum() == counts.get(0, 0)
    assert (states == 1).sum() == counts.get(1, 0)
    assert (states == 2).sum() == counts.get(2, 0) + counts.get(3, 0)

    # the first row's pelvis, converted by hand
    fields = path.read_text().splitlines()[1].split(";")
    x, y, z = (float(v) for v in fields[3:6])
    np.testing.assert_allclose(positions[0, PELVIS], [-x / 1000, -y / 1000, z / 1000])
    assert stream.timestamps[0] == int(fields[0]) / 1e6


@pytest.mark.parametrize("relative", [r for r in sorted(RECORDED_FRAMES) if "orientations" in r])
def test_shared_orientations(relative):
    path = shared_file(relative)
    (stream,) = azure_csv.read(str(path), None)
    assert stream.metadata["content"] == "orientations"
    assert not stream.has_positions
    assert np.isnan(stream.positions).all()
    assert (stream.states == 0).all()
    assert stream.orientations is not None
    quaternions = stream.orientations[:, 0]
    assert quaternions.shape == (RECORDED_FRAMES[relative], 32, 4)
    np.testing.assert_allclose(np.linalg.norm(quaternions, axis=-1), 1.0, atol=1e-3)
    fields = path.read_text().splitlines()[1].split(";")
    np.testing.assert_array_equal(quaternions[0, PELVIS], [float(v) for v in fields[2:6]])


# --------------------------------------------------------------------------------------
# Synthetic CSV


def csv_header(components: str = "cxyz") -> str:
    columns = [f"{joint} ({c})" for joint in AZURE_KINECT.joint_names for c in components]
    return ";".join(["timestamp", "body_idx", *columns])


def csv_row(timestamp: int, body: int, confidence: int = 2, offset: float = 0.0) -> str:
    fields = [str(timestamp), str(body)]
    for j in range(32):
        fields += [str(confidence), f"{10.0 * j + offset:.3f}", f"{-5.0 * j:.3f}", "2000.0"]
    return ";".join(fields)


def write_csv(tmp_path: Path, rows: list[str], name: str = "cam.csv", header: str | None = None):
    path = tmp_path / name
    path.write_text("\n".join([csv_header() if header is None else header, *rows]) + "\n")
    return path


def test_csv_bodies_sharing_a_timestamp_are_one_frame(tmp_path):
    rows = [
        csv_row(1000, 1, 2),
        csv_row(1000, 4, 1, offset=100.0),
        csv_row(34333, 4, 3, offset=100.0),
        csv_row(34333, 1, 0),
    ]
    path = write_csv(tmp_path, rows)
    (stream,) = azure_csv.read(str(path), None)
    assert stream.name == "cam"
    np.testing.assert_allclose(stream.timestamps, [0.001, 0.034333])
    np.testing.assert_array_equal(stream.body_ids, [[1, 4], [1, 4]])
    np.testing.assert_array_equal(stream.states[:, :, 0], [[2, 1], [0, 2]])
    # joint 3: x = 30 mm (+100 for body 4), y = -15 mm, z = 2 m
    np.testing.assert_allclose(stream.positions[1, 1, 3], [-0.13, 0.015, 2.0])
    np.testing.assert_allclose(stream.positions[1, 0, 3], [-0.03, 0.015, 2.0])


def test_csv_with_crlf_and_no_confidence_columns(tmp_path):
    header = csv_header("xyz")
    row = ";".join(["5", "0", *["1.0;2.0;3000.0"] * 32])
    path = tmp_path / "crlf.csv"
    path.write_bytes(f"{header}\r\n{row}\r\n".encode())
    (stream,) = azure_csv.read(str(path), None)
    assert (stream.states == 2).all()
    np.testing.assert_allclose(stream.positions[0, 0, 0], [-0.001, -0.002, 3.0])


def test_csv_sniff():
    assert azure_csv.sniff(csv_header().encode(), "x.csv")
    assert azure_csv.sniff(b"\xef\xbb\xbfTIMESTAMP;body_idx;PELVIS (c)\n", "x.txt")
    assert not azure_csv.sniff(b"frame,time,body,joint,x,y,z\n", "x.csv")
    assert not azure_csv.sniff(b"timestamp,body_idx\n", "x.csv")
    assert not azure_csv.sniff(b"\xff\xfe\x00", "x.csv")
    assert not azure_csv.sniff(b"", "x.csv")


def csv_error(path: Path, *patterns: str, line: int | None = None) -> None:
    assert_input_error(lambda p: azure_csv.read(p, None), path, *patterns, line=line)


def test_csv_truncated_last_row(tmp_path):
    text = "\n".join([csv_header(), csv_row(0, 1), csv_row(33333, 1)])
    path = tmp_path / "cut.csv"
    path.write_text(text[: len(text) - 40])
    with pytest.raises(InputError, match=r"cut\.csv: line 3: expected 130 .*truncated"):
        azure_csv.read(str(path), None)


def test_csv_truncated_inside_the_header(tmp_path):
    path = tmp_path / "cut.csv"
    path.write_text(csv_header()[:200])
    csv_error(path, "column", line=1)


def test_csv_header_only(tmp_path):
    path = write_csv(tmp_path, [])
    csv_error(path, "no data rows", line=2)


def test_csv_text_where_a_number_belongs(tmp_path):
    row = csv_row(33333, 1).split(";")
    row[2 + 4 * 3 + 2] = "abc"  # NECK (y)
    path = write_csv(tmp_path, [csv_row(0, 1), ";".join(row)])
    csv_error(path, r"'NECK \(y\)'", "'abc' is not a number", line=3)


def test_csv_empty_field(tmp_path):
    row = csv_row(0, 1).split(";")
    row[0] = ""
    path = write_csv(tmp_path, [";".join(row)])
    csv_error(path, "'timestamp'", "empty field", line=2)


@pytest.mark.parametrize("token", ["nan", "inf", "-Infinity", "1e400"])
def test_csv_non_finite(tmp_path, token):
    row = csv_row(33333, 1).split(";")
    row[2 + 4 * 31 + 3] = token  # EAR_RIGHT (z)
    path = write_csv(tmp_path, [csv_row(0, 1), ";".join(row)])
    csv_error(path, r"'EAR_RIGHT \(z\)'", "not a finite number", line=3)


def test_csv_empty_file(tmp_path):
    path = tmp_path / "empty.csv"
    path.write_bytes(b"")
    csv_error(path, "empty file")


def test_csv_non_monotonic(tmp_path):
    path = write_csv(tmp_path, [csv_row(0, 1), csv_row(66666, 1), csv_row(33333, 1)])
    csv_error(path, "non-monotonic timestamp", line=4)


def test_csv_duplicate_timestamp_and_body(tmp_path):
    rows = [csv_row(0, 1), csv_row(33333, 1), csv_row(33333, 2), csv_row(33333, 1)]
    path = write_csv(tmp_path, rows)
    csv_error(path, "duplicate timestamp 33333 µs for body_idx 1", "line 3", line=5)


def test_csv_unknown_joint_name(tmp_path):
    header = csv_header().replace("NOSE (", "SNOUT (")
    path = write_csv(tmp_path, [csv_row(0, 1)], header=header)
    csv_error(path, "unknown joint name 'SNOUT'", line=1)


def test_csv_missing_joint(tmp_path):
    header = ";".join(csv_header().split(";")[:-4])
    path = write_csv(tmp_path, [csv_row(0, 1)], header=header)
    csv_error(path, r"no 'EAR_RIGHT \(x\)' column", "32 Azure Kinect joints", line=1)


def test_csv_bad_utf8(tmp_path):
    path = tmp_path / "latin.csv"
    path.write_bytes(f"{csv_header()}\n{csv_row(0, 1)}\n".encode() + b"\xe9t\xe9\n")
    csv_error(path, "not UTF-8", line=3)


def test_csv_bad_confidence(tmp_path):
    row = csv_row(0, 1).split(";")
    row[2 + 4 * 5] = "7"  # SHOULDER_LEFT (c)
    path = write_csv(tmp_path, [";".join(row)])
    csv_error(path, r"'SHOULDER_LEFT \(c\)'", "confidence '7'", line=2)


def test_csv_fractional_body_idx(tmp_path):
    path = write_csv(tmp_path, [csv_row(0, 1).replace("0;1;", "0;1.5;", 1)])
    csv_error(path, "body_idx is '1.5'", line=2)


def test_csv_blank_line_in_the_middle(tmp_path):
    path = write_csv(tmp_path, [csv_row(0, 1), "", csv_row(33333, 1)])
    csv_error(path, "empty line", line=3)


def test_csv_orientation_and_position_columns_mixed(tmp_path):
    header = csv_header().replace("PELVIS (c)", "PELVIS (w)")
    path = write_csv(tmp_path, [csv_row(0, 1)], header=header)
    csv_error(path, "cannot mix", line=1)


# --------------------------------------------------------------------------------------
# Synthetic JSON


def json_body(body_id: int, base: float, confidence: list[int] | None = None) -> dict:
    body = {
        "body_id": body_id,
        "joint_positions": [[base + j, -2.0 * j, 1500.0 + j] for j in range(32)],
        "joint_orientations": [[1.0, 0.0, 0.0, 0.0] for _ in range(32)],
    }
    if confidence is not None:
        body["confidence_level"] = list(confidence)
    return body


def json_document() -> dict:
    levels = [0, 1, 2, 3] * 8
    return {
        "bone_list": [["SPINE_CHEST", "SPINE_NAVAL"], ["SPINE_NAVAL", "PELVIS"]],
        "frames": [
            {
                "frame_id": 0,
                "num_bodies": 2,
                "timestamp_usec": 533333,
                "bodies": [json_body(7, 100.0, levels), json_body(3, -400.0)],
            },
            {
                "frame_id": 1,
                "num_bodies": 2,
                "timestamp_usec": 566666,
                # listed in the other order: each body keeps its slot
                "bodies": [json_body(3, -390.0), json_body(7, 110.0, levels)],
            },
        ],
        "joint_names": SDK_JOINT_NAMES,
        "k4abt_sdk_version": "1.1.2",
    }


def write_json(tmp_path: Path, document, name: str = "body.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(document, indent=1))
    return path


def test_json_reads_positions_states_and_slots(tmp_path):
    path = write_json(tmp_path, json_document())
    assert azure_json.sniff(path.read_bytes()[:4096], str(path))
    (stream,) = azure_json.read(str(path), None)
    assert stream.name == "body"
    assert stream.source_format == "azure-json"
    np.testing.assert_allclose(stream.timestamps, [0.533333, 0.566666])
    np.testing.assert_array_equal(stream.body_ids, [[7, 3], [7, 3]])
    # mm -> m, x and y flipped: joint 5 of body 7 in frame 0 is (105, -10, 1505) mm
    np.testing.assert_allclose(stream.positions[0, 0, 5], [-0.105, 0.010, 1.505])
    np.testing.assert_allclose(stream.positions[1, 0, 5], [-0.115, 0.010, 1.505])
    np.testing.assert_allclose(stream.positions[1, 1, 5], [0.385, 0.010, 1.505])
    # confidence NONE, LOW, MEDIUM, HIGH -> 0, 1, 2, 2; no confidence -> tracked
    np.testing.assert_array_equal(stream.states[:, 0, :4], [[0, 1, 2, 2]] * 2)
    assert (stream.states[:, 1] == 2).all()
    # positions of NONE joints are kept (the SDK's predictions)
    assert np.isfinite(stream.positions).all()
    np.testing.assert_array_equal(stream.orientations[..., 0], 1.0)
    assert stream.metadata["path"] == str(path)


def test_json_joint_names_in_another_order(tmp_path):
    document = json_document()
    document["joint_names"] = SDK_JOINT_NAMES[::-1]
    path = write_json(tmp_path, document)
    (stream,) = azure_json.read(str(path), "renamed")
    assert stream.name == "renamed"
    # the file's first joint is EAR_RIGHT (skeleton index 31): x = 100 mm
    np.testing.assert_allclose(stream.positions[0, 0, 31], [-0.1, 0.0, 1.5])
    np.testing.assert_array_equal(stream.states[0, 0, [31, 30, 29, 28]], [0, 1, 2, 2])


def test_json_frame_without_bodies(tmp_path):
    document = json_document()
    document["frames"][1]["bodies"] = []
    document["frames"][1]["num_bodies"] = 0
    (stream,) = azure_json.read(str(write_json(tmp_path, document)), None)
    np.testing.assert_array_equal(stream.body_ids, [[7, 3], [-1, -1]])
    assert np.isnan(stream.positions[1]).all()
    assert (stream.states[1] == 0).all()


def test_json_sniff():
    head = json.dumps(json_document()).encode()[:4096]
    assert azure_json.sniff(head, "x.json")
    assert azure_json.sniff(b'\xef\xbb\xbf  {"frames": [', "x")
    assert not azure_json.sniff(b'{"file_name": "a", "skeletons": [[[0, 0, 0]]]}', "x.json")
    assert not azure_json.sniff(b'{"meta": {"frames": 3}}', "x.json")
    assert not azure_json.sniff(b'["frames"]', "x.json")
    assert not azure_json.sniff(b"timestamp;body_idx", "x.json")
    assert not azure_json.sniff(b'{"fra', "x.json")
    assert not azure_json.sniff(b"\xff\xfe{", "x.json")


def json_error(path: Path, *patterns: str, frame: int | None = None, line: int | None = None):
    assert_input_error(lambda p: azure_json.read(p, None), path, *patterns, frame=frame,
                       line=line)


def test_json_truncated(tmp_path):
    path = tmp_path / "cut.json"
    text = json.dumps(json_document(), indent=1)
    path.write_text(text[: len(text) // 2])
    expected_line = text[: len(text) // 2].count("\n") + 1
    json_error(path, "not valid JSON", line=expected_line)


def test_json_wrong_joint_count(tmp_path):
    document = json_document()
    del document["frames"][1]["bodies"][0]["joint_positions"][-1]
    json_error(write_json(tmp_path, document), "joint_positions of body 3 has 31 joints", frame=1)


def test_json_wrong_joint_names_count(tmp_path):
    document = json_document()
    document["joint_names"] = SDK_JOINT_NAMES[:25]
    json_error(write_json(tmp_path, document), "joint_names has 25 names")


def test_json_unknown_joint_name(tmp_path):
    document = json_document()
    document["joint_names"] = [*SDK_JOINT_NAMES[:-1], "TAIL"]
    json_error(write_json(tmp_path, document), "unknown joint name 'TAIL'")


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_json_non_finite(tmp_path, value):
    document = json_document()
    document["frames"][1]["bodies"][1]["joint_positions"][4][1] = value
    json_error(
        write_json(tmp_path, document),
        "joint_positions of body 7 of joint CLAVICLE_LEFT",
        "not finite",
        frame=1,
    )


def test_json_text_where_a_number_belongs(tmp_path):
    document = json_document()
    document["frames"][0]["bodies"][0]["joint_positions"][2][0] = "12.5"
    json_error(write_json(tmp_path, document), "joint SPINE_CHEST", "expected 3 numbers", frame=0)


def test_json_text_timestamp(tmp_path):
    document = json_document()
    document["frames"][1]["timestamp_usec"] = "566666"
    json_error(write_json(tmp_path, document), "timestamp_usec is text", frame=1)


def test_json_number_where_a_list_belongs(tmp_path):
    document = json_document()
    document["frames"][0]["bodies"][1]["joint_orientations"] = 5
    json_error(write_json(tmp_path, document), "joint_orientations of body 3 is a number", frame=0)


def test_json_frames_not_a_list(tmp_path):
    json_error(write_json(tmp_path, {"frames": 3}), "frames")


def test_json_top_level_not_an_object(tmp_path):
    json_error(write_json(tmp_path, [1, 2]), "expected a JSON object")


def test_json_empty_file(tmp_path):
    path = tmp_path / "empty.json"
    path.write_text("  \n")
    json_error(path, "empty file")


def test_json_no_frames(tmp_path):
    document = json_document()
    document["frames"] = []
    json_error(write_json(tmp_path, document), "no frames")


def test_json_num_bodies_mismatch(tmp_path):
    document = json_document()
    document["frames"][1]["num_bodies"] = 3
    json_error(
        write_json(tmp_path, document), "num_bodies is 3 but the frame lists 2 bodies", frame=1
    )


def test_json_duplicate_timestamp(tmp_path):
    document = json_document()
    document["frames"][1]["timestamp_usec"] = 533333
    json_error(write_json(tmp_path, document), "duplicate timestamp", frame=1)


def test_json_non_monotonic_timestamp(tmp_path):
    document = json_document()
    document["frames"][1]["timestamp_usec"] = 500000
    json_error(write_json(tmp_path, document), "non-monotonic timestamp", frame=1)


def test_json_body_listed_twice(tmp_path):
    document = json_document()
    document["frames"][0]["bodies"][1]["body_id"] = 7
    json_error(write_json(tmp_path, document), "body_id 7 appears twice", frame=0)


def test_json_bad_confidence(tmp_path):
    document = json_document()
    document["frames"][1]["bodies"][1]["confidence_level"][6] = 4
    json_error(
        write_json(tmp_path, document), "confidence_level of body 7, joint ELBOW_LEFT", frame=1
    )


def test_json_bad_utf8(tmp_path):
    path = tmp_path / "latin.json"
    path.write_bytes(b'{\n"frames": [],\n"source_file": "caf\xe9.mkv"}\n')
    json_error(path, "not UTF-8", line=3)


# --------------------------------------------------------------------------------------
# The format protocol


@given(st.binary(max_size=300))
def test_sniffers_never_raise(head):
    assert azure_json.sniff(head, "x.json") in (True, False)
    assert azure_json.sniff(b'{"' + head, "x.json") in (True, False)
    assert azure_csv.sniff(head, "x.csv") in (True, False)


def test_detect_format_picks_the_azure_readers(tmp_path):
    json_path = write_json(tmp_path, json_document(), name="master.json")
    csv_path = write_csv(tmp_path, [csv_row(0, 1), csv_row(33333, 1)], name="sub.csv")
    assert detect_format(json_path) == "azure-json"
    assert detect_format(csv_path) == "azure-csv"
    assert read_file(json_path).camera_names == ["master"]
    recording = read_file(csv_path, "renamed")
    assert recording.camera_names == ["renamed"]
    assert recording.streams()[0].n_frames == 2
