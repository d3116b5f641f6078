"""Fuzzing the readers: every input file reads, or raises ``InputError``, and nothing else.

The contract (INTERFACES.md, errors.py): a bad file raises :class:`~skelfuse.errors.InputError`
with one line naming the file; never another exception, never a NumPy warning (they are run
here with warnings turned into errors), never a hang or an absurd allocation for a small file.

Three kinds of input per reader: valid files generated from their structure (which must read
back with exactly the values written), mutations of valid files (truncation, lost, doubled and
swapped lines, junk tokens, stray bytes, wrong JSON nesting and types), and arbitrary content.
Writing is checked the other way round: write a random stream, read it back, get it unchanged.

Below the properties, focused regression examples pin down each reader bug the fuzzing and a
reading of the code found (overflowing sums, integers beyond int64 or of thousands of digits,
damaged ZIP metadata, declared sizes no file can hold, dense arrays a small file could blow
up): each once raised something other than ``InputError``.
"""

from __future__ import annotations

import copy
import functools
import io
import json
import os
import re
import struct
import subprocess
import sys
import tempfile
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from skelfuse.errors import InputError
from skelfuse.io import FORMATS, azure_csv, azure_json, detect_format, nwucla, read_file
from skelfuse.io.csv import read_csv, write_camera_csv
from skelfuse.io.native import read_native, write_native
from skelfuse.io.ntu import read_ntu
from skelfuse.model.recording import CameraStream, Recording, assign_slots
from skelfuse.model.skeletons import AZURE_KINECT, KINECT_V1, KINECT_V2

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

#: ``read_file`` with no range limit: these tests are of the readers, which read any finite
#: value exactly; the range a command holds joints to is tested in test_safety.py.
read_unlimited = functools.partial(read_file, max_range=np.inf)


def fuzz(examples: int):
    return settings(
        max_examples=examples,
        deadline=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )


