"""Sinks: a chunk and its frames one by one give the same output, an error leaves no
partial file, ``-`` is standard output, and targets name their sink or say what they may be."""

from __future__ import annotations

import os
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest

from skelfuse.errors import InputError
from skelfuse.io import read_file
from skelfuse.io.fused_csv import FusedCsvWriter
from skelfuse.model.frames import FusedChunk, FusedFrame, PoseCollector
from skelfuse.model.skeletons import get_skeleton
from skelfuse.sinks import (
    SINKS,
    BaseSink,
    CsvSink,
    MemorySink,
    Sink,
    SinkKind,
    SkfSink,
    Tally,
    TeeSink,
    chunk_of,
    frames_of,
    open_sink,
    register_sink,
    resolve_sink,
    unregister_sink,
)

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

SKELETON = get_skeleton("kinect_v2")


def fused_chunks(ticks: int = 40, slots: int = 3, seed: int = 0) -> list[FusedChunk]:
    """Chunks as the tick loop gives them: people coming and going between slots, joints
    without an estimate, a person in a slot with none at all, and ticks with nobody."""
    rng = np.random.default_rng(seed)
    times = 1.5 + np.arange(ticks) / 30.0
    positions = rng.normal(size=(ticks, slots, SKELETON.n_joints, 3)) + (0.0, 1.0, 2.5)
    positions[rng.random(positions.shape[:3]) < 0.2] = np.nan
    ids = np.full((ticks, slots), -1, np.int64)
    ids[:30, 0] = 7
    ids[5:, 1] = 3  # person 3 appears later but in a lower slot than 12
    ids[10:20, 2] = 12
    ids[25:, 2] = 40
    ids[12:14] = -1  # nobody
    positions[:, 2][ids[:, 2] == 40] = np.nan  # a slot that holds a person but no estimate
    positions[ids < 0] = np.nan
    edges = [0, 7, 8, 21, ticks]  # uneven, as a chunked run gives them
    return [FusedChunk(times[a:b], positions[a:b], ids[a:b]) for a, b in pairwise(edges)]


def _csv_bytes(path: Path, write) -> bytes:
    with CsvSink(path) as sink:
        sink.open(SKELETON)
        write(sink)
    return path.read_bytes()


def test_csv_sink_writes_the_same_bytes_a_tick_or_a_chunk_at_a_time(tmp_path):
    chunks = fused_chunks()
    by_chunk = _csv_bytes(tmp_path / "chunks.csv",
                          lambda sink: [sink.write_chunk(c) for c in chunks])
    by_frame = _csv_bytes(tmp_path / "frames.csv",
                          lambda sink: [sink.write(f) for c in chunks for f in frames_of(c)])
    assert by_frame == by_chunk
    whole = FusedChunk(*(np.concatenate([getattr(c, a) for c in chunks])
                         for a in ("times", "positions", "ids")))
    with FusedCsvWriter(tmp_path / "writer.csv", SKELETON.joint_names) as writer:
        writer.write(whole)
    assert (tmp_path / "writer.csv").read_bytes() == by_chunk  # today's writer, byte for byte
    lines = by_chunk.decode().splitlines()
    assert lines[0] == "frame,time,body,joint,x,y,z,spread"
    assert lines[1].startswith("0,1.500000,7,")
    assert {line.split(",")[2] for line in lines[1:]} == {"7", "3", "12"}  # 40: no estimate


def test_csv_sink_output_reads_back_as_the_fused_people(tmp_path):
    chunks = fused_chunks()
    with open_sink(tmp_path / "fused.csv", SKELETON) as sink:
        for chunk in chunks:
            sink.write_chunk(chunk)
    (stream,) = read_file(tmp_path / "fused.csv").streams()
    memory = MemorySink()
    memory.open(SKELETON)
    for chunk in chunks:
        memory.write_chunk(chunk)
    expected = memory.sequence()
    ticks = np.round((stream.timestamps - 1.5) * 30).astype(int)
    assert ticks.tolist() == [k for k in range(40) if k not in (12, 13)]  # ticks with nobody
    for t, b in zip(*np.nonzero(stream.body_ids >= 0), strict=True):
        column = expected.person_ids.tolist().index(stream.body_ids[t, b])
        np.testing.assert_allclose(stream.positions[t, b], expected.positions[ticks[t], column],
                                   atol=1e-6)  # micrometres; NaN where not estimated


