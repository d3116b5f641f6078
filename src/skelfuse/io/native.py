"""skelfuse's native recording format (``.skf``): a ZIP of a JSON manifest and ``.npy`` arrays.

Everything about the layout is in ``docs/format.md``; in short::

    skelfuse.json                   manifest: format name, version, cameras, calibration, truth
    cameras/0/timestamps.npy        (T,)        float64 s
    cameras/0/positions.npy         (T,B,J,3)   float64 m, camera frame, NaN where absent
    cameras/0/states.npy            (T,B,J)     uint8
    cameras/0/body_ids.npy          (T,B)       int64, -1 empty slot
    cameras/0/orientations.npy      (T,B,J,4)   float64 w,x,y,z (optional)
    truth/timestamps.npy, truth/positions.npy (T,P,J,3), truth/person_ids.npy (optional)

Members are stored uncompressed by default, so an hour of four cameras at 30 Hz loads in a
fraction of a second; ``compress=True`` deflates them for archiving. Any tool that reads ZIP
and ``.npy`` (numpy, or a few lines of C) reads the format.
"""

from __future__ import annotations

import datetime
import io
import json
import logging
import os
import struct
import zipfile
import zlib
from os import PathLike, fspath
from typing import Any

import numpy as np

from ..errors import InputError
from ..model.recording import (
    MAX_RANGE_M,
    CameraStream,
    PoseSequence,
    Recording,
    beyond_range,
    limit_range,
)
from .atomic import atomic_open

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "index", "read", "read_manifest", "read_native",
           "sniff", "write_native"]

logger = logging.getLogger(__name__)

FORMAT_NAME = "skelfuse-recording"
FORMAT_VERSION = 1
MANIFEST = "skelfuse.json"

_CAMERA_ARRAYS = {
    "timestamps": np.float64,
    "positions": np.float64,
    "states": np.uint8,
    "body_ids": np.int64,
}


def sniff(head: bytes, path: str) -> bool:
    """A ZIP whose first member is the skelfuse manifest."""
    return head.startswith(b"PK\x03\x04") and MANIFEST.encode() in head[:200]


def read(path: str, name: str | None) -> Recording:
    """Format protocol entry point: the whole recording."""
    return read_native(path)


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def write_native(
    recording: Recording,
    path: str | PathLike[str],
    *,
    compress: bool = False,
    created: str | None = "now",
) -> None:
    """Write ``recording`` as a native ``.skf`` file (atomically).

    Parameters
    ----------
    compress:
        Deflate the arrays (smaller, slower to load). Off by default.
    created:
        The manifest's creation time: ``"now"`` (UTC), a string of your own, or None to
        leave it out, so that the same recording always gives the same bytes.
    """
    from .. import __version__

    cameras = []
    for stream in recording.streams():
        cameras.append({
            "name": stream.name,
            "skeleton": stream.skeleton.name,
            "source_format": stream.source_format,
            "timestamps_nominal": stream.timestamps_nominal,
            "frames": stream.n_frames,
            "body_slots": stream.n_bodies,
            "orientations": stream.orientations is not None,
            "metadata": stream.metadata,
        })
    truth = recording.truth
    manifest: dict[str, Any] = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "generator": f"skelfuse {__version__}",
        "cameras": cameras,
        "calibration": None if recording.calibration is None else recording.calibration.to_json(),
        "truth": None if truth is None else {
            "skeleton": truth.skeleton.name,
            "frames": int(truth.timestamps.shape[0]),
            "persons": int(truth.person_ids.shape[0]),
        },
        "metadata": recording.metadata,
    }
    if created == "now":
        manifest["created"] = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    elif created is not None:
        manifest["created"] = created
    try:
        manifest_text = json.dumps(manifest, indent=1, allow_nan=False)
    except (TypeError, ValueError) as error:
        raise InputError(f"metadata cannot be stored as JSON: {error}", fspath(path)) from None
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with atomic_open(path, "wb") as f, zipfile.ZipFile(f, "w", compression=method,
                                                       allowZip64=True) as archive:
        # the manifest goes first and uncompressed, so sniffing finds its name in the head
        _put(archive, MANIFEST, manifest_text.encode(), zipfile.ZIP_STORED)
        for k, stream in enumerate(recording.streams()):
            for field in (*_CAMERA_ARRAYS, "orientations"):
                array = getattr(stream, field)
                if array is not None:
                    _put(archive, f"cameras/{k}/{field}.npy", _npy_bytes(array), method)
        if truth is not None:
            for field in ("timestamps", "positions", "person_ids"):
                _put(archive, f"truth/{field}.npy", _npy_bytes(getattr(truth, field)), method)