def outcome(read, path: Path):
    """``read(path)`` with warnings as errors: its result, or the ``InputError`` it raised.

    Anything else propagates and fails the test. The error must be one line naming the file.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            return read(path)
        except InputError as error:
            text = str(error)
            assert len(text.splitlines()) == 1, text
            assert str(path) in text, text
            return error


def read_ok(read, path: Path):
    result = outcome(read, path)
    assert not isinstance(result, InputError), str(result)
    return result


def read_both(read, path: Path) -> None:
    """The format's own reader and ``read_file`` each read ``path`` or raise ``InputError``;
    when both read, they agree."""
    direct = outcome(read, path)
    generic = outcome(read_file, path)
    if isinstance(direct, InputError) or isinstance(generic, InputError):
        return
    if isinstance(direct, Recording):
        assert generic.equals(direct)
    else:
        assert generic.equals(Recording.from_streams(
            [direct] if isinstance(direct, CameraStream) else direct))


# --------------------------------------------------------------------------------------
# Shared generators


def _decimals(rng: np.random.Generator, n: int) -> list[str]:
    """``n`` random decimal strings, in the styles the Kinect files use and a few others."""
    mantissa = rng.integers(-(10**8), 10**8, n).tolist()
    scale = rng.integers(0, 10, n).tolist()
    style = rng.integers(0, 3, n).tolist()
    out = []
    for m, k, s in zip(mantissa, scale, style, strict=True):
        if s == 0:  # plain decimal, "-0.0012345", "42."
            digits = f"{abs(m):0{k + 1}d}"
            cut = len(digits) - k
            out.append(f"{'-' if m < 0 else ''}{digits[:cut]}.{digits[cut:]}")
        elif s == 1:
            out.append(f"{m}e-{k}")
        else:
            out.append(repr(m / 10**k))
    return out


#: Decimal spellings every reader must take (none can overflow a sum of three).
SPECIAL_DECIMALS = (
    "0", "-0", "0.0", "-0.0", "1", "3.", ".5", "-.25", "1e-3", "2.5E+1", "1E5", "+4.5",
    "1e300", "-1e300", "5e-324", "-2.2250738585072014e-308", "0.30000000000000004",
    "123456789.123456789",
)

decimal_overrides = st.lists(
    st.tuples(st.integers(0, 2**16), st.sampled_from(SPECIAL_DECIMALS)), max_size=3
)

#: Tokens a damaged file holds where a number should be.
JUNK = [
    b"nan", b"NaN", b"inf", b"-inf", b"Infinity", b"-", b"+", b".", b"e", b"1e999", b"-1e999",
    b"1e308", b"-1e308", b"1.7976931348623157e308", "０".encode(), "١".encode(), b"",
    str(10**30).encode(), b"-" + str(10**30).encode(), b"9223372036854775807",
    b"9223372036854775808", b"-9223372036854775809", b"18446744073709551616", b"-1", b"-7",
    b"0", b"1", b"2", b"3", b"4", b"24", b"25", b"26", b"64", b"65", b"2.5", b"-0", b"1_0",
    b"0x10", b"\x00", b"\xff", "é".encode(), b"null", b"true", b"[]", b"{}", b'""', b"1,5",
    b"1;5", b"1 5", b"SpineBase", b"PELVIS (c)",
]
junk_tokens = st.one_of(
    st.sampled_from(JUNK), st.integers().map(lambda i: str(i).encode()), st.binary(max_size=4)
)
stray_bytes = st.one_of(
    st.binary(min_size=1, max_size=8),
    st.sampled_from([
        b"\x00", b"\xff", "é".encode(), "０".encode(), b"\r", b"\n", b"\r\n", b" ", b",", b";",
        b"\t", b"\x0b", b"\x0c", b"\x1c", "\u2028".encode(), "\x85".encode(), b"\xef\xbb\xbf",
        b'"', b"{", b"]", b"[[", b"-",
    ]),
)
_SEPARATORS = re.compile(rb"([ \t\r\n,;:\[\]{}]+)")
_MUTATIONS = ("truncate", "delete line", "duplicate line", "swap lines", "replace token",
              "replace token", "insert bytes", "replace byte")


def _mutate(draw, data: bytes) -> bytes:
    op = draw(st.sampled_from(_MUTATIONS))
    if op == "truncate":
        return data[: draw(st.integers(0, max(len(data) - 1, 0)))]
    if op == "insert bytes":
        at = draw(st.integers(0, len(data)))
        return data[:at] + draw(stray_bytes) + data[at:]
    if op == "replace byte":
        if not data:
            return data
        at = draw(st.integers(0, len(data) - 1))
        return data[:at] + bytes([draw(st.integers(0, 255))]) + data[at + 1:]
    if op == "replace token":
        parts = _SEPARATORS.split(data)  # tokens at even indices, separators between
        k = 2 * draw(st.integers(0, len(parts) // 2))
        parts[k] = draw(junk_tokens)
        return b"".join(parts)
    lines = data.splitlines(keepends=True)
    if not lines:
        return data
    i = draw(st.integers(0, len(lines) - 1))
    if op == "delete line":
        del lines[i]
    elif op == "duplicate line":
        lines.insert(i, lines[i])
    else:
        j = draw(st.integers(0, len(lines) - 1))
        lines[i], lines[j] = lines[j], lines[i]
    return b"".join(lines)


@st.composite
def mutated(draw, base: st.SearchStrategy[bytes], max_ops: int = 3) -> bytes:
    data = draw(base)
    for _ in range(draw(st.integers(1, max_ops))):
        data = _mutate(draw, data)
    return data


# --------------------------------------------------------------------------------------
# 1. NTU RGB+D .skeleton


@dataclass
class NtuBody:
    body_id: int
    positions: np.ndarray  # (25, 3)
    orientations: np.ndarray  # (25, 4)
    states: np.ndarray  # (25,)


@dataclass
class NtuDocument:
    data: bytes
    frames: list[list[NtuBody]]


@st.composite
def ntu_documents(draw, max_frames: int = 5, max_bodies: int = 3) -> NtuDocument:
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    ids = st.one_of(st.integers(0, 4), st.integers(0, 2**63 - 1))
    lines = []
    frames = []
    n_frames = draw(st.integers(1, max_frames))
    lines.append(str(n_frames))
    for _ in range(n_frames):
        body_ids = draw(st.lists(ids, max_size=max_bodies, unique=True))
        lines.append(str(len(body_ids)))
        bodies = []
        for body_id in body_ids:
            fields = _decimals(rng, 25 * 11)
            for index, text in draw(decimal_overrides):
                fields[index % len(fields)] = text
            states = rng.integers(0, 3, 25)
            flags = " ".join(str(v) for v in rng.integers(0, 3, 6))
            lines.append(f"{body_id} {flags} {rng.normal():.7f} {rng.normal():.7f} 2")
            lines.append("25")
            values = np.array([float(f) for f in fields]).reshape(25, 11)
            for j in range(25):
                lines.append(" ".join(fields[11 * j: 11 * j + 11]) + f" {states[j]}")
            bodies.append(NtuBody(body_id, values[:, 0:3], values[:, 7:11], states))
        frames.append(bodies)
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    text = newline.join(lines) + (newline if draw(st.booleans()) else "")
    return NtuDocument(text.encode("ascii"), frames)


@fuzz(300)
@given(doc=ntu_documents())
def test_valid_ntu_files_read_with_their_frames_bodies_and_values(tmp_path, doc):
    path = tmp_path / "S001C001P001R001A001.skeleton"
    path.write_bytes(doc.data)
    stream = read_ok(read_ntu, path)
    assert stream.name == "S001C001P001R001A001"
    assert stream.n_frames == len(doc.frames)
    assert stream.bodies_per_frame().tolist() == [len(f) for f in doc.frames]
    expected_ids, _ = assign_slots([[b.body_id for b in f] for f in doc.frames])
    np.testing.assert_array_equal(stream.body_ids, expected_ids)
    np.testing.assert_array_equal(stream.timestamps, np.arange(len(doc.frames)) / 30.0)
    for t, bodies in enumerate(doc.frames):
        for body in bodies:
            (slot,) = np.flatnonzero(stream.body_ids[t] == body.body_id)
            np.testing.assert_array_equal(stream.positions[t, slot], body.positions)
            np.testing.assert_array_equal(stream.orientations[t, slot], body.orientations)
            np.testing.assert_array_equal(stream.states[t, slot], body.states)
    assert read_ok(read_unlimited, path).streams()[0].equals(stream)




small_ntu_files = ntu_documents(max_frames=3, max_bodies=2).map(lambda doc: doc.data)


@fuzz(500)
@given(data=mutated(small_ntu_files))
def test_damaged_ntu_files_read_or_raise_input_error(tmp_path, data):
    path = tmp_path / "damaged.skeleton"
    path.write_bytes(data)
    read_both(read_ntu, path)


_NTU_LINES = ["1", "2", "0", "25", "-1", "64", "65", "7 0 0 0 0 0 0 0 0 2",
              "8 0 0 0 0 0 0 0 0 2", "0 0 1 0 0 0 0 0 0 0 0 2", "0 0 1 0 0 0 0 0 0 0 0 3",
              "0 0 1 0 0 0 0 0 0 0 0", "", " ", "x"]
ntu_like = st.lists(st.sampled_from(_NTU_LINES), max_size=60).map(
    lambda lines: "\n".join(lines).encode()
)


@fuzz(300)
@given(data=st.one_of(st.binary(max_size=400), st.text(max_size=400).map(str.encode), ntu_like))
def test_arbitrary_content_as_ntu_reads_or_raises_input_error(tmp_path, data):
    path = tmp_path / "any.skeleton"
    path.write_bytes(data)
    read_both(read_ntu, path)


# --------------------------------------------------------------------------------------
# 2. skelfuse CSV

_V2 = KINECT_V2.joint_names
_SPELLINGS = (
    lambda n: n,
    str.lower,
    str.upper,
    lambda n: re.sub(r"(?<!^)(?=[A-Z])", "_", n),
    lambda n: f" {n} ",
)


@dataclass
class CsvCamera:
    times: list[float]  # by frame, in frame-number order
    bodies: list[dict[int, dict[int, tuple[tuple[float, float, float], int]]]]


@dataclass
class CsvDocument:
    data: bytes
    names: list[str]  # in order of first appearance in the rows
    cameras: dict[str, CsvCamera]


camera_names = st.from_regex(r"[A-Za-z0-9_.\-]{1,12}", fullmatch=True)


@st.composite
def csv_documents(draw, max_cameras: int = 2, max_frames: int = 4, max_bodies: int = 2,
                  max_joint_share: float = 1.0) -> CsvDocument:
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    names = draw(st.lists(camera_names, min_size=1, max_size=max_cameras, unique=True))
    ids = st.one_of(st.integers(0, 4), st.integers(0, 2**63 - 1))
    extra = draw(st.lists(st.sampled_from(["note", "confidence", "source"]), unique=True,
                          max_size=2))
    tail = draw(st.permutations(["camera", "state", *extra]))
    cameras = {}
    rows = []
    for name in names:
        n_frames = draw(st.integers(1, max_frames))
        numbers = sorted(draw(st.sets(st.integers(0, 10**9), min_size=n_frames,
                                      max_size=n_frames)))
        ticks = sorted(draw(st.sets(st.integers(-(10**12), 10**12), min_size=n_frames,
                                    max_size=n_frames)))
        exponent = draw(st.integers(0, 6))
        share = draw(st.floats(0.0, max_joint_share))
        camera = CsvCamera([float(f"{t}e-{exponent}") for t in ticks], [])
        for number, tick in zip(numbers, ticks, strict=True):
            frame_bodies = {}
            for body in draw(st.lists(ids, min_size=1, max_size=max_bodies, unique=True)):
                joints = {}
                present = rng.random(25) < share
                present[0] = True  # SpineBase: only Kinect v2 has it
                for j in np.flatnonzero(present).tolist():
                    xyz = _decimals(rng, 3)
                    state = int(rng.integers(0, 3))
                    joints[j] = (tuple(float(v) for v in xyz), state)
                    spell = _SPELLINGS[int(rng.integers(len(_SPELLINGS)))]
                    cells = {"camera": name, "state": str(state), "note": "a b",
                             "confidence": "0.5", "source": ""}
                    rows.append(",".join([str(number), f"{tick}e-{exponent}", str(body),
                                          spell(_V2[j]), *xyz, *(cells[c] for c in tail)]))
                frame_bodies[body] = joints
            camera.bodies.append(frame_bodies)
        cameras[name] = camera
    if draw(st.booleans()):
        rows = [rows[k] for k in rng.permutation(len(rows))]
    order = list(dict.fromkeys(r.split(",")[7 + tail.index("camera")] for r in rows))
    header = ",".join(["frame", "time", "body", "joint", "x", "y", "z", *tail])
    header = draw(st.sampled_from([str.lower, str.upper, lambda h: h.replace(",", " , ")]))(
        header)
    lines = [header, *rows]
    for _ in range(draw(st.integers(0, 2))):  # blank lines are skipped
        lines.insert(int(rng.integers(1, len(lines) + 1)), "")
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    text = newline.join(lines) + (newline if draw(st.booleans()) else "")
    bom = b"\xef\xbb\xbf" if draw(st.booleans()) else b""
    return CsvDocument(bom + text.encode(), order, cameras)


@fuzz(300)
@given(doc=csv_documents())
def test_valid_csv_files_read_with_their_cameras_frames_and_values(tmp_path, doc):
    path = tmp_path / "observations.csv"
    path.write_bytes(doc.data)
    streams = read_ok(read_csv, path)
    assert [s.name for s in streams] == doc.names
    for stream in streams:
        camera = doc.cameras[stream.name]
        assert stream.skeleton.name == KINECT_V2.name
        assert stream.n_frames == len(camera.times)
        np.testing.assert_array_equal(stream.timestamps, camera.times)
        for t, bodies in enumerate(camera.bodies):
            assert sorted(stream.body_ids[t][stream.present[t]].tolist()) == sorted(bodies)
            for body, joints in bodies.items():
                (slot,) = np.flatnonzero(stream.body_ids[t] == body)
                positions = np.full((25, 3), np.nan)
                states = np.zeros(25, dtype=np.uint8)
                for j, (xyz, state) in joints.items():
                    positions[j], states[j] = xyz, state
                np.testing.assert_array_equal(stream.positions[t, slot], positions)
                np.testing.assert_array_equal(stream.states[t, slot], states)
    assert read_ok(read_unlimited, path).equals(Recording.from_streams(streams))




small_csv_files = csv_documents(max_frames=3, max_bodies=2, max_joint_share=0.15).map(
    lambda doc: doc.data
)


@fuzz(500)
@given(data=mutated(small_csv_files))
def test_damaged_csv_files_read_or_raise_input_error(tmp_path, data):
    path = tmp_path / "damaged.csv"
    path.write_bytes(data)
    read_both(read_csv, path)


def index_and_read_agree(path: Path) -> None:
    """The index of a CSV (read back a range of frames at a time, scanned in blocks of 64
    bytes so that frames straddle blocks) and a whole read give the same streams, or both
    an ``InputError`` (the first problem each meets can differ: the scan checks a block at a
    time, the whole read each kind of check over every row)."""
    from skelfuse.io import csv_index

    direct = outcome(read_csv, path)
    blocks, csv_index._BLOCK_BYTES = csv_index._BLOCK_BYTES, 64
    try:
        indexed = outcome(lambda p: [s.load() for s in csv_index.index(str(p),
                                                                      max_range=np.inf)], path)
    finally:
        csv_index._BLOCK_BYTES = blocks
    if isinstance(direct, InputError) or isinstance(indexed, InputError):
        assert isinstance(direct, InputError) and isinstance(indexed, InputError), (
            direct, indexed)
        return
    assert [s.name for s in indexed] == [s.name for s in direct]
    for a, b in zip(indexed, direct, strict=True):
        assert a.equals(b, orientations=False)


@fuzz(200)
@given(doc=csv_documents())
def test_valid_csv_files_read_in_ranges_as_whole(tmp_path, doc):
    path = tmp_path / "observations.csv"
    path.write_bytes(doc.data)
    index_and_read_agree(path)


@fuzz(300)
@given(data=mutated(small_csv_files))
def test_damaged_csv_files_read_in_ranges_as_whole(tmp_path, data):
    path = tmp_path / "damaged.csv"
    path.write_bytes(data)
    index_and_read_agree(path)


_CSV_FIELDS = ["0", "1", "-1", "2", "3", "0.5", "1e999", "nan", "", " ", "x", "SpineBase",
               "HipCenter", "PELVIS", "Head", "cam", "c2", "9223372036854775808", "1_0", "０"]
csv_like_rows = st.lists(
    st.lists(st.sampled_from(_CSV_FIELDS), min_size=8, max_size=10).map(",".join), max_size=12
).map("\n".join)


@fuzz(300)
@given(body=st.one_of(st.text(max_size=300), csv_like_rows),
       header=st.sampled_from(["frame,time,body,joint,x,y,z,camera,state",
                               "frame,time,body,joint,x,y,z", "FRAME,Time,body,joint,x,y,z,state"]))
def test_arbitrary_rows_after_a_csv_header_read_or_raise_input_error(tmp_path, header, body):
    path = tmp_path / "rows.csv"
    path.write_bytes((header + "\n" + body).encode())
    read_both(read_csv, path)


@fuzz(300)
@given(body=st.one_of(st.text(max_size=300), csv_like_rows),
       header=st.sampled_from(["frame,time,body,joint,x,y,z,spread",
                               "frame,time,body,joint,x,y,z,state,spread"]))
def test_arbitrary_rows_of_a_fused_csv_read_as_an_estimate_or_raise_input_error(
        tmp_path, header, body):
    """A fused CSV with its spread column: read as an estimate, with spreads on its grid
    (NaN or 0 or more, NaN wherever the estimate has no joint), or one InputError."""
    from skelfuse.evaluation.report import read_estimate_spreads

    path = tmp_path / "fused.csv"
    path.write_bytes((header + "\n" + body).encode())
    got = outcome(read_estimate_spreads, path)
    if isinstance(got, InputError):
        return
    sequence, spreads = got
    assert spreads.shape == sequence.positions.shape[:-1]
    known = np.isfinite(spreads)
    assert (spreads[known] >= 0).all()
    assert not (known & ~np.isfinite(sequence.positions).all(axis=-1)).any()


# --------------------------------------------------------------------------------------
# 3. Azure Kinect ; CSV, Azure Kinect JSON, Northwestern-UCLA JSON

_AZ = AZURE_KINECT.joint_names


@dataclass
class AzureCsvDocument:
    data: bytes
    kind: str  # "confidence", "positions" or "orientations"
    rows: list[tuple[int, int, np.ndarray]]  # timestamp µs, body_idx, (32, 4) c|w, x, y, z


@st.composite
def azure_csv_documents(draw) -> AzureCsvDocument:
    kind = draw(st.sampled_from(["confidence", "positions", "orientations"]))
    parts = {"confidence": "cxyz", "positions": "xyz", "orientations": "wxyz"}[kind]
    columns = [(j, c) for j in range(len(_AZ)) for c in parts]
    if draw(st.booleans()):  # any column order
        columns = [columns[k] for k in draw(st.permutations(range(len(columns))))]
    trailing = ";" if draw(st.booleans()) else ""
    header = ";".join(["timestamp", draw(st.sampled_from(["body_idx", "body_id", "BODY"])),
                       *(f"{_AZ[j]} ({c})" for j, c in columns)])
    lines = [header + trailing]
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    rows = []
    timestamp = draw(st.integers(0, 10**12))
    for _ in range(draw(st.integers(1, 3))):
        for body in draw(st.lists(st.integers(0, 2**53), min_size=1, max_size=2, unique=True)):
            values = np.full((len(_AZ), 4), np.nan)
            cells = []
            for j, c in columns:
                text = str(int(rng.integers(0, 4))) if c == "c" else _decimals(rng, 1)[0]
                values[j, {"c": 0, "w": 0, "x": 1, "y": 2, "z": 3}[c]] = float(text)
                cells.append(text)
            lines.append(";".join([str(timestamp), str(body), *cells]) + trailing)
            rows.append((timestamp, body, values))
        timestamp += draw(st.integers(1, 10**6))
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    return AzureCsvDocument((newline.join(lines) + newline).encode(), kind, rows)


@fuzz(100)
@given(doc=azure_csv_documents())
def test_valid_azure_csv_files_read_with_their_frames_and_values(tmp_path, doc):
    path = tmp_path / "positions_3d.csv"
    path.write_bytes(doc.data)
    (stream,) = read_ok(azure_csv.read, path)
    times = sorted({t for t, _, _ in doc.rows})
    np.testing.assert_array_equal(stream.timestamps, np.array(times) / 1e6)
    for timestamp, body, values in doc.rows:
        t = times.index(timestamp)
        (slot,) = np.flatnonzero(stream.body_ids[t] == body)
        if doc.kind == "orientations":
            np.testing.assert_array_equal(stream.orientations[t, slot], values)
            assert np.isnan(stream.positions[t, slot]).all()
            continue
        # millimetres, x right and y down -> metres, x left and y up
        np.testing.assert_allclose(stream.positions[t, slot],
                                   values[:, 1:] * (-1e-3, -1e-3, 1e-3), rtol=1e-15)
        if doc.kind == "confidence":  # K4ABT none, low, medium, high -> 0, 1, 2, 2
            states = np.array([0, 1, 2, 2])[values[:, 0].astype(int)]
        else:
            states = np.full(len(_AZ), 2)
        np.testing.assert_array_equal(stream.states[t, slot], states)
    assert read_ok(read_unlimited, path).streams()[0].equals(stream)




@fuzz(200)
@given(data=mutated(azure_csv_documents().map(lambda doc: doc.data)))
def test_damaged_azure_csv_files_read_or_raise_input_error(tmp_path, data):
    path = tmp_path / "positions_3d.csv"
    path.write_bytes(data)
    read_both(azure_csv.read, path)


def _azure_document() -> dict:
    rng = np.random.default_rng(1)
    frames = []
    for k, ids in enumerate([[1], [1, 2]]):
        bodies = [{
            "body_id": body,
            "joint_positions": (rng.normal(size=(32, 3)) * 500 + (0, 0, 2000)).tolist(),
            "joint_orientations": rng.normal(size=(32, 4)).tolist(),
            "confidence_level": rng.integers(0, 4, 32).tolist(),
        } for body in ids]
        frames.append({"frame_id": k, "num_bodies": len(ids), "timestamp_usec": 533333 + k * 33333,
                       "bodies": bodies})
    return {"bone_list": [["SPINE_CHEST", "SPINE_NAVAL"]],
            "frames": frames,
            "joint_names": [n.replace("SPINE_NAVEL", "SPINE_NAVAL") for n in _AZ]}


def _nwucla_document() -> dict:
    rng = np.random.default_rng(2)
    skeletons = (rng.normal(size=(3, 20, 3)) + (0, 0, 3)).tolist()
    skeletons[1] = [[0, 0, 0]] * 20  # a frame without a body
    return {"file_name": "a01_s01_e00_v01", "skeletons": skeletons, "label": 1}


json_scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=4))
JSON_JUNK = [None, True, False, 0, -1, 1, 2, 3, 4, 20, 32, 10**30, -(10**30), 2**63 - 1, 2**63,
             2**64, 1.5, -0.0, 1e308, -1e308, float("nan"), float("inf"), float("-inf"), "", "1",
             "nan", "PELVIS", [], {}, [0], [0, 0, 0], [[0, 0, 0]], [[0, 0, 0]] * 20,
             [[0, 0, 0]] * 32, [[1, 0, 0, 0]] * 32, [2] * 32, [True] * 32, {"body_id": 1},
             [[[0, 0, 0]] * 20]]
json_junk = st.one_of(
    st.sampled_from(JSON_JUNK),
    st.recursive(json_scalars, lambda inner: st.lists(inner, max_size=3)
                 | st.dictionaries(st.text(max_size=4), inner, max_size=3), max_leaves=6),
)


def _json_paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    paths = [prefix]
    if isinstance(node, dict):
        for key, value in node.items():
            paths += _json_paths(value, (*prefix, key))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            paths += _json_paths(value, (*prefix, index))
    return paths


def _mutate_json(draw, document: Any) -> Any:
    """One structural change: a wrong value or type, a lost or doubled entry, wrong nesting."""
    paths = _json_paths(document)
    keyed = [p for p in paths if p and isinstance(p[-1], str)] or paths  # body_id, num_bodies…
    path = draw(st.sampled_from(keyed) | st.sampled_from(paths))
    op = draw(st.sampled_from(["replace", "replace", "delete", "wrap", "unwrap", "in object",
                               "duplicate", "as text"]))
    node = document
    for key in path:
        node = node[key]
    if op == "replace":
        new = copy.deepcopy(draw(json_junk))
    elif op == "wrap":
        new = [node]
    elif op == "unwrap":
        new = node[0] if isinstance(node, list) and node else node
    elif op == "in object":
        new = {"value": node}
    elif op == "as text":
        new = json.dumps(node)
    else:
        new = node
    if not path:
        return new
    parent = document
    for key in path[:-1]:
        parent = parent[key]
    if op == "delete":
        del parent[path[-1]]
    elif op == "duplicate" and isinstance(parent, list):
        parent.insert(path[-1], copy.deepcopy(node))
    else:
        parent[path[-1]] = new
    return document


@st.composite
def json_files(draw, make_document) -> bytes:
    """A valid document, changed in its structure and then, maybe, in its text."""
    document = make_document()
    for _ in range(draw(st.integers(0, 3))):
        document = _mutate_json(draw, document)
    data = json.dumps(document, indent=draw(st.sampled_from([None, 1]))).encode()
    for _ in range(draw(st.integers(0, 2))):
        data = _mutate(draw, data)
    return data


def _json_or_none(data: bytes) -> Any:
    try:
        return json.loads(data.decode("utf-8-sig"))
    except (ValueError, RecursionError):
        return None






@fuzz(250)
@given(data=json_files(_azure_document))
def test_damaged_azure_json_reads_or_raises_input_error(tmp_path, data):
    path = tmp_path / "offline.json"
    path.write_bytes(data)
    read_both(azure_json.read, path)


@fuzz(250)
@given(data=json_files(_nwucla_document))
def test_damaged_nwucla_json_reads_or_raises_input_error(tmp_path, data):
    path = tmp_path / "a01_s01_e00_v01.json"
    path.write_bytes(data)
    read_both(nwucla.read, path)


def test_the_undamaged_json_documents_read(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps(_azure_document()))
    (tmp_path / "n.json").write_text(json.dumps(_nwucla_document()))
    assert read_ok(read_unlimited, tmp_path / "a.json").streams()[0].n_bodies == 2
    assert read_ok(read_unlimited, tmp_path / "n.json").streams()[0].bodies_per_frame(
    ).tolist() == [1, 0, 1]


# --------------------------------------------------------------------------------------
# 4. Format detection on arbitrary bytes


def _small_stream() -> CameraStream:
    return CameraStream(
        name="cam", skeleton=KINECT_V2, timestamps=[0.0, 1 / 30],
        positions=np.random.default_rng(0).normal(size=(2, 1, 25, 3)),
        states=np.full((2, 1, 25), 2), body_ids=[[7], [7]],
    )


@functools.cache
def _native_base() -> bytes:
    """A small valid native recording, as bytes."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "base.skf"
        write_native(Recording.from_streams([_small_stream()]), path)
        return path.read_bytes()


