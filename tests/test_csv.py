"""The skelfuse CSV layout: exact round trips, several cameras, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import make_stream
from skelfuse.errors import InputError
from skelfuse.io import detect_format, read_file
from skelfuse.io.csv import read_csv, write_camera_csv
from skelfuse.io.fused_csv import write_fused_csv
from skelfuse.model.recording import Recording

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

HEADER = "frame,time,body,joint,x,y,z,camera,state"


def test_write_then_read_is_exact_for_several_cameras_and_skeletons(tmp_path):
    a = make_stream("front", n_frames=7, n_bodies=2, seed=1)
    b = make_stream("side", n_frames=5, skeleton="azure", seed=2, rate=29.97)
    path = tmp_path / "obs.csv"
    write_camera_csv([a, b], path)
    assert path.read_text().splitlines()[0] == HEADER
    back = read_csv(path)
    assert [s.name for s in back] == ["front", "side"]
    assert back[0].equals(a) and back[1].equals(b)
    assert back[1].skeleton.name == "azure_kinect"


def test_rows_are_every_body_of_every_frame_in_the_camera_frame(tmp_path):
    stream = make_stream(n_frames=3, n_bodies=2)
    stream.positions[1, 0, 4] = np.nan  # a joint without a position is left out
    stream.states[1, 0, 4] = 0
    path = tmp_path / "obs.csv"
    write_camera_csv([stream], path)
    rows = path.read_text().splitlines()[1:]
    assert len(rows) == 3 * 2 * 25 - 1
    frame, _, body, joint, x, _, _, camera, state = rows[0].split(",")
    assert (frame, body, joint, camera) == ("0", "7", "SpineBase", "cam")
    assert float(x) == stream.positions[0, 0, 0, 0] and int(state) == stream.states[0, 0, 0]


def test_fused_layout_reads_as_one_tracked_camera_named_after_the_file(tmp_path):
    positions = np.random.default_rng(3).normal(size=(4, 1, 25, 3))
    positions[2, 0, 7] = np.nan
    path = tmp_path / "fused.csv"
    write_fused_csv(path, np.arange(4) / 30, positions, np.array([0]),
                    [f"{n}" for n in make_stream().skeleton.joint_names])
    assert path.read_text().splitlines()[0] == "frame,time,body,joint,x,y,z,spread"
    (stream,) = read_csv(path)
    assert stream.name == "fused"
    assert (stream.states[np.isfinite(stream.positions[..., 0])] == 2).all()
    np.testing.assert_allclose(stream.positions, positions, atol=5e-7)
    assert np.isnan(stream.positions[2, 0, 7]).all()


def test_content_decides_the_format_not_the_extension(tmp_path):
    stream = make_stream()
    path = tmp_path / "observations.txt"
    write_camera_csv([stream], path)
    assert detect_format(path) == "csv"
    assert read_file(path).streams()[0].equals(stream)


def test_name_equals_path_renames_a_single_camera(tmp_path):
    path = tmp_path / "positions.csv"
    write_camera_csv([make_stream("a")], path)
    assert read_file(path, "left").camera_names == ["left"]
    write_camera_csv([make_stream("a"), make_stream("b")], path)
    with pytest.raises(InputError, match="names one camera, but the file holds 2"):
        read_file(path, "left")


def test_extra_columns_after_the_required_ones_are_allowed(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text(f"{HEADER},note\n0,0.0,1,SpineBase,0.1,0.2,3.0,c,2,hello\n")
    (stream,) = read_csv(path)
    np.testing.assert_array_equal(stream.positions[0, 0, 0], [0.1, 0.2, 3.0])


ROW = "0,0.0,1,SpineBase,0.1,0.2,3.0,c,2"


@pytest.mark.parametrize(
    "body, message, line",
    [
        ("0,0.0,1,SpineBase,0.1,0.2\n", "expected 9 fields, got 6", 2),
        ("0,0.0,1,SpineBase,0.1,nan,3.0,c,2\n", "y 'nan' is not a finite number", 2),
        ("0,0.0,1,SpineBase,0.1,zz,3.0,c,2\n", "y 'zz' is not a number", 2),
        ("0.5,0.0,1,SpineBase,0.1,0.2,3.0,c,2\n", "frame '0.5' is not an integer", 2),
        (f"{ROW}\n0,0.0,1,Tail,0.1,0.2,3.0,c,2\n", "unknown joint name 'Tail'", 3),
        (f"{ROW}\n{ROW}\n", "joint SpineBase of body 1 appears twice in frame 0", 3),
        (f"{ROW}\n1,0.0,1,SpineBase,0.1,0.2,3.0,c,2\n", "duplicate time 0.0 s at frame 1", 3),
        ("1,0.5,1,SpineBase,0.1,0.2,3.0,c,2\n2,0.4,1,SpineBase,0.1,0.2,3.0,c,2\n",
         "non-monotonic time 0.4 s at frame 2", 3),
        (f"{ROW}\n0,0.1,1,SpineMid,0.1,0.2,3.0,c,2\n", "frame 0 of camera 'c' has two different "
         "times", 3),
        ("0,0.0,1,SpineBase,0.1,0.2,3.0,c,3\n", "state 3 is not 0, 1 or 2", 2),
        ("0,0.0,-4,SpineBase,0.1,0.2,3.0,c,2\n", "body -4 is negative", 2),
        ("", "no rows after the header: the recording is empty", None),
    ],
)
def test_bad_rows_name_the_file_and_line(tmp_path, body, message, line):
    path = tmp_path / "bad.csv"
    path.write_text(f"{HEADER}\n{body}")
    with pytest.raises(InputError, match=message) as caught:
        read_csv(path)
    text = str(caught.value)
    assert text.startswith(str(path)) and "\n" not in text
    if line is not None:
        assert f"line {line}:" in text


def test_a_wrong_header_is_refused(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("frame,time,body,joint,x,y\n")
    with pytest.raises(InputError, match="line 1: expected a header starting"):
        read_csv(path)


def test_a_truncated_file_never_reads_partly(tmp_path):
    stream = make_stream(n_frames=3)
    path = tmp_path / "obs.csv"
    write_camera_csv([stream], path)
    data = path.read_bytes()
    cut = tmp_path / "cut.csv"
    cut.write_bytes(data[: len(data) // 2 + 7])
    with pytest.raises(InputError, match="cut.csv: line"):
        read_csv(cut)


def test_recording_refuses_two_cameras_with_one_name(tmp_path):
    with pytest.raises(InputError, match="two cameras are both called 'cam'"):
        Recording.from_streams([make_stream(), make_stream()])