def _put(archive: zipfile.ZipFile, name: str, data: bytes, method: int) -> None:
    # a fixed member date keeps the bytes of a recording independent of when it was written
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = method
    info.external_attr = 0o644 << 16
    archive.writestr(info, data)


def _open_archive(path: str) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(path)
    except OSError as error:
        raise InputError(f"cannot read: {error.strerror}", path) from None
    except (zipfile.BadZipFile, NotImplementedError, ValueError, EOFError):
        from .live_file import open_journal

        journal = open_journal(path)  # a live recording whose recorder was killed
        if journal is not None:
            return journal
        raise InputError("truncated or damaged skelfuse recording (not a whole ZIP)",
                         path) from None


def read_native(path: str | PathLike[str]) -> Recording:
    """Read a native ``.skf`` recording, checking its manifest and every array's shape."""
    path = fspath(path)
    with _open_archive(path) as archive:
        try:
            return _read(archive, path)
        except NotImplementedError as error:  # a compression method zipfile lacks
            raise InputError(f"damaged or foreign recording: {error}", path) from None


def _read(archive: zipfile.ZipFile, path: str) -> Recording:
    from ..model.calibration import Calibration

    manifest = _manifest(archive, path)
    from .live_file import assemble, is_journal

    if is_journal(manifest):
        return assemble(archive, manifest, path).recording
    streams = []
    for k, entry in enumerate(manifest["cameras"]):
        if not isinstance(entry, dict):
            raise InputError(f"damaged manifest: camera {k} is not an object", path)
        arrays = {
            field: _array(archive, f"cameras/{k}/{field}.npy", dtype, path)
            for field, dtype in _CAMERA_ARRAYS.items()
        }
        if entry.get("orientations"):
            arrays["orientations"] = _array(
                archive, f"cameras/{k}/orientations.npy", np.float64, path
            )
        try:
            stream = CameraStream(
                name=str(entry["name"]),
                skeleton=str(entry["skeleton"]),
                source_format=str(entry.get("source_format", "unknown")),
                timestamps_nominal=bool(entry.get("timestamps_nominal", False)),
                metadata=dict(entry.get("metadata") or {}),
                **arrays,
            )
        except InputError as error:
            raise error.located(path) from None
        except (KeyError, TypeError, ValueError) as error:
            raise InputError(f"camera {k} is inconsistent: {error}", path) from None
        streams.append(stream.validate(path))
    truth = _truth(archive, manifest, path)
    calibration = None
    if manifest.get("calibration"):
        calibration = Calibration.from_json(manifest["calibration"], path)
    return Recording.from_streams(streams, calibration=calibration, truth=truth,
                                  metadata=dict(manifest.get("metadata") or {}))


def index(path: str, name: str | None = None, *, max_range: float = MAX_RANGE_M,
          out_of_range: str = "error"):
    """A native recording as a :class:`~skelfuse.io.source.RecordingSource` whose positions
    and states are read from the file a range of frames at a time.

    Each camera's timestamps and body ids are loaded; its positions and states members are
    checked once, a range at a time (CRC, finite values, states, the range), as
    :func:`read_native` checks them whole. A recording with deflated members cannot be read
    in ranges and is read whole.
    """
    from ..model.calibration import Calibration
    from .source import RecordingSource, checked_reader

    path = fspath(path)
    with _open_archive(path) as archive:
        members = [info for info in archive.infolist() if info.filename.startswith("cameras/")]
        if (any(info.compress_type != zipfile.ZIP_STORED for info in members)
                or not isinstance(archive, zipfile.ZipFile)):  # deflated, or a live journal
            return RecordingSource.from_recording(read_native(path))
        try:
            manifest = _manifest(archive, path)
            cameras = {}
            for k, entry in enumerate(manifest["cameras"]):
                stream = _indexed_camera(archive, path, k, entry, max_range, out_of_range)
                if stream.name in cameras:
                    raise InputError(f"two cameras are both called {stream.name!r}", path)
                cameras[stream.name] = stream
            truth = _truth(archive, manifest, path)
            calibration = None
            if manifest.get("calibration"):
                calibration = Calibration.from_json(manifest["calibration"], path)
        except NotImplementedError as error:
            raise InputError(f"damaged or foreign recording: {error}", path) from None
    if name is not None:
        if len(cameras) != 1:
            raise InputError(f"NAME=PATH names one camera, but the file holds {len(cameras)}",
                             path)
        (stream,) = cameras.values()
        old, stream.name = stream.name, name
        cameras = {name: stream}
        if calibration is not None and old in calibration.cameras:
            calibration = Calibration({name: calibration.cameras[old]}, calibration.floor_normal,
                                      calibration.floor_d, calibration.extra)
    for stream in cameras.values():
        stream.read = checked_reader(stream.read, stream.name, stream.skeleton,
                                     stream.timestamps, stream.body_ids, max_range,
                                     out_of_range, path)
    return RecordingSource(cameras, calibration, truth,
                           dict(manifest.get("metadata") or {}))