PREFIXES = [b"", b"1\n0\n", b"2\n1\n", b"1\r\n", b'{"frames": ', b'{"skeletons": [',
            b'\xef\xbb\xbf{"frames": [{', b"timestamp;body_idx;", b"TIMESTAMP;",
            b"frame,time,body,joint,x,y,z\n", b"frame,time,body,joint,x,y,z,camera,state\n0,",
            b"PK\x03\x04" + bytes(26) + b"skelfuse.json", b"PK\x05\x06", b"\x00", b"\xff\xfe"]


@fuzz(300)
@given(prefix=st.one_of(st.sampled_from(PREFIXES),
                        st.integers(0, 400).map(lambda n: _native_base()[:n])),
       body=st.binary(max_size=300),
       suffix=st.sampled_from(["", ".skeleton", ".csv", ".json", ".skf", ".txt"]))
def test_any_bytes_are_detected_and_read_or_raise_input_error(tmp_path, prefix, body, suffix):
    path = tmp_path / f"input{suffix}"
    path.write_bytes(prefix + body)
    fmt = outcome(detect_format, path)
    assert isinstance(fmt, InputError) or fmt in FORMATS
    result = outcome(read_file, path)
    assert isinstance(result, InputError | Recording)
    if isinstance(fmt, InputError):
        assert isinstance(result, InputError)