def test_the_csv_gives_each_joint_its_spread_and_an_empty_field_where_none(tmp_path):
    rng = np.random.default_rng(5)
    chunks = []
    for chunk in fused_chunks():
        spreads = rng.uniform(0.001, 0.05, chunk.positions.shape[:3])
        spreads[rng.random(spreads.shape) < 0.1] = np.nan  # a joint estimated without one
        chunks.append(FusedChunk(chunk.times, chunk.positions, chunk.ids, spreads))
    text = _csv_bytes(tmp_path / "fused.csv",
                      lambda sink: [sink.write_chunk(c) for c in chunks]).decode()
    times = np.concatenate([c.times for c in chunks])
    ids = np.concatenate([c.ids for c in chunks])
    spreads = np.concatenate([c.spreads for c in chunks])
    rows = text.splitlines()[1:]
    assert rows and all(len(row.split(",")) == 8 for row in rows)
    empty = 0
    for row in rows:
        frame, time, body, joint, *_, spread = row.split(",")
        k = int(frame)
        assert float(time) == pytest.approx(times[k], abs=1e-6)
        slot = ids[k].tolist().index(int(body))
        value = spreads[k, slot, SKELETON.index(joint)]
        if np.isnan(value):
            assert spread == ""
            empty += 1
        else:
            assert float(spread) == pytest.approx(value, abs=5e-7)  # to the micrometre
    assert 0 < empty < len(rows) / 4
    # a reader of the seven columns INTERFACES.md names gets the same people
    (stream,) = read_file(tmp_path / "fused.csv").streams()
    (plain,) = read_file(_write_plain(tmp_path, chunks)).streams()
    np.testing.assert_array_equal(stream.positions, plain.positions)


def _write_plain(tmp_path: Path, chunks) -> Path:
    path = tmp_path / "plain.csv"
    with CsvSink(path) as sink:
        sink.open(SKELETON)
        for chunk in chunks:
            sink.write_chunk(FusedChunk(chunk.times, chunk.positions, chunk.ids))
    return path


def test_memory_sink_gathers_the_same_arrays_a_tick_or_a_chunk_at_a_time():
    chunks = fused_chunks()
    by_chunk, by_frame = MemorySink(), MemorySink()
    with by_chunk, by_frame:
        by_chunk.open(SKELETON)
        by_frame.open(SKELETON)
        for chunk in chunks:
            by_chunk.write_chunk(chunk)
            for frame in frames_of(chunk):
                by_frame.write(frame)
    a, b = by_chunk.sequence(), by_frame.sequence()
    np.testing.assert_array_equal(a.timestamps, b.timestamps)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.person_ids, b.person_ids)
    assert a.person_ids.tolist() == [7, 3, 12, 40]  # order of first appearance
    assert a.positions.shape == (40, 4, SKELETON.n_joints, 3)
    collector = PoseCollector(SKELETON)
    for chunk in chunks:
        collector.add(chunk)
    np.testing.assert_array_equal(collector.sequence().positions, a.positions)


def test_a_frame_is_a_chunk_of_one_tick():
    frame = FusedFrame(2.0, np.ones((2, SKELETON.n_joints, 3)), np.array([5, 9]))
    chunk = chunk_of(frame)
    assert (chunk.times.shape, chunk.positions.shape, chunk.ids.tolist()) == (
        (1,), (1, 2, SKELETON.n_joints, 3), [[5, 9]])
    (back,) = frames_of(chunk)
    assert back.time == 2.0 and back.person_ids.tolist() == [5, 9]
    empty = chunk_of(FusedFrame(3.0, np.zeros((0, SKELETON.n_joints, 3)), np.zeros(0, int)))
    assert len(empty) == 1 and empty.ids.shape == (1, 0)


