"""NTU RGB+D .skeleton reader and writer."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import make_stream, shared
from skelfuse.errors import InputError
from skelfuse.io import detect_format, read_file
from skelfuse.io.ntu import read_ntu, write_ntu

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

# Frames and bodies per frame, counted from the files themselves.
NTU_FILES = {
    "S001C001P001R001A001": (103, 1),
    "S001C001P001R001A002": (158, 1),
    "S001C001P001R001A011": (82, 1),
    "S001C003P008R002A058": (70, 2),
    "S002C001P003R001A003": (100, 1),
    "S003C001P015R001A034": (71, 1),
    "S004C002P003R001A017": (124, 1),
}


@pytest.mark.parametrize("stem", sorted(NTU_FILES))
def test_real_ntu_files_read_with_their_frame_and_body_counts(stem):
    path = shared("ntu", f"{stem}.skeleton")
    assert detect_format(path) == "ntu"
    stream = read_ntu(path)
    frames, bodies = NTU_FILES[stem]
    assert stream.name == stem
    assert stream.n_frames == frames
    assert (stream.bodies_per_frame() == bodies).all()
    assert stream.positions.shape == (frames, bodies, 25, 3)
    np.testing.assert_allclose(stream.timestamps, np.arange(frames) / 30.0)
    assert stream.timestamps_nominal
    shares = stream.state_shares()
    assert 0.81 <= shares["tracked"] <= 0.96  # the data README's 81–96 %
    assert shares["tracked"] + shares["inferred"] == pytest.approx(1.0)
    # metres in the Kinect v2 camera frame: the person stands 1.5–5 m in front, head up
    z = stream.positions[..., 2]
    assert 1.0 < np.nanmedian(z) < 5.0
    head, base = stream.positions[..., 3, 1], stream.positions[..., 0, 1]
    assert (head > base).mean() > 0.95


def test_first_joint_of_the_first_file_is_read_exactly():
    stream = read_ntu(shared("ntu", "S001C001P001R001A001.skeleton"))
    np.testing.assert_array_equal(stream.positions[0, 0, 0], [0.2181153, 0.1725972, 3.785547])
    np.testing.assert_array_equal(stream.orientations[0, 0, 0],
                                  [-0.2059419, 0.05349901, 0.9692109, -0.1239193])
    assert stream.body_ids[0, 0] == 72057594037931101
    assert stream.states[0, 0, 5] == 1  # ElbowLeft inferred in the file


def test_two_person_file_keeps_each_body_in_its_slot():
    stream = read_ntu(shared("ntu", "S001C003P008R002A058.skeleton"))
    assert stream.n_bodies == 2
    ids = stream.body_ids
    assert len(set(ids[:, 0])) == 1 and len(set(ids[:, 1])) == 1 and ids[0, 0] != ids[0, 1]


def test_crlf_and_lf_files_read_the_same(tmp_path):
    text = shared("ntu", "S001C001P001R001A011.skeleton").read_bytes()
    assert b"\r\n" in text
    lf = tmp_path / "lf.skeleton"
    lf.write_bytes(text.replace(b"\r\n", b"\n"))
    crlf = read_ntu(shared("ntu", "S001C001P001R001A011.skeleton"), "x")
    assert read_ntu(lf, "x").equals(crlf)


def test_frames_with_no_bodies_are_frames_with_empty_slots(tmp_path):
    stream = make_stream(n_frames=4)
    stream.body_ids[1] = -1
    stream.positions[1] = np.nan
    stream.states[1] = 0
    path = tmp_path / "gap.skeleton"
    write_ntu(stream, path)
    back = read_ntu(path)
    assert back.n_frames == 4
    assert list(back.bodies_per_frame()) == [1, 0, 1, 1]
    np.testing.assert_array_equal(back.positions, stream.positions)


def test_written_files_read_back_exactly_and_look_like_ntu(tmp_path):
    stream = make_stream(n_frames=6, n_bodies=2)
    path = tmp_path / "out.skeleton"
    write_ntu(stream, path)
    lines = path.read_bytes().split(b"\r\n")
    assert lines[0] == b"6" and lines[1] == b"2" and len(lines[2].split()) == 10
    assert len(lines[4].split()) == 12
    back = read_file(path).streams()[0]
    assert back.equals(stream.renamed("out"), orientations=False)


def test_writer_refuses_other_skeletons(tmp_path):
    with pytest.raises(InputError, match="Kinect v2 joints"):
        write_ntu(make_stream(skeleton="azure"), tmp_path / "x.skeleton")


def _good_text(bodies_per_frame=(1, 1)) -> list[str]:
    lines = [str(len(bodies_per_frame))]
    for n in bodies_per_frame:
        lines.append(str(n))
        for b in range(n):
            lines.append(f"{100 + b} 0 1 1 1 1 0 0.01 0.02 2")
            lines.append("25")
            lines.extend("0.1 0.2 3.0 250 200 1000 500 1 0 0 0 2" for _ in range(25))
    return lines


@pytest.mark.parametrize(
    "mutate, message, line",
    [
        (lambda L: L[:40], "truncated: the file ends inside a body's joints", None),
        (lambda L: L[:29], "truncated: the file ends where the body count should be", 30),
        (lambda L: L[:3], "truncated: the file ends where the joint count", 4),
        (lambda L: [L[0]], "truncated: the file ends where the body count", 2),
        (lambda L: L[:3] + ["24"] + L[4:], "expected 25 joints, got 24", 4),
        (lambda L: L[:10] + ["0.1 0.2 nan 250 200 1000 500 1 0 0 0 2"] + L[11:],
         "field 3 is not a finite number", 11),
        (lambda L: L[:10] + ["0.1 0.2 abc 250 200 1000 500 1 0 0 0 2"] + L[11:],
         "field 3 is 'abc', not a number", 11),
        (lambda L: L[:10] + ["0.1 0.2 3 250 200 1000 500 1 0 0 0"] + L[11:],
         "expected a joint line of 12 numbers, got 11", 11),
        (lambda L: L[:10] + ["0.1 0.2 3 250 200 1000 500 1 0 0 0 7"] + L[11:],
         "tracking state '7' is not 0, 1 or 2", 11),
        (lambda L: [L[0], "2", *L[2:]], "expected a body line of 10 fields", 30),
        (lambda L: ["x", *L[1:]], "expected the frame count", 1),
        (lambda L: ["0"], "frame count is 0: the recording is empty", 1),
        (lambda L: [*L, "5"], "unexpected data after the last of the 2 frames", 58),
    ],
)
def test_bad_files_give_one_clear_line(tmp_path, mutate, message, line):
    path = tmp_path / "bad.skeleton"
    path.write_text("\n".join(mutate(_good_text())) + "\n")
    with pytest.raises(InputError, match=message) as caught:
        read_ntu(path)
    text = str(caught.value)
    assert "\n" not in text and text.startswith(str(path))
    if line is not None:
        assert f"line {line}" in text


def test_empty_and_binary_files_are_named(tmp_path):
    empty = tmp_path / "empty.skeleton"
    empty.write_text("")
    with pytest.raises(InputError, match="empty file"):
        read_ntu(empty)
    binary = tmp_path / "bin.skeleton"
    binary.write_bytes(b"2\n1\n\xff\xfe")
    with pytest.raises(InputError, match="not a text file"):
        read_ntu(binary)