@fuzz(200)
@given(damaged=mutated(st.builds(_native_base)))
def test_damaged_native_recordings_read_or_raise_input_error(tmp_path, damaged):
    path = tmp_path / "damaged.skf"
    path.write_bytes(damaged)
    read_both(read_native, path)


# --------------------------------------------------------------------------------------
# 5. Writing is faithful


@st.composite
def camera_streams(draw, name: str, *, csv_safe: bool) -> CameraStream:
    """A valid stream. ``csv_safe``: every frame has a body, every body its root joint, and
    joints are whole or absent (what the CSV layout can express)."""
    skeleton = draw(st.sampled_from([KINECT_V1, KINECT_V2, AZURE_KINECT]))
    n_frames = draw(st.integers(1, 4))
    ids = st.one_of(st.integers(0, 3), st.integers(0, 2**63 - 1))
    body_ids, _ = assign_slots([
        draw(st.lists(ids, min_size=1 if csv_safe else 0, max_size=3, unique=True))
        for _ in range(n_frames)
    ])
    shape = (n_frames, body_ids.shape[1], skeleton.n_joints)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    scale = draw(st.sampled_from([1e-310, 1e-3, 1.0, 1e3, 1e299]))
    positions = rng.normal(size=(*shape, 3)) * scale
    flat = positions.reshape(-1)
    for index, value in draw(st.lists(st.tuples(st.integers(0, 2**16), st.floats(
            -1e300, 1e300, allow_nan=False)), max_size=4 if flat.size else 0)):
        flat[index % flat.size] = value
    gaps = rng.random(shape) < draw(st.sampled_from([0.0, 0.1, 0.5, 1.0]))
    if csv_safe:
        gaps[..., 0] = False
    gaps |= (body_ids < 0)[..., None]
    states = rng.integers(0, 3, shape).astype(np.uint8)
    states[gaps] = 0
    positions[gaps] = np.nan
    orientations = None
    if not csv_safe:
        partial = (rng.random(positions.shape) < 0.2) & (states == 0)[..., None]
        positions[partial] = np.nan
        if draw(st.booleans()):
            orientations = rng.normal(size=(*shape, 4))
            orientations[rng.random(orientations.shape) < 0.2] = np.nan
    # values stay within ±1e300 and times within ±1e9, clear of the known overflow bugs
    times = sorted(draw(st.lists(st.floats(-1e9, 1e9), min_size=n_frames, max_size=n_frames,
                                 unique=True)))
    return CameraStream(
        name=name, skeleton=skeleton, timestamps=times, positions=positions, states=states,
        body_ids=body_ids, orientations=orientations,
        source_format=draw(st.sampled_from(["unknown", "ntu", "csv", "azure-json"])),
        timestamps_nominal=draw(st.booleans()),
        metadata=draw(st.dictionaries(st.text(max_size=4), st.integers(-9, 9) | st.text(
            max_size=4), max_size=2)),
    )


