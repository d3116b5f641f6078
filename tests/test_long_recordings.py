"""Long recordings in bounded memory: sources read in ranges, fusion in chunks, calibration
on windows; each the same computation as reading, fusing or calibrating the whole at once."""

from __future__ import annotations

import importlib.util
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import SHARED_DATA, shared
from skelfuse.errors import InputError
from skelfuse.fusion import fuser as pipeline
from skelfuse.fusion import offline
from skelfuse.fusion.config import FusionConfig
from skelfuse.io import read_file, read_recording
from skelfuse.io.native import write_native
from skelfuse.io.source import open_recording
from skelfuse.pipeline.offline import fuse_files
from skelfuse.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


def _benchmark(name: str):
    """A module of benchmarks/ (the long-recording generator lives there, with its timing)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def rig():
    return simulate("cmu_131_01", "thesis-90", "kinect2", 2, people=2).recording


# ----- sources read in ranges are the files read whole ----------------------------------

def _same_source_and_file(spec: str) -> None:
    source = open_recording([spec], stream_bytes=0)
    whole = read_recording([spec])
    assert source.camera_names == whole.camera_names
    for name, stream in whole.cameras.items():
        part = source.cameras[name]
        np.testing.assert_array_equal(part.timestamps, stream.timestamps)
        np.testing.assert_array_equal(part.body_ids, stream.body_ids)
        assert part.load().equals(stream, orientations=False)
        lo, hi = stream.n_frames // 3, stream.n_frames // 3 + 57
        piece = part.frames(lo, hi)
        np.testing.assert_array_equal(piece.positions, stream.positions[lo:hi])
        np.testing.assert_array_equal(piece.states, stream.states[lo:hi])


@pytest.mark.parametrize("relative", ["01_master/positions_3d.csv", "02_sub/positions_3d.csv"])
def test_an_indexed_azure_csv_reads_the_frames_a_whole_read_gives(relative):
    _same_source_and_file(f"cam={shared('azure_kinect_dual', *relative.split('/'))}")


def test_an_indexed_azure_csv_with_crlf_a_bom_and_two_bodies(tmp_path):
    from test_azure import csv_header, csv_row  # the Azure tests' own file builders

    rows = [csv_row(33_333 * (k // 2), 1 + k % 2, offset=float(k)) for k in range(40)]
    path = tmp_path / "two.csv"
    path.write_bytes(b"\xef\xbb\xbf" + ("\r\n".join([csv_header(), *rows]) + "\r\n\r\n").encode())
    _same_source_and_file(str(path))
    assert read_file(path).streams()[0].n_bodies == 2


@pytest.mark.parametrize("layout", ["sections", "interleaved", "unordered"])
def test_an_indexed_skelfuse_csv_reads_the_frames_a_whole_read_gives(rig, tmp_path, monkeypatch,
                                                                    layout):
    """Cameras one after the other (as skelfuse writes them), or their rows mixed (each
    camera's frames in order), scanned in small blocks so frames straddle them; a file whose
    frames go back and forth is read whole, with the same result."""
    from skelfuse.io import csv_index
    from skelfuse.io.csv import write_camera_csv

    path = tmp_path / "rig.csv"
    write_camera_csv(rig.streams(), path)
    if layout != "sections":
        header, *rows = path.read_text().splitlines()
        by_camera = [[r for r in rows if r.split(",")[7] == n] for n in rig.camera_names]
        mixed = [r for group in zip(*by_camera, strict=False) for r in group]
        mixed += [r for group in by_camera for r in group[len(mixed) // len(by_camera):]]
        if layout == "unordered":
            mixed.append(mixed.pop(0))  # the first frame's first row comes last
        path.write_text("\r\n".join([header, *mixed]) + "\r\n")
    monkeypatch.setattr(csv_index, "_BLOCK_BYTES", 4096)
    _same_source_and_file(str(path))


def test_an_indexed_native_recording_reads_what_a_whole_read_gives(rig, tmp_path):
    path = tmp_path / "rig.skf"
    write_native(rig, path)
    _same_source_and_file(str(path))
    source = open_recording([str(path)], stream_bytes=0)
    np.testing.assert_array_equal(source.truth.positions, rig.truth.positions)
    assert list(source.calibration.cameras) == rig.camera_names


def test_a_bad_value_deep_in_an_indexed_file_names_the_same_line(tmp_path):
    master = shared("azure_kinect_dual", "01_master", "positions_3d.csv")
    lines = master.read_text().splitlines()
    fields = lines[1200].split(";")
    fields[10] = "oops"
    lines[1200] = ";".join(fields)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as whole:
        read_file(path)
    with pytest.raises(InputError) as indexed:
        open_recording([str(path)], stream_bytes=0)
    assert str(whole.value) == str(indexed.value)
    assert "line 1201" in str(indexed.value) and "'oops' is not a number" in str(indexed.value)


# ----- fused in chunks, the same numbers ------------------------------------------------

@pytest.mark.parametrize("changes", [
    {}, {"filter": {"kind": "none"}}, {"filter": {"kind": "holt"}},
    {"filter": {"kind": "one-euro"}}, {"filter": {"fixed_lag": 0}},
    {"filter": {"kind": "particle"}, "particles": {"count": 200}},
    {"filter": {"motion": "zero-velocity"}, "rule": {"rule": "extended-best-camera"}},
])
def test_fusing_in_chunks_gives_exactly_one_pass(rig, monkeypatch, changes):
    config = FusionConfig().with_changes(**changes)
    whole = pipeline.fuse_recording(rig, config=config)
    monkeypatch.setattr(pipeline, "CHUNK_BYTES", 1)  # chunks of 16 ticks
    chunked = pipeline.fuse_recording(rig, config=config)
    np.testing.assert_array_equal(chunked.positions, whole.positions)
    np.testing.assert_array_equal(chunked.person_ids, whole.person_ids)
    np.testing.assert_array_equal(chunked.timestamps, whole.timestamps)


def test_smoothing_in_windows_matches_one_pass_within_a_micrometre(rig, monkeypatch):
    config = FusionConfig().with_changes(filter={"smooth": True},
                                         constraints={"enabled": False})
    whole = pipeline.fuse_recording(rig, config=config)
    monkeypatch.setattr(pipeline, "CHUNK_BYTES", 1)
    monkeypatch.setattr(offline, "SMOOTH_WINDOW", 50)
    monkeypatch.setattr(offline, "SMOOTH_LOOKAHEAD", 60)
    windowed = pipeline.fuse_recording(rig, config=config)
    assert np.nanmax(np.abs(windowed.positions - whole.positions)) < 1e-6
    np.testing.assert_array_equal(np.isnan(windowed.positions), np.isnan(whole.positions))


def test_the_file_written_as_it_goes_is_the_file_of_the_whole(rig, tmp_path, monkeypatch):
    path = tmp_path / "rig.skf"
    write_native(rig, path)
    expected = pipeline.fuse_recording(rig)
    fuse_files([str(path)], tmp_path / "whole.csv")  # the recording in one chunk
    monkeypatch.setattr(pipeline, "CHUNK_BYTES", 1)
    result = fuse_files([str(path)], tmp_path / "chunks.csv")
    assert (tmp_path / "chunks.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    assert result.ticks == expected.timestamps.size and result.people == 2


# ----- calibrated on windows --------------------------------------------------------------

def test_a_long_recording_calibrates_on_windows_as_well_as_whole():
    from skelfuse.calibrate import calibrate
    from skelfuse.calibrate.session import calibrate_source
    from skelfuse.io.source import RecordingSource
    from skelfuse.sim.chain import chain_motion
    from test_calibrate import _errors, _walks

    recording = simulate(chain_motion(_walks(), 240.0, seed=5), "front-3", "kinect2",
                         5).recording
    names = recording.camera_names
    windows = calibrate_source(RecordingSource.from_recording(recording), seconds=60.0)
    assert windows.extra["windows"]["count"] == 2 and all(windows.extra["windows"]["used"])
    rotation, translation, clock = _errors(windows, recording.calibration, names)
    assert rotation <= 0.5 and translation <= 3.0 and clock <= 0.5
    whole = calibrate(recording)
    w_rot, w_trans, _ = _errors(whole, recording.calibration, names)
    assert rotation <= w_rot + 0.3 and translation <= w_trans + 2.0


# ----- memory that does not grow with the recording --------------------------------------

def _peak_mb(command: list[str]) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    done = subprocess.run([sys.executable, "-c", "import resource, subprocess, sys; "
                           "subprocess.run(sys.argv[1:], check=True, capture_output=True); "
                           "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)",
                           *command], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert before >= 0
    return int(done.stdout) / 1024


def test_three_times_longer_takes_no_more_memory(tmp_path):
    if not (SHARED_DATA / "azure_kinect_dual").exists():
        pytest.skip("real data not present: ../shared/data/azure_kinect_dual (the long "
                    "recording is made of it)")
    long = _benchmark("long_recording")
    peaks = []
    for minutes in (1, 3):
        folder = tmp_path / f"{minutes}"
        folder.mkdir()
        master, sub = long.make_long(folder, 60.0 * minutes)
        peaks.append(_peak_mb([sys.executable, "-m", "skelfuse", "fuse", f"master={master}",
                               f"sub={sub}", "-o", str(folder / "fused.csv")]))
        assert (folder / "fused.csv").stat().st_size > 1e6 * minutes
    # a reader that held the whole recording grew by about 50 MB a minute of it
    print(f"peak memory: {peaks[0]:.0f} MB for 1 min, {peaks[1]:.0f} MB for 3 min")
    assert peaks[1] < peaks[0] + 40, peaks