#: Frames checked at a time when a native recording is indexed.
_CHECK_FRAMES = 4096


def _indexed_camera(archive: zipfile.ZipFile, path: str, k: int, entry: Any,
                    max_range: float, policy: str):
    """Camera ``k`` of an uncompressed recording as a source reading from the file."""
    from ..model.skeletons import get_skeleton
    from .source import StreamSource

    if not isinstance(entry, dict):
        raise InputError(f"damaged manifest: camera {k} is not an object", path)
    timestamps = _array(archive, f"cameras/{k}/timestamps.npy", np.float64, path)
    body_ids = _array(archive, f"cameras/{k}/body_ids.npy", np.int64, path)
    try:
        skeleton = get_skeleton(str(entry["skeleton"]))
        name = str(entry["name"])
    except InputError as error:
        raise error.located(path) from None
    except KeyError as error:
        raise InputError(f"camera {k} is inconsistent: no {error}", path) from None
    if timestamps.ndim != 1 or body_ids.ndim != 2 or body_ids.shape[0] != timestamps.shape[0]:
        raise InputError(f"camera {k} is inconsistent: timestamps {timestamps.shape}, body "
                         f"ids {body_ids.shape}", path)
    frames, slots, joints = timestamps.shape[0], body_ids.shape[1], skeleton.n_joints
    members = {field: _stored_member(archive, f"cameras/{k}/{field}.npy", dtype, path)
               for field, dtype in (("positions", np.float64), ("states", np.uint8))}
    for field, shape in (("positions", (frames, slots, joints, 3)),
                         ("states", (frames, slots, joints))):
        if members[field].shape != shape:
            raise InputError(f"camera {k} is inconsistent: {field}: expected {shape}, got "
                             f"{members[field].shape}", path)

    def read(start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        return members["positions"].rows(start, stop), members["states"].rows(start, stop)

    source = StreamSource(name, skeleton, timestamps, body_ids, read,
                          str(entry.get("source_format", "unknown")),
                          bool(entry.get("timestamps_nominal", False)),
                          dict(entry.get("metadata") or {}))
    # every value checked once, a range at a time, as read_native checks the whole: the
    # timestamps whole (an empty camera is refused), then the CRCs, then the rest by range
    CameraStream(name, skeleton, timestamps, np.zeros((frames, 0, joints, 3)),
                 np.zeros((frames, 0, joints), np.uint8),
                 np.zeros((frames, 0), np.int64)).validate(path)
    for member in members.values():
        member.check_crc()
    dropped = 0
    for start in range(0, frames, _CHECK_FRAMES):
        chunk = source.frames(start, start + _CHECK_FRAMES)
        try:
            chunk.validate(path)
            if policy == "error":
                limit_range(chunk, max_range, "error", path)
        except InputError as error:
            frame = None if error.frame is None else error.frame + start
            raise InputError(error.message, path, frame=frame) from None
        dropped += int(beyond_range(chunk.positions, chunk.states, max_range).sum())
    if dropped and policy == "drop":
        logger.warning("%s: camera %s: left out %d joint report(s) beyond %g m of the camera",
                       path, name, dropped, max_range)
    return source


class _StoredArray:
    """An uncompressed ``.npy`` member of the recording, read a range of rows at a time."""

    def __init__(self, path: str, info: zipfile.ZipInfo, data_start: int, offset: int,
                 shape: tuple, dtype: np.dtype) -> None:
        self.path, self.info, self.data_start, self.offset = path, info, data_start, offset
        self.shape, self.dtype = shape, dtype
        self.row_bytes = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize

    def rows(self, start: int, stop: int) -> np.ndarray:
        count = max(0, stop - start)
        out = np.empty((count, *self.shape[1:]), self.dtype)
        with open(self.path, "rb") as f:
            f.seek(self.offset + start * self.row_bytes)
            if f.readinto(memoryview(out).cast("B")) != count * self.row_bytes:
                raise InputError("damaged skelfuse recording: "
                                 f"{self.info.filename} is truncated", self.path)
        return out

    def check_crc(self) -> None:
        crc, left = 0, self.info.file_size
        with open(self.path, "rb") as f:
            f.seek(self.data_start)
            while left:
                block = f.read(min(left, 2**24))
                if not block:
                    raise InputError(f"damaged skelfuse recording: {self.info.filename} is "
                                     "truncated", self.path)
                crc = zlib.crc32(block, crc)
                left -= len(block)
        if crc != self.info.CRC:
            raise InputError(f"damaged skelfuse recording: {self.info.filename} fails its "
                             "CRC check", self.path)


def _stored_member(archive: zipfile.ZipFile, member: str, dtype, path: str) -> _StoredArray:
    """An uncompressed ``.npy`` member's shape and where its data starts in the file."""
    info = _member(archive, member, path)
    try:
        data_start = _data_start(info, path)
        with open(path, "rb") as f:
            f.seek(data_start)
            head = f.read(min(info.file_size, _MAX_NPY_HEADER))
        shape, count, offset = _npy_header(head, member, dtype, path)
    except (zipfile.BadZipFile, ValueError, EOFError, OSError) as error:
        raise InputError(f"damaged skelfuse recording: {member}: {error}", path) from None
    if offset + count * np.dtype(dtype).itemsize != info.file_size:
        raise InputError(f"damaged skelfuse recording: {member} has the wrong size", path)
    return _StoredArray(path, info, data_start, data_start + offset, shape, np.dtype(dtype))


def _truth(archive: zipfile.ZipFile, manifest: dict[str, Any], path: str
           ) -> PoseSequence | None:
    if not manifest.get("truth"):
        return None
    arrays = {field: _array(archive, f"truth/{field}.npy", dtype, path)
              for field, dtype in (("timestamps", np.float64), ("positions", np.float64),
                                   ("person_ids", np.int64))}
    try:
        return PoseSequence(skeleton=str(manifest["truth"]["skeleton"]), **arrays)
    except InputError as error:
        raise error.located(path) from None
    except (KeyError, TypeError, ValueError) as error:
        raise InputError(f"ground truth is inconsistent: {error}", path) from None


def read_manifest(path: str | PathLike[str]) -> dict[str, Any]:
    """A native recording's manifest alone (its cameras, metadata, whether it is a live
    recording), checked, without reading any array."""
    path = fspath(path)
    with _open_archive(path) as archive:
        return _manifest(archive, path)


def _manifest(archive: zipfile.ZipFile, path: str) -> dict[str, Any]:
    try:
        info = archive.getinfo(MANIFEST)
        if info.file_size > _MAX_MANIFEST:
            raise InputError(f"damaged skelfuse recording: {MANIFEST} is implausibly large",
                             path)
        manifest = json.loads(archive.read(MANIFEST).decode("utf-8"))
    except KeyError:
        raise InputError(f"not a skelfuse recording: no {MANIFEST} inside", path) from None
    except (zipfile.BadZipFile, UnicodeDecodeError, ValueError, EOFError, OSError,
            RecursionError):
        # ValueError covers bad JSON and integers of thousands of digits
        raise InputError(f"damaged skelfuse recording: {MANIFEST} unreadable", path) from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT_NAME:
        raise InputError("not a skelfuse recording: wrong format name in the manifest", path)
    version = manifest.get("version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise InputError(
            f"recording format version {version!r}: this skelfuse reads up to version "
            f"{FORMAT_VERSION}; upgrade skelfuse", path,
        )
    if not isinstance(manifest.get("cameras"), list):
        raise InputError("damaged manifest: no camera list", path)
    for key in ("metadata", "truth", "calibration"):
        if manifest.get(key) is not None and not isinstance(manifest[key], dict):
            raise InputError(f"damaged manifest: {key} is not an object", path)
    for k, entry in enumerate(manifest["cameras"]):
        if isinstance(entry, dict) and not isinstance(entry.get("metadata") or {}, dict):
            raise InputError(f"damaged manifest: metadata of camera {k} is not an object", path)
    return manifest


def _array(archive: zipfile.ZipFile, member: str, dtype, path: str) -> np.ndarray:
    """One ``.npy`` member as an array of ``dtype``, its CRC checked.

    Stored (uncompressed) members are read straight from the file into the array's memory,
    which is what makes loading an hour of data take a fraction of a second.
    """
    info = _member(archive, member, path)
    try:
        if info.compress_type == zipfile.ZIP_STORED:
            data = _stored_bytes(info, path)
        else:
            data = bytearray(archive.read(member))
        shape, count, offset = _npy_header(bytes(memoryview(data)[:_MAX_NPY_HEADER]), member,
                                           dtype, path)
    except (zipfile.BadZipFile, ValueError, EOFError, OSError, zlib.error) as error:
        raise InputError(f"damaged skelfuse recording: {member}: {error}", path) from None
    if offset + count * np.dtype(dtype).itemsize != len(data):
        raise InputError(f"damaged skelfuse recording: {member} has the wrong size", path)
    return np.frombuffer(data, dtype=dtype, count=count, offset=offset).reshape(shape)


def _member(archive: zipfile.ZipFile, member: str, path: str) -> zipfile.ZipInfo:
    """The member's entry, its declared size checked against the file."""
    try:
        info = archive.getinfo(member)
    except KeyError:
        raise InputError(f"damaged skelfuse recording: {member} is missing", path) from None
    _check_declared_size(info, path)
    return info


def _npy_header(head: bytes, member: str, dtype, path: str) -> tuple[tuple, int, int]:
    """``(shape, element count, data offset)`` of an ``.npy`` whose first bytes are
    ``head``; an other dtype, Fortran order or a negative dimension is refused."""
    header = io.BytesIO(head)
    version = np.lib.format.read_magic(header)
    if version == (1, 0):
        shape, fortran, file_dtype = np.lib.format.read_array_header_1_0(header)
    else:
        shape, fortran, file_dtype = np.lib.format.read_array_header_2_0(header)
    if file_dtype != dtype or fortran:
        raise InputError(f"{member}: expected C-ordered {np.dtype(dtype)}, got {file_dtype}", path)
    if any(n < 0 for n in shape):
        raise InputError(f"damaged skelfuse recording: {member} has a negative dimension", path)
    count = 1
    for n in shape:
        count *= n  # Python integers: no overflow
    return tuple(shape), count, header.tell()


_MAX_NPY_HEADER = 65536 + 16
_MAX_MANIFEST = 64 * 2**20
#: Deflate shrinks recordings of mostly empty slots a lot, but never by more than this.
_MAX_DEFLATE_RATIO = 1100


def _check_declared_size(info: zipfile.ZipInfo, path: str) -> None:
    """Refuse a member whose declared size cannot be true, before allocating for it."""
    on_disk = os.path.getsize(path)
    if info.compress_size > on_disk or (
        info.compress_type == zipfile.ZIP_STORED and info.file_size != info.compress_size
    ) or info.file_size > _MAX_DEFLATE_RATIO * max(info.compress_size, 1024):
        raise InputError(
            f"damaged skelfuse recording: {info.filename} declares {info.file_size} bytes, "
            f"which the {on_disk}-byte file cannot hold", path,
        )


def _data_start(info: zipfile.ZipInfo, path: str) -> int:
    """Where an uncompressed member's bytes start in the file (after its local header)."""
    with open(path, "rb") as f:
        f.seek(info.header_offset)
        local = f.read(30)
    if len(local) != 30 or local[:4] != b"PK\x03\x04":
        raise zipfile.BadZipFile(f"bad local header for {info.filename}")
    name_length, extra_length = struct.unpack("<HH", local[26:30])
    return info.header_offset + 30 + name_length + extra_length


def _stored_bytes(info: zipfile.ZipInfo, path: str) -> bytearray:
    """The bytes of an uncompressed member, read at its offset, CRC checked."""
    start = _data_start(info, path)
    with open(path, "rb") as f:
        f.seek(start)
        data = bytearray(info.file_size)
        if f.readinto(data) != info.file_size:
            raise zipfile.BadZipFile(f"{info.filename} is truncated")
    if zlib.crc32(data) != info.CRC:
        raise zipfile.BadZipFile(f"{info.filename} fails its CRC check")
    return data