@st.composite
def stream_lists(draw, *, csv_safe: bool, names=camera_names) -> list[CameraStream]:
    chosen = draw(st.lists(names, min_size=1, max_size=3 if not csv_safe else 2, unique=True))
    return [draw(camera_streams(name, csv_safe=csv_safe)) for name in chosen]


@fuzz(200)
@given(streams=stream_lists(csv_safe=True))
def test_writing_csv_then_reading_gives_the_same_streams(tmp_path, streams):
    path = tmp_path / "out.csv"
    write_camera_csv(streams, path)
    back = read_ok(read_csv, path)
    assert len(back) == len(streams)
    for original, read in zip(streams, back, strict=True):
        assert read.equals(original, orientations=False)
    assert read_ok(read_unlimited, path).equals(Recording.from_streams(streams), orientations=False)


@fuzz(200)
@given(streams=stream_lists(csv_safe=False, names=st.text(min_size=1, max_size=6)),
       metadata=st.dictionaries(st.text(max_size=4), st.integers() | st.none(), max_size=2),
       compress=st.booleans())
def test_writing_native_then_reading_is_exact_for_any_stream(tmp_path, streams, metadata,
                                                             compress):
    recording = Recording.from_streams(streams, metadata=metadata)
    path = tmp_path / "out.skf"
    write_native(recording, path, compress=compress)
    back = read_ok(read_native, path)
    assert back.equals(recording)
    assert back.metadata == metadata
    for original, read in zip(recording.streams(), back.streams(), strict=True):
        assert (read.source_format, read.timestamps_nominal, read.metadata) == (
            original.source_format, original.timestamps_nominal, original.metadata)
    assert read_ok(read_unlimited, path).equals(recording)