def test_tally_counts_what_the_csv_sink_writes(tmp_path):
    chunks = fused_chunks()
    tally = Tally()
    with open_sink(tmp_path / "fused.csv", SKELETON) as sink:
        for chunk in chunks:
            tally.add_chunk(chunk)
            sink.write_chunk(chunk)
    assert (tally.ticks, tally.frames, tally.people) == (
        sink.ticks, sink.frames_written, sink.people) == (40, 38, 3)
    frames = Tally()
    for chunk in chunks:
        for frame in frames_of(chunk):
            frames.add(frame)
    assert (frames.ticks, frames.frames, frames.people) == (40, 38, 3)


class Boom(Exception):
    pass


@pytest.mark.parametrize("target", ["fused.csv", "csv:fused.csv"])
def test_an_error_inside_the_block_leaves_no_file(tmp_path, monkeypatch, target):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(Boom), open_sink(target, SKELETON) as sink:
        sink.write_chunk(fused_chunks()[0])
        raise Boom
    assert os.listdir(tmp_path) == []


def test_an_error_inside_the_block_leaves_an_existing_file_untouched(tmp_path):
    path = tmp_path / "fused.csv"
    path.write_text("the old result\n")
    path.chmod(0o640)
    with pytest.raises(KeyboardInterrupt), open_sink(path, SKELETON) as sink:
        for chunk in fused_chunks():
            sink.write_chunk(chunk)
        raise KeyboardInterrupt
    assert path.read_text() == "the old result\n"
    assert path.stat().st_mode & 0o777 == 0o640
    assert os.listdir(tmp_path) == ["fused.csv"]


def test_an_error_drops_what_a_memory_sink_gathered():
    with pytest.raises(Boom), open_sink("memory", SKELETON) as sink:
        sink.write_chunk(fused_chunks()[0])
        raise Boom
    with pytest.raises(RuntimeError, match="dropped"):
        sink.sequence()


def test_dash_streams_the_csv_to_standard_output(tmp_path, capsysbinary):
    chunks = fused_chunks()
    with open_sink("-", SKELETON) as sink:
        assert isinstance(sink, CsvSink)
        for chunk in chunks:
            sink.write_chunk(chunk)
    streamed = capsysbinary.readouterr().out
    expected = _csv_bytes(tmp_path / "file.csv",
                          lambda sink: [sink.write_chunk(c) for c in chunks])
    assert streamed == expected
    assert os.listdir(tmp_path) == ["file.csv"]  # no file called "-"


def test_targets_name_their_sink(tmp_path):
    assert resolve_sink(tmp_path / "a.CSV")[0].name == "csv"
    assert resolve_sink("csv:/tmp/no-extension") == (SINKS["csv"], "/tmp/no-extension")
    assert resolve_sink("-") == (SINKS["csv"], "-")
    assert resolve_sink("/dev/null")[0].name == "csv"
    assert resolve_sink("memory") == (SINKS["memory"], None)
    assert resolve_sink("results:v2.csv") == (SINKS["csv"], "results:v2.csv")
    sink = open_sink(f"csv:{tmp_path / 'plain'}", SKELETON)
    sink.write_chunk(fused_chunks()[0])
    sink.close()
    assert (tmp_path / "plain").read_text().startswith("frame,time,body,joint,x,y,z,spread\n")
    assert isinstance(sink, Sink) and isinstance(MemorySink(), Sink)


@pytest.mark.parametrize(("target", "message"), [
    ("fused.txt", r"^fused\.txt: no sink writes \.txt \(expected a name ending in \.bvh, a "
                  r"name ending in \.c3d, a name ending in \.csv, a name ending in \.skf, a "
                  r"name ending in \.trc, - \(standard output\), csv:PATH, skf:PATH, memory, "
                  r"bvh:PATH, c3d:PATH, trc:PATH or vmc:HOST:PORT\)$"),
    ("fused", "no sink writes a name without an extension"),
    ("csv", r"^csv: the csv sink needs a PATH: write csv:PATH$"),
    ("memory:x", r"^memory:x: the memory sink takes no argument: write memory$"),
])
def test_a_target_no_sink_writes_says_what_a_target_may_be(tmp_path, monkeypatch, target,
                                                            message):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError, match=message):
        open_sink(target, SKELETON)
    assert os.listdir(tmp_path) == []


def test_unknown_sink_names_list_the_valid_ones():
    expected = r"^unknown sink 'lsl' \(expected csv, skf, memory, bvh, c3d, trc or vmc\)$"
    with pytest.raises(InputError, match=expected):
        SINKS.lookup("lsl")


