"""The command line: info, convert, demo, and one-line errors with exit status 2."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import make_stream, shared
from skelfuse.commands.main import main
from skelfuse.io import read_file
from skelfuse.io.csv import read_csv, write_camera_csv
from skelfuse.io.ntu import write_ntu


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "skelfuse", *args], capture_output=True,
                          text=True, timeout=120)


def test_help_imports_nothing_heavy():
    """``skelfuse --help`` must be instant: the CLI module may not import numpy or a stage."""
    code = ("import sys; from skelfuse.commands.main import build_parser; build_parser(); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('numpy', 'scipy', 'numba', 'matplotlib', 'aiohttp') or m.startswith('skelfuse.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == str(["skelfuse.commands", "skelfuse.commands.common",
                                      "skelfuse.commands.main"])
    result = _run("--help")
    assert result.returncode == 0 and "info" in result.stdout and "convert" in result.stdout


def test_info_reports_format_frames_rate_bodies_and_states(capsys):
    path = shared("ntu", "S001C003P008R002A058.skeleton")
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "NTU RGB+D .skeleton" in out
    assert "frames    70, 2.33 s at 30.00 Hz (no timestamps: 30 Hz assumed)" in out
    assert "2.00 per frame" in out
    assert "% tracked" in out and "% inferred" in out


def test_info_on_several_files_judges_synchronisation(capsys):
    master = shared("azure_kinect_dual", "02_master", "positions_3d.csv")
    sub = shared("azure_kinect_dual", "02_sub", "positions_3d.csv")
    assert main(["info", "--json", f"master={master}", f"sub={sub}"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [c["name"] for c in report["cameras"]] == ["master", "sub"]
    assert report["cameras"][1]["dropped_frames"] >= 1
    assert report["sync"][0]["synchronised"] is True


def test_two_unnamed_azure_files_ask_for_names(capsys):
    master = shared("azure_kinect_dual", "01_master", "positions_3d.csv")
    sub = shared("azure_kinect_dual", "01_sub", "positions_3d.csv")
    assert main(["info", str(master), str(sub)]) == 2
    err = capsys.readouterr().err
    assert "both called 'positions_3d'" in err and "NAME=PATH" in err


def test_convert_writes_exactly_the_csv_input_layout(tmp_path, capsys):
    source = shared("ntu", "S001C001P001R001A001.skeleton")
    out = tmp_path / "out.csv"
    assert main(["convert", f"front={source}", "-o", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == "frame,time,body,joint,x,y,z,camera,state"
    assert lines[1] == "0,0.0,72057594037931101,SpineBase,0.2181153,0.1725972,3.785547,front,2"
    assert len(lines) == 1 + 103 * 25
    (stream,) = read_csv(out)
    assert stream.equals(read_file(source, "front").streams()[0], orientations=False)


def test_convert_between_every_writable_format(tmp_path):
    stream = make_stream("k2", n_frames=4)
    ntu = tmp_path / "k2.skeleton"
    write_ntu(stream, ntu)
    for target in ("x.skf", "x.csv", "y.skeleton"):
        assert main(["convert", str(ntu), "-o", str(tmp_path / target)]) == 0
        back = read_file(tmp_path / target).streams()[0]
        np.testing.assert_array_equal(back.positions, stream.positions)
    assert main(["convert", str(ntu), "-o", str(tmp_path / "z.skf"), "--compress"]) == 0
    assert read_file(tmp_path / "z.skf").streams()[0].n_frames == 4


def test_several_cameras_cannot_go_into_one_skeleton_file(tmp_path, capsys):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    write_camera_csv([make_stream("a")], a)
    write_camera_csv([make_stream("b")], b)
    assert main(["convert", str(a), str(b), "-o", str(tmp_path / "c.skeleton")]) == 2
    assert "holds one camera" in capsys.readouterr().err


@pytest.mark.parametrize("content, message", [
    ("", "empty file"),
    ("hello world\n", "unrecognised format"),
    ("3\n1\n", "truncated"),
    ("frame,time,body,joint,x,y,z\n0,0.0,1,SpineBase,0.1,nan,3\n", "line 2: y 'nan'"),
])
def test_bad_input_is_one_line_on_stderr_and_exit_2(tmp_path, content, message):
    path = tmp_path / "bad.skeleton"
    path.write_text(content)
    result = _run("info", str(path))
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert str(path) in lines[0] and message in lines[0]


def test_missing_files_and_output_folders_are_exit_2(tmp_path):
    result = _run("info", str(tmp_path / "nope.csv"))
    assert result.returncode == 2 and "nope.csv" in result.stderr
    source = tmp_path / "a.csv"
    write_camera_csv([make_stream()], source)
    result = _run("convert", str(source), "-o", str(tmp_path / "no" / "such" / "x.csv"))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "no").exists()
    assert _run("frobnicate").returncode == 2


def test_demo_runs_with_no_files_and_writes_its_outputs(tmp_path):
    out = tmp_path / "demo"
    result = _run("demo", "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert {"recording.skf", "calibration.json", "fused.csv", "error_per_joint.png",
            "trajectory_HandRight.png", "report.html"} <= set(os.listdir(out))
    lines = result.stdout.strip().splitlines()
    for row in ("best camera (", "naive average", "confidence-weighted average",
                "winner-takes-all", "Holt", "One Euro", "thesis: sequential",
                "thesis: extended-best-camera", "skelfuse ("):
        assert any(line.startswith(row) for line in lines), row
    # the INTERFACES.md contract for the last line, and fusion beating the best camera
    match = re.fullmatch(r"demo: fused MPJPE ([0-9.]+) mm, best camera ([0-9.]+) mm", lines[-1])
    assert match, lines[-1]
    assert float(match.group(1)) < float(match.group(2))
    # what the demo wrote reads back, with its ground truth
    recording = read_file(out / "recording.skf")
    assert recording.truth is not None and len(recording.cameras) == 3


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    assert main(["simulate", "--motion", "cmu_131_01", "--rig", "thesis-90", "-o", str(out),
                 "--export", "skeleton"]) == 0
    return out


@pytest.mark.parametrize("flags", [[], ["--filter", "none"], ["--filter", "holt"],
                                   ["--filter", "one-euro"], ["--smooth"],
                                   ["--rule", "extended-best-camera", "--motion-model", "zv"],
                                   ["--no-constraints", "--no-outliers", "--process-noise", "2"]])
def test_fuse_writes_the_output_layout_and_beats_the_best_camera(simulated, tmp_path, capsys,
                                                                  flags):
    out = tmp_path / "fused.csv"
    assert main(["fuse", str(simulated / "recording.skf"), "-o", str(out), *flags]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == "frame,time,body,joint,x,y,z,spread"
    assert lines[1].split(",")[2] == "0"  # person id
    # each joint's uncertainty, metres: never missing, typically a centimetre or two (a
    # joint only one camera infers, seen from behind, unfiltered: over half a metre)
    spreads = np.array([float(line.split(",")[7]) for line in lines[1:]])
    assert np.all((spreads > 1e-4) & (spreads < 1.0)), (spreads.min(), spreads.max())
    assert 0.005 < np.median(spreads) < 0.05, np.median(spreads)
    capsys.readouterr()
    assert main(["eval", str(out), "--truth", str(simulated / "recording.skf")]) == 0
    table = capsys.readouterr().out.splitlines()
    fused = float(table[3].split()[1])
    best = float(next(line for line in table if line.startswith("best camera"))
                 .split(")")[1].split()[0])
    assert fused < best


def test_fuse_on_exported_skeleton_files_with_their_calibration(simulated, tmp_path, capsys):
    out = tmp_path / "fused.csv"
    inputs = [str(simulated / f"cam{k}.skeleton") for k in (1, 2)]
    assert main(["fuse", *inputs, "--calibration", str(simulated / "calibration.json"),
                 "-o", str(out)]) == 0
    assert "fused 2 cameras into 1 person" in capsys.readouterr().out


def test_fuse_without_a_calibration_calibrates_first_and_says_so(tmp_path, capsys):
    master = shared("azure_kinect_dual", "01_master", "positions_3d.csv")
    sub = shared("azure_kinect_dual", "01_sub", "positions_3d.csv")
    out = tmp_path / "fused.csv"
    assert main(["fuse", f"master={master}", f"sub={sub}", "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert "no calibration given: calibrated from the skeletons first" in captured.err
    assert "verdict good" in captured.err and "master-sub" in captured.err
    rows = out.read_text().splitlines()
    assert len(rows) > 1336 * 30


def test_fuse_errors_are_one_line(simulated, tmp_path):
    bad = tmp_path / "calib.json"
    bad.write_text('{"cameras": {"cam1": {"world_from_camera": '
                   '[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}}')
    inputs = [str(simulated / f"cam{k}.skeleton") for k in (1, 2)]
    result = _run("fuse", *inputs, "--calibration", str(bad), "-o", str(tmp_path / "x.csv"))
    assert result.returncode == 2
    assert "camera 'cam2' is missing from the calibration" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    result = _run("fuse", *inputs, "-o", str(tmp_path / "x.csv"), "--filter", "particle",
                  "--grid", "-0.01")
    assert result.returncode == 2 and "--grid: must be a number from 0 to 0.05" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_config_defaults_print_as_loadable_toml(tmp_path, capsys):
    assert main(["config", "--defaults"]) == 0
    text = capsys.readouterr().out
    assert "[filter]" in text and "[outliers]" in text and "gate = 40.0" in text
    path = tmp_path / "c.toml"
    path.write_text(text)
    assert main(["config", str(path)]) == 0
    assert capsys.readouterr().out.strip() == text.strip()


def test_calibrate_writes_a_calibration_fuse_accepts(tmp_path, capsys):
    master = shared("azure_kinect_dual", "01_master", "positions_3d.csv")
    sub = shared("azure_kinect_dual", "01_sub", "positions_3d.csv")
    calib = tmp_path / "calib.json"
    assert main(["calibrate", f"master={master}", f"sub={sub}", "-o", str(calib)]) == 0
    out = capsys.readouterr().out
    assert "verdict: good" in out and "pair master-sub" in out
    data = json.loads(calib.read_text())
    assert set(data["cameras"]) == {"master", "sub"}
    assert data["reference"] == "master" and data["floor"]["normal"] == [0.0, 1.0, 0.0]
    assert data["quality"]["verdict"] == "good"
    assert 20 < data["quality"]["pairs"]["master-sub"]["median_mm"] < 35
    assert main(["fuse", f"master={master}", f"sub={sub}", "--calibration", str(calib),
                 "-o", str(tmp_path / "f.csv")]) == 0
    assert "calibrated from the skeletons" not in capsys.readouterr().err


@pytest.mark.parametrize("toml, message", [
    ("[association]\nmax_people = 2.5\n", "association.max_people must be a whole number"),
    ("[filter]\nsmooth = \"no\"\n", "filter.smooth must be true or false"),
    ("[labels]\nmirror = \"cam1\"\n", "labels.mirror must be a list of names"),
    ("rate = -5\n", "rate must be 0"),
])
def test_bad_config_values_are_one_line_errors(simulated, tmp_path, toml, message):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    result = _run("fuse", str(simulated / "recording.skf"), "--config", str(path),
                  "-o", str(tmp_path / "x.csv"))
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and str(path) in result.stderr