# --------------------------------------------------------------------------------------
# Regressions: one focused example for each reader bug found (all fixed).


CSV_HEADER = "frame,time,body,joint,x,y,z,camera,state\n"


def _ntu_one_body(x: str = "0.1", y: str = "0.2") -> bytes:
    joints = [f"{x} {y} 3 0 0 0 0 0 0 0 0 2"] + ["0.1 0.2 3 0 0 0 0 0 0 0 0 2"] * 24
    return "\n".join(["1", "1", "7 0 0 0 0 0 0 0 0 2", "25", *joints]).encode() + b"\n"


def _azure_csv(rows: list[tuple[str, str]]) -> bytes:
    header = ";".join(["timestamp", "body_idx", *(f"{n} ({c})" for n in _AZ for c in "cxyz")])
    cells = ";".join(["2;1;2;1000"] * len(_AZ))
    return "\n".join([header, *(f"{t};{b};{cells}" for t, b in rows)]).encode() + b"\n"


@pytest.mark.parametrize(("name", "data"), [
    ("huge.skeleton", _ntu_one_body("1e308", "1e308")),
    ("huge.csv", (CSV_HEADER + "0,0,0,SpineBase,1e308,1e308,1,c,2\n").encode()),
    ("huge.json", json.dumps({"skeletons": [[[1e308, 1e308, 1.0]] * 20]}).encode()),
], ids=["ntu", "csv", "nw-ucla"])
def test_finite_coordinates_whose_sum_overflows(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(data)
    result = outcome(read_file, path)
    assert not isinstance(result, InputError) or "not a finite number" not in str(result)


def test_native_untracked_joint_at_plus_and_minus_infinity(tmp_path):
    stream = _small_stream()
    stream.positions[0, 0, 3] = (np.inf, -np.inf, 0.0)
    stream.states[0, 0, 3] = 0
    path = tmp_path / "inf.skf"
    write_native(Recording.from_streams([stream]), path)
    assert read_ok(read_native, path).equals(Recording.from_streams([stream]))


def test_csv_times_whose_difference_overflows(tmp_path):
    path = tmp_path / "times.csv"
    path.write_text(CSV_HEADER + "0,-1e308,0,SpineBase,0,0,1,c,2\n1,1e308,0,SpineBase,0,0,1,c,2\n")
    (stream,) = read_ok(read_csv, path)
    assert stream.timestamps.tolist() == [-1e308, 1e308]


def test_azure_csv_body_idx_beyond_int64(tmp_path):
    path = tmp_path / "positions_3d.csv"
    path.write_bytes(_azure_csv([("0", "1e19")]))
    result = outcome(read_file, path)
    assert not isinstance(result, InputError) or "empty body slot" not in str(result)


def test_azure_csv_timestamps_whose_difference_overflows(tmp_path):
    path = tmp_path / "positions_3d.csv"
    path.write_bytes(_azure_csv([("-1e308", "1"), ("1e308", "1")]))
    outcome(read_file, path)


def test_azure_csv_body_idx_beyond_2_to_the_53_is_kept(tmp_path):
    path = tmp_path / "positions_3d.csv"
    path.write_bytes(_azure_csv([("0", "9007199254740993")]))
    result = outcome(read_file, path)
    if not isinstance(result, InputError):
        assert result.streams()[0].body_ids.tolist() == [[9007199254740993]]


def test_azure_json_body_id_beyond_int64(tmp_path):
    document = _azure_document()
    document["frames"][0]["bodies"][0]["body_id"] = 2**63
    path = tmp_path / "offline.json"
    path.write_text(json.dumps(document))
    outcome(read_file, path)


@pytest.mark.parametrize("data", [
    b'{"frames": 1' + b"0" * 4300 + b"}",
    b'{"skeletons": [[[1' + b"0" * 4300 + b", 0, 0]]]}",
], ids=["azure-json", "nw-ucla"])
def test_json_integer_of_more_than_4300_digits(tmp_path, data):
    path = tmp_path / "long.json"
    path.write_bytes(data)
    assert isinstance(outcome(read_file, path), InputError)


def test_not_utf8_error_after_a_bom_names_the_bad_byte(tmp_path):
    path = tmp_path / "view.json"
    path.write_bytes(b'\xef\xbb\xbf{"skeletons": [\n\xff]}')
    error = outcome(read_file, path)
    assert isinstance(error, InputError)
    assert "line 2" in str(error) and "byte 0xff at offset 19" in str(error)


def test_csv_integer_beyond_int64_names_its_line(tmp_path):
    path = tmp_path / "big.csv"
    path.write_text(CSV_HEADER + "0,0,0,SpineBase,0,0,1,c,2\n" + "9" * 30
                    + ",1,0,SpineBase,0,0,1,c,2\n2,2,0,SpineBase,0,0,1,c,2\n")
    error = outcome(read_csv, path)
    assert isinstance(error, InputError)
    assert "line 3" in str(error) and "999" in str(error)


# ----- the native recording


def _native_variant(path: Path, manifest=None, members: dict[str, bytes] | None = None) -> Path:
    """The base recording with its manifest edited (a dict -> dict or text function) and/or
    members replaced."""
    with zipfile.ZipFile(io.BytesIO(_native_base())) as base, zipfile.ZipFile(path, "w") as out:
        text = base.read("skelfuse.json").decode()
        if manifest is not None:
            edited = manifest(json.loads(text))
            text = edited if isinstance(edited, str) else json.dumps(edited)
        out.writestr("skelfuse.json", text)
        for name in base.namelist()[1:]:
            out.writestr(name, (members or {}).get(name, base.read(name)))
    return path


def _with(key: str, value: Any):
    return lambda manifest: {**manifest, key: value}


_EYE = np.eye(4).tolist()


def bug_case(value: Any, raises: type[BaseException], reason: str, name: str):
    """One parametrised regression input; ``raises`` and ``reason`` record the old bug."""
    return pytest.param(value, id=name)


_CALIBRATION = "Calibration.from_json (calibration.py) converts without catching OverflowError: "


@pytest.mark.parametrize("manifest", [
    bug_case(_with("metadata", [1]), TypeError,
             "dict(manifest['metadata']) unchecked (native.py read_native)", "metadata-list"),
    bug_case(_with("metadata", "ab"), ValueError,
             "dict(manifest['metadata']) unchecked (native.py read_native)", "metadata-text"),
    bug_case(_with("cameras", ["cam"]), AttributeError,
             "entry.get() on a camera entry that is not an object (native.py read_native)",
             "camera-entry-text"),
    bug_case(_with("calibration", {"cameras": {"cam": {"world_from_camera": _EYE,
                                                         "time_offset": 10**400}}}),
             OverflowError, _CALIBRATION + "math.isfinite(10**400)", "calibration-time-offset"),
    bug_case(_with("calibration", {"cameras": {"cam": {"world_from_camera": [
        [10**400, 0, 0, 0], *_EYE[1:]]}}}),
             OverflowError, _CALIBRATION + "np.asarray of 10**400 in _matrix",
             "calibration-matrix"),
    bug_case(_with("calibration", {"cameras": {}, "floor": {"normal": [0, 1, 0], "d": 10**400}}),
             OverflowError, _CALIBRATION + "float(10**400) for the floor's d", "calibration-floor"),
    bug_case(lambda m: json.dumps(m).replace('"metadata": {}', '"metadata": 1' + "0" * 4300),
             ValueError, "json.loads of a 4301-digit integer raises a plain ValueError "
             "(native.py _manifest)", "manifest-long-integer"),
])
def test_native_manifest_with_wrong_types(tmp_path, manifest):
    path = _native_variant(tmp_path / "bad.skf", manifest)
    outcome(read_file, path)


def _npy_header(shape: tuple) -> bytes:
    header = repr({"descr": "<f8", "fortran_order": False, "shape": shape}).encode()
    header += b" " * (-(10 + len(header) + 1) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header


@pytest.mark.parametrize("member", [
    _npy_header((-2, -3)) + bytes(48),  # 'can only specify one unknown dimension'
    _npy_header((2**62, 4)),  # 2**64 elements wrap to 0: 'cannot reshape array of size 0'
], ids=["negative", "wrapping"])
def test_native_array_with_impossible_shape(tmp_path, member):
    path = _native_variant(tmp_path / "shape.skf", members={"cameras/0/timestamps.npy": member})
    outcome(read_file, path)


def _patch_central_directory(data: bytes, member: str, patch) -> bytes:
    """Apply ``patch(bytearray, offset)`` to ``member``'s central directory entry."""
    data = bytearray(data)
    end = data.rfind(b"PK\x05\x06")
    count, _, offset = struct.unpack("<HII", data[end + 10: end + 20])
    for _ in range(count):
        name_length, extra_length, comment_length = struct.unpack(
            "<HHH", data[offset + 28: offset + 34])
        if data[offset + 46: offset + 46 + name_length].decode() == member:
            return bytes(patch(data, offset))
        offset += 46 + name_length + extra_length + comment_length
    raise LookupError(member)


def _zip64_size(size: int):
    """Declare the member's uncompressed size as ``size`` through a ZIP64 extra field."""
    def patch(data: bytearray, offset: int) -> bytearray:
        name_length, extra_length = struct.unpack("<HH", data[offset + 28: offset + 32])
        extra = struct.pack("<HHQ", 1, 8, size)
        struct.pack_into("<I", data, offset + 24, 0xFFFFFFFF)
        struct.pack_into("<H", data, offset + 30, extra_length + len(extra))
        at = offset + 46 + name_length + extra_length
        data[at:at] = extra
        end = data.rfind(b"PK\x05\x06")
        struct.pack_into("<I", data, end + 12, struct.unpack("<I", data[end + 12: end + 16])[0]
                         + len(extra))
        return data
    return patch


def _field(position: int, value: int):
    def patch(data: bytearray, offset: int) -> bytearray:
        struct.pack_into("<H", data, offset + position, value)
        return data
    return patch


@pytest.mark.parametrize("patch", [
    bug_case(("cameras/0/positions.npy", _zip64_size(2**62)), MemoryError,
             "_stored_bytes allocates bytearray(info.file_size) of the declared size "
             "(native.py)", "declared-size-2**62"),
    bug_case(("cameras/0/positions.npy", _zip64_size(2**64 - 1)), OverflowError,
             "bytearray(2**64 - 1) in _stored_bytes (native.py)", "declared-size-2**64"),
    bug_case(("skelfuse.json", _field(10, 99)), NotImplementedError,
             "zipfile's NotImplementedError for an unknown compression method is not caught "
             "(native.py _manifest)", "manifest-method-99"),
    bug_case(("cameras/0/positions.npy", _field(10, 99)), NotImplementedError,
             "the same for an array member (native.py _array)", "array-method-99"),
    bug_case(("skelfuse.json", _field(6, 200)), NotImplementedError,
             "'zip file version 20.0' from zipfile.ZipFile (native.py read_native)",
             "zip-version-20"),
])
def test_native_zip_with_unsupported_metadata(tmp_path, patch):
    member, change = patch
    path = tmp_path / "zip.skf"
    path.write_bytes(_patch_central_directory(_native_base(), member, change))
    outcome(read_file, path)


def test_native_missing_ground_truth_message_names_the_file_once(tmp_path):
    path = _native_variant(tmp_path / "truth.skf", _with("truth", {"skeleton": "kinect_v2"}))
    error = outcome(read_file, path)
    assert isinstance(error, InputError)
    assert str(error).count(str(path)) == 1, str(error)


# ----- resources: allocation and time out of proportion to the file

_LIMITED_READ = """
import resource, sys
limit = int(sys.argv[2])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
from skelfuse.errors import InputError
from skelfuse.io import read_file
try:
    read_file(sys.argv[1])
except InputError:
    pass
"""


def _read_in_child(path: Path, *, memory: int, timeout: float) -> None:
    """Read ``path`` in a child process limited to ``memory`` bytes of address space."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    child = subprocess.run(
        [sys.executable, "-c", _LIMITED_READ, str(path), str(memory)],
        capture_output=True, text=True, timeout=timeout, env=env, check=False,
    )
    last = (child.stderr.strip().splitlines() or [""])[-1]
    if last.split(":")[0].endswith("MemoryError"):  # numpy's _ArrayMemoryError too
        raise MemoryError(f"{path.name}, {path.stat().st_size} bytes: {last}")
    assert child.returncode == 0, child.stderr


def _many_bodies_then_many_frames_ntu(path: Path) -> None:
    """One frame of 64 bodies, then 50 000 frames without one (two bytes each)."""
    lines = ["50001", "64"]
    for body in range(64):
        lines += [f"{body} 0 0 0 0 0 0 0 0 2", "25", *["0 0 1 0 0 0 0 0 0 0 0 2"] * 25]
    path.write_text("\n".join([*lines, *["0"] * 50_000]) + "\n")


def _many_bodies_then_many_frames_csv(path: Path) -> None:
    rows = [f"0,0,{b},SpineBase,0,0,1,c,2" for b in range(3000)]
    rows += [f"{f},{f},0,SpineBase,0,0,1,c,2" for f in range(1, 3001)]
    path.write_text(CSV_HEADER + "\n".join(rows) + "\n")


def _many_bodies_then_many_frames_azure_csv(path: Path) -> None:
    header = ";".join(["timestamp", "body_idx", *(f"{n} ({c})" for n in _AZ for c in "xyz")])
    zeros = ";".join(["0"] * (3 * len(_AZ)))
    rows = [f"0;{b};{zeros}" for b in range(1300)] + [f"{t};0;{zeros}" for t in range(1, 1301)]
    path.write_text("\n".join([header, *rows]) + "\n")


def _many_bodies_then_many_frames_azure_json(path: Path) -> None:
    joints = [[0, 0, 0]] * 32
    frames = [{"timestamp_usec": 0,
               "bodies": [{"body_id": b, "joint_positions": joints} for b in range(800)]}]
    frames += [{"timestamp_usec": t, "bodies": []} for t in range(1, 801)]
    path.write_text(json.dumps({"frames": frames}, separators=(",", ":")))


def _native_declaring_4_gib(path: Path) -> None:
    """A 3 kB recording whose central directory declares a 4 GiB member."""
    def patch(data: bytearray, offset: int) -> bytearray:
        struct.pack_into("<I", data, offset + 24, 0xFFFFFFF0)
        return data
    path.write_bytes(_patch_central_directory(_native_base(), "cameras/0/positions.npy", patch))


@pytest.mark.skipif(sys.platform != "linux", reason="limits the child with RLIMIT_AS")
@pytest.mark.parametrize(("make", "name"), [
    (_many_bodies_then_many_frames_ntu, "a.skeleton"),
    (_many_bodies_then_many_frames_csv, "a.csv"),
    (_many_bodies_then_many_frames_azure_csv, "positions_3d.csv"),
    (_many_bodies_then_many_frames_azure_json, "a.json"),
    (_native_declaring_4_gib, "a.skf"),
], ids=["ntu", "csv", "azure-csv", "azure-json", "native"])
def test_small_files_read_within_1_gib(tmp_path, make, name):
    path = tmp_path / name
    make(path)
    assert path.stat().st_size < 600_000
    _read_in_child(path, memory=1 << 30, timeout=60)


def test_csv_with_many_bodies_in_one_frame_reads_promptly(tmp_path):
    path = tmp_path / "crowd.csv"
    path.write_text(CSV_HEADER + "".join(f"0,0,{b},SpineBase,0,0,1,c,2\n" for b in range(25_000)))
    _read_in_child(path, memory=4 << 30, timeout=4)