def test_a_closed_sink_refuses_more_frames(tmp_path):
    sink = open_sink(tmp_path / "fused.csv", SKELETON)
    sink.close()
    sink.close()  # a second close does nothing
    with pytest.raises(RuntimeError, match="not open"):
        sink.write_chunk(fused_chunks()[0])
    with pytest.raises(RuntimeError, match="opens once"):
        sink.open(SKELETON)


# ----- a sink added at runtime, as the live hub will add its streams -----------------

class FrameList(BaseSink):
    """Keeps every frame written, as a live feed would send them: it writes frames only,
    and BaseSink turns chunks into frames."""

    def __init__(self, label: str) -> None:
        self.label, self.frames, self.joints, self.closed = label, [], None, None

    def open(self, skeleton, *, rate=None) -> None:
        self.joints, self.rate = skeleton.joint_names, rate

    def write(self, frame: FusedFrame) -> None:
        self.frames.append(frame)

    def close(self, error=None) -> None:
        self.closed = error


@pytest.fixture
def frame_list():
    kind = register_sink(SinkKind("frames", "frames in a list", (".frames",), FrameList,
                                  argument="LABEL"))
    yield kind
    unregister_sink("frames")
    assert "frames" not in SINKS


def test_a_sink_registered_at_runtime_is_picked_by_name_and_extension(frame_list):
    chunks = fused_chunks()
    with open_sink("frames:hub", SKELETON, rate=30.0) as sink:
        for chunk in chunks:
            sink.write_chunk(chunk)
    assert isinstance(sink, FrameList) and sink.label == "hub" and sink.rate == 30.0
    assert sink.closed is None and sink.joints == SKELETON.joint_names
    assert len(sink.frames) == 40
    assert [f.person_ids.tolist() for f in sink.frames[12:14]] == [[], []]
    assert open_sink("take.frames", SKELETON).label == "take.frames"
    with pytest.raises(InputError, match=r"vmc:HOST:PORT or frames:LABEL"):
        resolve_sink("out.txt")


def test_a_sink_must_write_something():
    with pytest.raises(TypeError, match="must define write or write_chunk"):
        type("Nothing", (BaseSink,), {})
    with pytest.raises(ValueError, match=r"\.csv already goes to 'csv'"):
        register_sink(SinkKind("csv2", "another CSV", (".csv",), CsvSink, argument="PATH"))


def test_the_skf_sink_keeps_the_fused_people_and_their_calibration(tmp_path):
    from skelfuse.evaluation.report import read_estimate
    from skelfuse.io.native import read_manifest
    from skelfuse.model.calibration import Calibration, CameraCalibration

    calibration = Calibration({"cam": CameraCalibration(np.eye(4), 0.25)})
    memory, path = MemorySink(), tmp_path / "fused.skf"
    with TeeSink(SkfSink(path, calibration, {"take": "S001/x"}), memory) as sink:
        sink.open(SKELETON, rate=30.0)
        for chunk in fused_chunks():
            sink.write_chunk(chunk)
    back, kept = read_estimate(path), memory.sequence()
    np.testing.assert_array_equal(back.positions, kept.positions)  # full precision
    np.testing.assert_array_equal(back.timestamps, kept.timestamps)
    np.testing.assert_array_equal(back.person_ids, kept.person_ids)
    manifest = read_manifest(path)
    assert manifest["cameras"] == [] and manifest["metadata"] == {"take": "S001/x",
                                                                  "poses": "fused"}
    assert read_file(path).calibration.cameras["cam"].time_offset == 0.25
    assert open_sink(tmp_path / "other.skf", SKELETON).__class__ is SkfSink


def test_a_tee_that_fails_leaves_no_file_in_any_of_its_sinks(tmp_path):
    csv, skf = CsvSink(tmp_path / "a.csv"), SkfSink(tmp_path / "b.skf")
    with pytest.raises(ValueError, match="stop"), TeeSink(csv, skf) as sink:
        sink.open(SKELETON)
        sink.write_chunk(fused_chunks()[0])
        raise ValueError("stop")
    assert os.listdir(tmp_path) == []
