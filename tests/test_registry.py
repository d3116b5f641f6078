"""The format registry: every format recognises its own files and no other's, writes what
it reads back, and a format added at runtime is read, written and shown like the built-in
ones."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import make_stream
from skelfuse.errors import InputError
from skelfuse.io import (
    FORMATS,
    Format,
    detect_format,
    format_title,
    get_format,
    output_format,
    read_file,
    read_recording,
    register_format,
    unregister_format,
    write,
)
from skelfuse.io.atomic import atomic_write_text
from skelfuse.model.recording import CameraStream, Recording
from skelfuse.model.skeletons import AZURE_KINECT, KINECT_V1, get_skeleton

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

BUILT_IN = ["native", "ntu", "azure-json", "nw-ucla", "azure-csv", "csv"]


def _azure_json(path: Path) -> None:
    joints = [name.replace("SPINE_NAVEL", "SPINE_NAVAL") for name in AZURE_KINECT.joint_names]
    body = {"body_id": 1, "joint_positions": [[10.0 * j, -5.0 * j, 2000.0] for j in range(32)],
            "joint_orientations": [[1.0, 0.0, 0.0, 0.0]] * 32}
    frames = [{"frame_id": k, "num_bodies": 1, "timestamp_usec": 33333 * k, "bodies": [body]}
              for k in range(3)]
    path.write_text(json.dumps({"frames": frames, "joint_names": joints}))


def _nw_ucla(path: Path) -> None:
    frame = [[0.1 * j, 0.05 * j, 2.5] for j in range(KINECT_V1.n_joints)]
    path.write_text(json.dumps({"file_name": path.stem, "skeletons": [frame] * 3}))


def _azure_csv(path: Path) -> None:
    header = ["timestamp", "body_idx"] + [f"{joint} ({c})" for joint in AZURE_KINECT.joint_names
                                          for c in "cxyz"]
    rows = [";".join([str(33333 * k), "0"] + [v for j in range(32)
                                              for v in ("2", f"{10.0 * j}", "0.0", "2000.0")])
            for k in range(3)]
    path.write_text("\n".join([";".join(header), *rows]) + "\n")


@pytest.fixture(scope="module")
def samples(tmp_path_factory) -> dict[str, Path]:
    """A small file of every built-in format, by format name."""
    folder = tmp_path_factory.mktemp("samples")
    recording = Recording.from_streams([make_stream("cam", n_frames=4)])
    out = {"native": folder / "cam.skf", "ntu": folder / "cam.skeleton",
           "csv": folder / "cam.csv", "azure-json": folder / "cam.json",
           "nw-ucla": folder / "ucla.json", "azure-csv": folder / "azure.csv"}
    for name in ("native", "ntu", "csv"):
        write(recording, out[name])
    _azure_json(out["azure-json"])
    _nw_ucla(out["nw-ucla"])
    _azure_csv(out["azure-csv"])
    return out


def test_the_built_in_formats_are_registered_in_sniffing_order():
    assert list(FORMATS) == BUILT_IN
    assert [fmt.output_name for fmt in FORMATS.writable()] == ["skf", "skeleton", "csv"]


@pytest.mark.parametrize("name", BUILT_IN)
def test_every_format_sniffs_its_own_sample_and_no_other(samples, name):
    fmt = get_format(name)
    for owner, path in samples.items():
        head = path.read_bytes()[:4096]
        assert fmt.sniff(head, str(path)) == (owner == name), f"{name} on {owner}'s sample"
    assert detect_format(samples[name]) == name
    recording = read_file(samples[name])
    assert recording.streams()[0].n_frames >= 3


def test_unknown_format_names_list_the_valid_ones():
    with pytest.raises(InputError, match=r"^unknown format 'bvh' \(expected native, ntu, "
                       r"azure-json, nw-ucla, azure-csv or csv\)$"):
        get_format("bvh")
    with pytest.raises(InputError, match=r"^unknown output format 'ntu' \(expected csv, "
                       r"skeleton or skf\)$"):
        output_format("-", "ntu")


def test_unknown_output_extensions_list_the_writable_ones():
    with pytest.raises(InputError, match=r"^x\.bvh: cannot write \.bvh: name the output \.csv, "
                       r"\.skeleton, \.skf \(the extension picks the format\)$"):
        output_format("x.bvh")
    with pytest.raises(InputError, match="cannot write a file without an extension"):
        write(Recording.from_streams([make_stream()]), "noextension")


def test_an_unrecognised_file_names_every_format_title(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("hello\n")
    with pytest.raises(InputError, match="unrecognised format") as caught:
        detect_format(path)
    for fmt in FORMATS.values():
        assert fmt.title in str(caught.value)


@pytest.mark.parametrize("output_name", ["skf", "skeleton", "csv"])
def test_every_writable_format_round_trips_through_the_registry(tmp_path, output_name):
    fmt = FORMATS.writer(output_name)
    stream = make_stream("cam", n_frames=6, n_bodies=2, seed=3)
    recording = Recording.from_streams([stream])
    path = tmp_path / f"cam.{output_name}"
    assert output_format(path) == output_name
    write(recording, path)
    back = read_file(path)
    assert detect_format(path) == fmt.name
    assert back.equals(recording, orientations=False)
    # the entry's own writer, called directly, writes the same
    again = tmp_path / f"cam2.{output_name}"
    fmt.write(Recording.from_streams([stream.renamed("cam2")]), again)
    assert read_file(again).equals(Recording.from_streams([stream.renamed("cam2")]),
                                   orientations=False)


def test_the_native_writer_takes_its_options(tmp_path):
    recording = Recording.from_streams([make_stream()])
    native = get_format("native")
    native.write(recording, tmp_path / "a.skf", created=None)
    native.write(recording, tmp_path / "b.skf", created=None)
    assert (tmp_path / "a.skf").read_bytes() == (tmp_path / "b.skf").read_bytes()
    native.write(recording, tmp_path / "c.skf", compress=True, created=None)
    assert read_file(tmp_path / "c.skf").equals(recording)
    assert "compress" in native.write_options


def test_ntu_writes_one_camera_only(tmp_path):
    two = Recording.from_streams([make_stream("a"), make_stream("b")])
    with pytest.raises(InputError, match=r"two\.skeleton: an NTU \.skeleton file holds one "
                       "camera, the input has 2"):
        write(two, tmp_path / "two.skeleton")
    assert not (tmp_path / "two.skeleton").exists()


def test_titles_come_from_the_registry():
    assert format_title("azure-csv") == "Azure Kinect CSV"
    assert format_title("simulated") == "simulated"  # not a file format: its own name


def test_a_second_writer_of_an_extension_is_refused():
    clash = Format("other-csv", "another CSV", (".csv",), lambda head, path: False,
                   lambda path, name: [], write=lambda recording, path: None)
    with pytest.raises(ValueError, match=r"\.csv already goes to 'csv'"):
        register_format(clash)
    with pytest.raises(ValueError, match="already registered"):
        register_format(get_format("csv"))
    assert list(FORMATS) == BUILT_IN


def test_importing_the_readers_loads_no_format_code():
    code = ("import sys, skelfuse.io; "
            "print(sorted(m for m in sys.modules if m.startswith('skelfuse.io.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "['skelfuse.io.registry']"


# ----- a format added at runtime -----------------------------------------------------

TOY_MAGIC = "TOY1"


def _toy_sniff(head: bytes, path: str) -> bool:
    return head.startswith(TOY_MAGIC.encode() + b"\n")


def _toy_read(path: str, name: str | None) -> list[CameraStream]:
    """``TOY1`` then one line per frame: time, then x y z of each Kinect v2 joint (one body)."""
    lines = Path(path).read_text().splitlines()[1:]
    values = np.array([[float(v) for v in line.split()] for line in lines])
    skeleton = get_skeleton("kinect_v2")
    positions = values[:, 1:].reshape(len(lines), 1, skeleton.n_joints, 3)
    return [CameraStream(name or Path(path).stem, skeleton, values[:, 0], positions,
                         np.full(positions.shape[:3], 2, np.uint8),
                         np.zeros((len(lines), 1), np.int64), source_format="toy")]


def _toy_write(recording: Recording, path: str) -> None:
    (stream,) = recording.streams()
    rows = [" ".join(repr(v) for v in [t, *stream.positions[k, 0].ravel().tolist()])
            for k, t in enumerate(stream.timestamps.tolist())]
    atomic_write_text(path, "\n".join([TOY_MAGIC, *rows]) + "\n")


@pytest.fixture
def toy():
    fmt = register_format(Format("toy", "Toy text skeletons", (".toy",), _toy_sniff, _toy_read,
                                 write=_toy_write), before="csv")
    yield fmt
    unregister_format("toy")
    assert "toy" not in FORMATS


def test_a_format_registered_at_runtime_is_sniffed_read_and_written(tmp_path, toy):
    assert list(FORMATS) == [*BUILT_IN[:-1], "toy", "csv"]
    stream = make_stream("walk", n_frames=5)
    stream.states[:] = 2
    stream.body_ids[:] = 0
    path = tmp_path / "walk.toy"
    assert output_format(path) == "toy"
    write(Recording.from_streams([stream]), path)
    renamed = tmp_path / "walk.data"  # content, not the name, says what it is
    renamed.write_bytes(path.read_bytes())
    assert detect_format(renamed) == "toy"
    back = read_recording([f"walk={renamed}"])
    assert back.equals(Recording.from_streams([stream]))
    assert format_title("toy") == "Toy text skeletons"


def test_a_format_registered_at_runtime_reaches_the_command_line(tmp_path, toy, capsys):
    from skelfuse.commands.main import main

    source = tmp_path / "cam.csv"
    write(Recording.from_streams([make_stream("cam", n_frames=4)]), source)
    out = tmp_path / "cam.toy"
    assert main(["convert", str(source), "-o", str(out)]) == 0
    assert out.read_text().startswith("TOY1\n")
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    assert "format    Toy text skeletons" in capsys.readouterr().out
