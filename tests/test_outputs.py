"""Outputs never destroy data: not an input, not a link or a device, not half written.

Each test is one of the findings of issue 11, run as a user would run the command: the input
must come out byte for byte as it went in, the old output must survive a refusal, and links,
FIFOs, standard output and permissions must be what they were.
"""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import make_stream, shared, simulate_folder
from skelfuse.commands.main import main
from skelfuse.errors import InputError
from skelfuse.io.atomic import atomic_open, is_stream
from skelfuse.io.csv import read_csv, write_camera_csv


def _run(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "skelfuse", *args], capture_output=True,
                          timeout=300, **kwargs)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """A simulated front-3 recording, with each camera exported as a CSV."""
    return simulate_folder(tmp_path_factory, "front-3")


def _bytes(*paths) -> list[bytes]:
    return [p.read_bytes() for p in paths]


def _one_line(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err
    return err


# ----- an output that is one of the inputs -------------------------------------------------

def test_fuse_refuses_to_write_over_its_recording_through_any_path(sim, tmp_path, capsys):
    recording = sim / "recording.skf"
    before = recording.read_bytes()
    link = tmp_path / "link.skf"
    link.symlink_to(recording)
    hard = tmp_path / "hard.skf"
    os.link(recording, hard)
    for output in (recording, link, hard, tmp_path / ".." / tmp_path.name / "hard.skf"):
        assert main(["fuse", str(recording), "-o", str(output)]) == 2
        _one_line(capsys, "is also an input", "would destroy")
    assert main(["fuse", str(link), "-o", str(hard)]) == 2  # two spellings of one file
    _one_line(capsys, "is also an input")
    assert recording.read_bytes() == before and link.is_symlink()


def test_fuse_refuses_its_calibration_and_config_as_output(sim, tmp_path, capsys):
    config = tmp_path / "c.toml"
    config.write_text("[rule]\nrule = \"average\"\n")
    calibration = sim / "calibration.json"
    before = _bytes(config, calibration)
    inputs = [str(sim / f"cam{k}.csv") for k in (1, 2, 3)]
    for output, flag in ((calibration, "--calibration"), (config, "--config")):
        other = str(config if flag == "--config" else calibration)
        assert main(["fuse", *inputs, flag, other, "-o", str(output)]) == 2
        _one_line(capsys, "is also an input")
    assert _bytes(config, calibration) == before


def test_calibrate_refuses_to_replace_a_camera_recording(sim, capsys):
    cam1, cam2 = sim / "cam1.csv", sim / "cam2.csv"
    before = _bytes(cam1, cam2)
    assert main(["calibrate", str(cam1), str(cam2), "-o", str(cam2)]) == 2
    _one_line(capsys, "cam2.csv", "is also an input")
    assert _bytes(cam1, cam2) == before


def test_eval_refuses_to_write_its_json_over_the_estimate_or_the_truth(sim, tmp_path, capsys):
    estimate = tmp_path / "f.csv"
    assert main(["fuse", str(sim / "recording.skf"), "-o", str(estimate)]) == 0
    truth = sim / "recording.skf"
    before = _bytes(estimate, truth)
    for target in (estimate, truth):
        assert main(["eval", str(estimate), "--truth", str(truth), "--json", str(target)]) == 2
        assert "is also an input" in capsys.readouterr().err
    assert _bytes(estimate, truth) == before


def test_convert_refuses_to_rewrite_its_input_in_place(tmp_path, capsys):
    source = shared("ntu", "S001C001P001R001A001.skeleton")
    copy = tmp_path / "a.skeleton"
    copy.write_bytes(source.read_bytes())
    assert main(["convert", str(copy), "-o", str(copy)]) == 2
    _one_line(capsys, "is also an input")
    assert main(["convert", str(copy), "-o", str(tmp_path / "." / "a.skeleton")]) == 2
    capsys.readouterr()
    assert copy.read_bytes() == source.read_bytes()  # hand states and lean kept


# ----- links, FIFOs, standard output, permissions ----------------------------------------

def test_a_symlinked_output_stays_a_link_and_its_target_gets_the_data(sim, tmp_path):
    target = tmp_path / "target.csv"
    target.write_text("old\n")
    target.chmod(0o640)
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    assert main(["fuse", str(sim / "recording.skf"), "-o", str(link)]) == 0
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_text().startswith("frame,time,body,joint,x,y,z,spread\n")
    assert stat.S_IMODE(target.stat().st_mode) == 0o640  # the target's permissions kept
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


def test_a_read_only_output_is_refused_and_left_alone(sim, tmp_path, capsys):
    target = tmp_path / "ro.csv"
    target.write_text("keep me\n")
    target.chmod(0o444)
    assert main(["fuse", str(sim / "recording.skf"), "-o", str(target)]) == 2
    _one_line(capsys, "ro.csv", "read-only")
    assert target.read_text() == "keep me\n"


def test_a_fifo_is_streamed_to_not_replaced(sim, tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    received = []
    reader = threading.Thread(target=lambda: received.append(fifo.read_bytes()))
    reader.start()
    assert main(["fuse", str(sim / "recording.skf"), "-o", str(fifo)]) == 0
    reader.join(timeout=60)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert received and received[0].startswith(b"frame,time,body,joint,x,y,z,spread\n")
    assert received[0].count(b"\n") > 1000


def test_dash_and_dev_stdout_write_to_standard_output(sim, tmp_path):
    recording = str(sim / "recording.skf")
    assert is_stream("-") and is_stream("/dev/stdout") and is_stream("/proc/self/fd/1")
    for output in ("-", "/dev/stdout"):
        result = _run("fuse", recording, "-o", output, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        lines = result.stdout.decode().splitlines()
        assert lines[0] == "frame,time,body,joint,x,y,z,spread" and len(lines) > 1000
        # the report goes to stderr, so standard output holds the CSV alone
        assert b"wrote" in result.stderr and not any(line.startswith("fused") for line in lines)
    assert os.listdir(tmp_path) == []  # no file named "-"
    assert os.path.islink("/dev/stdout")
    result = _run("fuse", recording, "-o", "/dev/null")
    assert result.returncode == 0 and stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_convert_to_standard_output_is_csv_unless_asked(tmp_path):
    source = shared("ntu", "S001C001P001R001A001.skeleton")
    result = _run("convert", str(source), "-o", "-")
    assert result.returncode == 0
    assert result.stdout.startswith(b"frame,time,body,joint,x,y,z,camera,state\n")
    result = _run("convert", str(source), "-o", "-", "--to", "skf")
    assert result.returncode == 0 and result.stdout.startswith(b"PK\x03\x04")
    (tmp_path / "out.skf").write_bytes(result.stdout)
    from skelfuse.io import read_file

    assert read_file(tmp_path / "out.skf").streams()[0].n_frames == 103


# ----- names, extensions and folders ---------------------------------------------------

@pytest.mark.parametrize("command, output, message", [
    (["fuse", "{rec}"], "x.skeleton", "name the output .csv"),
    (["fuse", "{rec}"], "fused", "name the output .csv"),
    (["calibrate", "{cam1}", "{cam2}"], "calib.csv", "name the output .json"),
    (["convert", "{cam1}"], "x.txt", "cannot write .txt"),
    (["convert", "{cam1}"], "x", "cannot write a file without an extension"),
    (["convert", "{cam1}", "--to", "skf"], "x.csv", "the name says .csv but"),
    (["convert", "{cam1}", "--compress"], "x.csv", "--compress deflates a .skf"),
])
def test_an_output_extension_that_does_not_fit_is_refused(sim, tmp_path, capsys, command,
                                                          output, message):
    names = {"rec": sim / "recording.skf", "cam1": sim / "cam1.csv", "cam2": sim / "cam2.csv"}
    args = [a.format(**names) for a in command]
    assert main([*args, "-o", str(tmp_path / output)]) == 2
    _one_line(capsys, message)
    assert not (tmp_path / output).exists()


def test_convert_help_names_the_extensions_it_writes():
    result = _run("convert", "--help")
    text = " ".join(result.stdout.decode().split())
    assert "OUT.csv" in text and "OUT.skeleton" in text and "OUT.skf" in text
    assert "Other extensions are refused" in text and "any other extension" not in text


def test_missing_output_folders_are_refused_by_every_command(sim, tmp_path, capsys):
    missing = tmp_path / "no" / "such"
    for args in (["fuse", str(sim / "recording.skf"), "-o", str(missing / "f.csv")],
                 ["simulate", "--motion", "cmu_131_01", "--rig", "front-1", "-o",
                  str(missing / "sim")],
                 ["demo", "-o", str(missing / "demo")],
                 ["calibrate", str(sim / "cam1.csv"), str(sim / "cam2.csv"), "-o",
                  str(missing / "c.json")]):
        assert main(args) == 2, args
        _one_line(capsys, "does not exist")
    assert not (tmp_path / "no").exists()


def test_an_output_that_is_a_folder_is_named_as_the_user_gave_it(sim, tmp_path, capsys):
    folder = tmp_path / "adir.csv"
    folder.mkdir()
    assert main(["fuse", str(sim / "recording.skf"), "-o", str(folder)]) == 2
    err = _one_line(capsys, str(folder), "is a folder")
    assert ".tmp" not in err


def test_a_failed_write_names_the_output_not_a_temporary_file(tmp_path):
    target = tmp_path / "out.csv"
    with pytest.raises(OSError) as caught, atomic_open(target) as f:
        f.write("x")
        raise OSError(28, "No space left on device")
    assert caught.value.filename == str(target)
    assert os.listdir(tmp_path) == []


# ----- interrupted work ----------------------------------------------------------------

def test_sigterm_removes_the_temporary_file_and_keeps_the_old_output(sim, tmp_path):
    output = tmp_path / "pf.csv"
    output.write_text("the old output\n")
    process = subprocess.Popen(
        [sys.executable, "-m", "skelfuse", "fuse", str(sim / "recording.skf"), "-o",
         str(output), "--filter", "particle", "--particles", "200000"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 240
    while not any(p.name.endswith(".tmp") for p in tmp_path.iterdir()):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 143, err
    assert b"terminated" in err
    assert [p.name for p in tmp_path.iterdir()] == ["pf.csv"]
    assert output.read_text() == "the old output\n"


def test_simulate_never_leaves_a_mixed_folder(tmp_path, capsys, monkeypatch):
    out = tmp_path / "sim"
    args = ["simulate", "--motion", "cmu_131_01", "--rig", "front-3", "-o", str(out)]
    assert main([*args, "--export", "csv"]) == 0
    first = sorted(p.name for p in out.iterdir())
    assert "cam1.csv" in first
    # a folder that is not empty is refused, and left as it was
    assert main(args) == 2
    _one_line(capsys, "is not empty", "--overwrite")
    assert sorted(p.name for p in out.iterdir()) == first
    # --overwrite replaces the whole folder: no stale camera files beside the new run
    assert main([*args, "--overwrite", "--seed", "3"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["calibration.json", "recording.skf",
                                                     "truth.csv"]
    # interrupted half way, the folder is the previous run's, and nothing else is left
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    from skelfuse.sim import simulate as module

    real = module._write_simulation

    def interrupted(result, folder, export):
        real(result, folder, None)
        raise KeyboardInterrupt

    monkeypatch.setattr(module, "_write_simulation", interrupted)
    assert main([*args, "--overwrite", "--export", "csv"]) == 130
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim"]


def test_simulate_into_an_empty_folder_fills_it(tmp_path):
    out = tmp_path / "empty"
    out.mkdir()
    assert main(["simulate", "--motion", "cmu_131_01", "--rig", "front-1", "-o",
                 str(out)]) == 0
    assert (out / "recording.skf").is_file()


def test_overwrite_never_deletes_the_motion_clip(tmp_path, capsys):
    from skelfuse.data import __file__ as data_init

    clip = os.path.join(os.path.dirname(data_init), "cmu_131_01.bvh")
    out = tmp_path / "sim"
    out.mkdir()
    own = out / "clip.bvh"
    own.write_bytes(Path(clip).read_bytes())
    assert main(["simulate", "--motion", str(own), "--rig", "front-1", "-o", str(out),
                 "--overwrite"]) == 2
    _one_line(capsys, "holds the motion clip")
    assert own.exists()


# ----- one file given twice --------------------------------------------------------------

def test_one_file_given_twice_is_refused_with_or_without_a_calibration(tmp_path, capsys):
    path = tmp_path / "f.csv"
    write_camera_csv([make_stream("f", n_frames=40)], path)
    calibration = tmp_path / "c.json"
    calibration.write_text('{"cameras": {"a": {"world_from_camera": [[1,0,0,0],[0,1,0,0],'
                           '[0,0,1,0],[0,0,0,1]]}, "b": {"world_from_camera": [[1,0,0,0],'
                           '[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}}')
    for extra in ([], ["--calibration", str(calibration)]):
        assert main(["fuse", f"a={path}", f"b={path}", *extra, "-o",
                     str(tmp_path / "o.csv")]) == 2
        _one_line(capsys, "is given twice")
    assert main(["calibrate", f"a={path}", f"b={tmp_path / '.' / 'f.csv'}", "-o",
                 str(tmp_path / "c2.json")]) == 2
    _one_line(capsys, "is given twice")


def test_reading_is_the_same_as_before_for_a_copy(tmp_path):
    """A copy of a file is another camera (calibration drops copies itself)."""
    path = tmp_path / "f.csv"
    stream = make_stream("f", n_frames=10)
    write_camera_csv([stream], path)
    copy = tmp_path / "g.csv"
    copy.write_bytes(path.read_bytes())
    from skelfuse.io import read_recording

    recording = read_recording([f"a={path}", f"b={copy}"])
    np.testing.assert_array_equal(recording.cameras["b"].positions, stream.positions)
    with pytest.raises(InputError, match="is given twice"):
        read_recording([f"a={path}", f"b={path}"])
    assert read_csv(path)[0].n_frames == 10
