"""The live hub's recording on disk: a journal while it runs, a native ``.skf`` once closed.

While ``skelfuse live --record OUT.skf`` runs, ``OUT.skf`` is a **journal**: a ZIP with no
central directory, every member stored with its size and CRC in its local header, written in
*chunks* (what arrived since the last flush), each chunk ended by a small ``end.json`` member
and flushed to disk (``os.fsync``). A process killed at any point leaves a file that
:func:`skelfuse.io.zip_recovery.recover` walks up to its last whole member; the chunks whose
``end.json`` is there are read (:func:`assemble`), a chunk cut short is left out. On close,
:func:`finalize` writes the ordinary native layout beside the journal (frames of each camera
sorted by time, the tick table remapped to match) and renames it over the journal, so the
name holds a readable file at every instant. ``docs/format.md`` has the layout.

Members of a live recording, beside the native ones (``K`` ticks, ``C`` cameras, ``F`` fused
frames, ``N`` fused people summed over them, ``J`` joints of the fused skeleton)::

    live/config.toml            the fusion configuration (TOML, skelfuse fuse --config)
    live/retunes.json           the changes made to it while the hub ran (the viewer's
                                tuning): ``[[tick, TOML], ...]``, each in force from that
                                tick's index on (absent: none; the journal keeps them in
                                each chunk's ``end.json``)
    live/ticks/times.npy        (K,)      float64 s, world clock
    live/ticks/chosen.npy       (K, C)    int64 index of the frame that stood for the tick
                                          in each camera's stream, -1 for none
    live/fused/times.npy        (F,)      float64 s, world clock
    live/fused/counts.npy       (F,)      int64 people in each fused frame
    live/fused/person_ids.npy   (N,)      int64
    live/fused/positions.npy    (N, J, 3) float64 m, world frame, NaN where not estimated
"""

from __future__ import annotations

import dataclasses
import datetime
import io
import json
import logging
import os
import struct
import zipfile
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..model.frames import FusedFrame
from ..model.recording import CameraStream, Recording
from . import native
from .atomic import atomic_open

__all__ = ["JOURNAL", "LIVE_VERSION", "JournalWriter", "LiveData", "assemble", "finalize",
           "is_journal", "is_live", "live_manifest", "open_journal", "order_frames",
           "read_live"]

logger = logging.getLogger(__name__)

LIVE_VERSION = 1
JOURNAL, FINAL = "journal", "final"
CONFIG = "live/config.toml"
RETUNES = "live/retunes.json"
CAMERA_FIELDS = dict(native._CAMERA_ARRAYS)
TICK_FIELDS = {"times": np.float64, "chosen": np.int64}
FUSED_FIELDS = {"times": np.float64, "counts": np.int64, "person_ids": np.int64,
                "positions": np.float64}


def live_manifest(cameras: list[dict[str, Any]], calibration: dict[str, Any],
                  skeleton: str, metadata: dict[str, Any]) -> dict[str, Any]:
    """The journal's manifest: ``cameras`` as ``(name, skeleton, body_slots)`` dicts."""
    from .. import __version__

    return {
        "format": native.FORMAT_NAME, "version": native.FORMAT_VERSION,
        "generator": f"skelfuse {__version__}",
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "cameras": [{"name": c["name"], "skeleton": c["skeleton"], "source_format": "live",
                     "timestamps_nominal": False, "frames": None,
                     "body_slots": int(c["body_slots"]), "orientations": False,
                     "metadata": {}} for c in cameras],
        "calibration": calibration, "truth": None, "metadata": metadata,
        "live": {"version": LIVE_VERSION, "layout": JOURNAL, "skeleton": skeleton,
                 "clock": "hub", "cameras": [c["name"] for c in cameras],
                 "skeletons": [c["skeleton"] for c in cameras]},
    }


# ----- writing ------------------------------------------------------------------------

def _local_member(name: str, data: bytes) -> bytes:
    """One stored ZIP member, sizes and CRC in its local header (no data descriptor), as
    :func:`~skelfuse.io.zip_recovery.recover` needs. Dated 1980-01-01 like ``write_native``."""
    encoded = name.encode("utf-8")
    header = struct.pack("<4sHHHHHIIIHH", b"PK\x03\x04", 20, 0x800, zipfile.ZIP_STORED, 0,
                         33, zlib.crc32(data), len(data), len(data), len(encoded), 0)
    return header + encoded + data


class JournalWriter:
    """Appends chunks to the journal at ``path`` (created; an existing file is replaced).

    Not thread-safe: one owner (the recorder's writer thread) calls it.
    """

    def __init__(self, path: str, manifest: dict[str, Any], config_toml: str) -> None:
        self.path = path
        self.chunks = 0
        try:
            self._file = open(path, "wb")  # noqa: SIM115 - closed by close()
        except OSError as error:
            raise InputError(f"cannot write: {error.strerror}", path) from None
        text = json.dumps(manifest, indent=1, allow_nan=False).encode()
        # the manifest first, as in every native file, so sniffing finds it in the head
        self._append([(native.MANIFEST, text), (CONFIG, config_toml.encode())])

    def write_chunk(self, cameras: list[dict[str, np.ndarray]], ticks: dict[str, np.ndarray],
                    fused: dict[str, np.ndarray],
                    retunes: list[tuple[int, str]] = ()) -> None:
        """One chunk: per camera its new frames (:data:`CAMERA_FIELDS`, arrival order),
        the new ticks (:data:`TICK_FIELDS`, ``chosen`` in arrival indices), fused frames
        (:data:`FUSED_FIELDS`) and configuration changes (``(tick index, TOML)``); on disk
        (fsync) when this returns."""
        prefix = f"journal/{self.chunks:06d}"
        members = []
        for k, arrays in enumerate(cameras):
            members += [(f"{prefix}/cameras/{k}/{field}.npy", native._npy_bytes(arrays[field]))
                        for field in CAMERA_FIELDS]
        members += [(f"{prefix}/ticks/{f}.npy", native._npy_bytes(ticks[f])) for f in TICK_FIELDS]
        members += [(f"{prefix}/fused/{f}.npy", native._npy_bytes(fused[f]))
                    for f in FUSED_FIELDS]
        end = {"frames": [int(a["timestamps"].shape[0]) for a in cameras],
               "ticks": int(ticks["times"].shape[0]), "fused": int(fused["times"].shape[0])}
        if retunes:
            end["retunes"] = [[int(tick), str(text)] for tick, text in retunes]
        members.append((f"{prefix}/end.json", json.dumps(end).encode()))
        self._append(members)
        self.chunks += 1

    def _append(self, members: list[tuple[str, bytes]]) -> None:
        self._file.write(b"".join(_local_member(name, data) for name, data in members))
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


def order_frames(times: np.ndarray, used: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A camera's frames in stream order: sorted by time (ties by arrival), one per time.

    Parameters
    ----------
    times:
        ``(T,)`` seconds, in arrival order.
    used:
        ``(T,)`` bool, a tick took the frame.

    Returns
    -------
    keep:
        ``(T',)`` arrival indices of the frames kept, in stream order (strictly increasing
        times). Of frames with one time, the one a tick took is kept, else the first to
        arrive (the synchroniser drops a frame whose time it holds already, and one it
        forgot can stand for no coming tick, so two of one time are never both taken).
    stream_index:
        ``(T,)`` int64 arrival index -> stream index; a frame left out maps to the kept
        frame of its time.
    """
    n = times.shape[0]
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    order = np.lexsort((np.arange(n), times))
    sorted_times = times[order]
    kept = np.ones(n, bool)
    starts = np.flatnonzero(np.r_[True, sorted_times[1:] != sorted_times[:-1]])
    ends = np.r_[starts[1:], n]
    pick = order[starts].copy()
    for g in np.flatnonzero(ends - starts > 1):
        group = order[starts[g]:ends[g]]
        taken = group[used[group]]
        pick[g] = taken[0] if taken.size else group[0]
        kept[starts[g]:ends[g]] = group == pick[g]
    keep = order[kept]
    stream_index = np.empty(n, np.int64)
    stream_index[keep] = np.arange(keep.size)
    group_of = np.repeat(np.arange(starts.size), ends - starts)
    stream_index[order] = stream_index[pick[group_of]]
    return keep, stream_index


def _remap(column: np.ndarray, stream_index: np.ndarray) -> np.ndarray:
    """A tick table's column of arrival indices as stream indices (-1 stays -1)."""
    out = column.copy()
    taken = column >= 0
    out[taken] = stream_index[column[taken]]
    return out


# ----- reading ------------------------------------------------------------------------

@dataclass
class LiveData:
    """What a live recording holds beside its camera frames.

    Attributes
    ----------
    recording:
        The cameras' frames (timestamps on the hub's clock), the calibration, metadata.
    tick_times:
        ``(K,)`` seconds, world clock: each tick handed to ``Fuser.step``.
    chosen:
        ``(K, C)`` int64: per tick and camera (the recording's camera order, the fuser's)
        the index in that camera's stream of the frame that stood for the tick, -1 none.
    fused:
        The fused frames the hub published, as arrays (:data:`FUSED_FIELDS`).
    config_toml:
        The fusion configuration, TOML.
    skeleton:
        The fused skeleton's name.
    recovered:
        The recorder did not close the file: read up to its last complete chunk.
    cameras, camera_skeletons:
        The hub's cameras, in the fuser's order, and their skeletons' names: a camera that
        never sent a frame has a column of -1 in ``chosen`` but no stream in
        ``recording`` (a stream holds at least one frame).
    retunes:
        ``(tick index, TOML)`` of each change of the configuration while the hub ran, in
        force from that tick on.
    """

    recording: Recording
    tick_times: np.ndarray
    chosen: np.ndarray
    fused: dict[str, np.ndarray]
    config_toml: str
    skeleton: str
    recovered: bool = False
    cameras: list[str] | None = None
    camera_skeletons: list[str] | None = None
    retunes: list[tuple[int, str]] = dataclasses.field(default_factory=list)

    def fused_frames(self) -> list[FusedFrame]:
        """The published fused frames, in order."""
        f = self.fused
        bounds = np.r_[0, np.cumsum(f["counts"])]
        return [FusedFrame(float(t), f["positions"][a:b], f["person_ids"][a:b])
                for t, a, b in zip(f["times"].tolist(), bounds[:-1], bounds[1:], strict=True)]


def is_live(manifest: dict[str, Any]) -> bool:
    live = manifest.get("live")
    return isinstance(live, dict) and live.get("layout") in (JOURNAL, FINAL)


def is_journal(manifest: dict[str, Any]) -> bool:
    """``manifest`` is that of a live recording still being written (or never finished)."""
    live = manifest.get("live")
    return isinstance(live, dict) and live.get("layout") == JOURNAL


def open_journal(path: str):
    """The members of a live journal whose recorder was killed (no central directory), as
    a :class:`~skelfuse.io.zip_recovery.RecoveredArchive`; None for any other file."""
    from .zip_recovery import recover

    try:
        archive = recover(path)
        if archive is None or archive.namelist()[0] != native.MANIFEST:
            return None
        manifest = json.loads(archive.read(native.MANIFEST).decode("utf-8"))
    except (OSError, zipfile.BadZipFile, UnicodeDecodeError, ValueError, RecursionError):
        return None
    if not isinstance(manifest, dict) or not is_live(manifest):
        return None
    return archive if is_journal(manifest) else None


def read_live(path: str | os.PathLike[str]) -> LiveData:
    """A live recording (closed, or a journal recovered up to its last complete chunk)."""
    path = os.fspath(path)
    with native._open_archive(path) as archive:
        manifest = native._manifest(archive, path)
        if not is_live(manifest):
            raise InputError("not a live recording (skelfuse live --record writes those)", path)
        try:
            if is_journal(manifest):
                return assemble(archive, manifest, path)
            recording = native._read(archive, path)
            ticks = {f: native._array(archive, f"live/ticks/{f}.npy", d, path)
                     for f, d in TICK_FIELDS.items()}
            fused = {f: native._array(archive, f"live/fused/{f}.npy", d, path)
                     for f, d in FUSED_FIELDS.items()}
            config = _text(archive, path)
            retunes = _final_retunes(archive, path)
        except NotImplementedError as error:
            raise InputError(f"damaged or foreign recording: {error}", path) from None
    return _checked(LiveData(recording, ticks["times"], ticks["chosen"], fused, config,
                             str(manifest["live"].get("skeleton")), False,
                             *_camera_lists(manifest, path), retunes), path)


def _final_retunes(archive, path: str) -> list[tuple[int, str]]:
    if RETUNES not in archive.namelist():
        return []
    try:
        return _retune_list(json.loads(archive.read(RETUNES).decode("utf-8")), path)
    except (UnicodeDecodeError, ValueError):
        raise InputError(f"damaged live recording: {RETUNES} is not JSON", path) from None


def _retune_list(value, path: str) -> list[tuple[int, str]]:
    """``[[tick, TOML], ...]`` checked."""
    if not isinstance(value, list) or not all(
            isinstance(v, list) and len(v) == 2 and isinstance(v[0], int)
            and isinstance(v[1], str) for v in value):
        raise InputError("damaged live recording: its configuration changes are not "
                         "[[tick, TOML], ...]", path)
    return [(int(tick), text) for tick, text in value]


def _chunk_retunes(chunks, path: str) -> list[tuple[int, str]]:
    return [change for _, end in chunks for change in _retune_list(end.get("retunes", []),
                                                                   path)]


def _camera_lists(manifest: dict[str, Any], path: str) -> tuple[list[str], list[str]]:
    live = manifest["live"]
    names, skeletons = live.get("cameras"), live.get("skeletons")
    if (not isinstance(names, list) or not isinstance(skeletons, list)
            or len(names) != len(skeletons)):
        raise InputError("damaged live recording: no camera list in the manifest's live", path)
    return [str(n) for n in names], [str(s) for s in skeletons]


def _text(archive, path: str) -> str:
    try:
        return archive.read(CONFIG).decode("utf-8")
    except KeyError:
        raise InputError(f"damaged live recording: {CONFIG} is missing", path) from None
    except (zipfile.BadZipFile, UnicodeDecodeError, OSError):
        raise InputError(f"damaged live recording: {CONFIG} unreadable", path) from None


def _checked(data: LiveData, path: str) -> LiveData:
    """Refuse a tick table or fused output that does not fit the frames."""
    streams = {s.name: s for s in data.recording.streams()}
    times, chosen, f = data.tick_times, data.chosen, data.fused
    if times.ndim != 1 or chosen.shape != (times.shape[0], len(data.cameras)):
        raise InputError(f"damaged live recording: tick table {times.shape} and "
                         f"{chosen.shape} for {len(data.cameras)} cameras", path)
    if not set(streams) <= set(data.cameras):
        raise InputError("damaged live recording: its cameras are not the hub's", path)
    for c, name in enumerate(data.cameras):
        frames = streams[name].n_frames if name in streams else 0
        if chosen.size and not ((chosen[:, c] >= -1) & (chosen[:, c] < frames)).all():
            raise InputError(f"damaged live recording: a tick names a frame camera "
                             f"{name!r} does not have", path)
    counts = f["counts"]
    if (f["times"].shape != counts.shape or (counts < 0).any()
            or int(counts.sum()) != f["person_ids"].shape[0]
            or f["positions"].ndim != 3 or f["positions"].shape[0] != counts.sum()
            or f["positions"].shape[2:] != (3,)):
        raise InputError("damaged live recording: the fused output's arrays disagree", path)
    return data


def _chunks(archive, path: str) -> list[tuple[str, dict[str, Any]]]:
    """``(prefix, end marker)`` of each complete chunk of a journal, in order."""
    found = []
    while True:
        prefix = f"journal/{len(found):06d}"
        try:
            end = json.loads(archive.read(f"{prefix}/end.json"))
        except KeyError:
            return found
        except (zipfile.BadZipFile, ValueError, OSError):
            raise InputError(f"damaged live recording: {prefix}/end.json unreadable",
                             path) from None
        found.append((prefix, end))


def assemble(archive, manifest: dict[str, Any], path: str) -> LiveData:
    """A journal's complete chunks as a live recording (read whole, every CRC checked)."""
    from ..model.calibration import Calibration

    chunks = _chunks(archive, path)
    entries = manifest["cameras"]
    parts: dict[str, list] = {}
    for prefix, _ in chunks:
        for k in range(len(entries)):
            for field, dtype in CAMERA_FIELDS.items():
                parts.setdefault(f"{k}/{field}", []).append(
                    native._array(archive, f"{prefix}/cameras/{k}/{field}.npy", dtype, path))
        for group, fields in (("ticks", TICK_FIELDS), ("fused", FUSED_FIELDS)):
            for field, dtype in fields.items():
                parts.setdefault(f"{group}/{field}", []).append(
                    native._array(archive, f"{prefix}/{group}/{field}.npy", dtype, path))
    skeleton = str(manifest["live"].get("skeleton"))
    joints = _joints(skeleton, path)
    empty = {"ticks/times": (0,), "ticks/chosen": (0, len(entries)), "fused/times": (0,),
             "fused/counts": (0,), "fused/person_ids": (0,), "fused/positions": (0, joints, 3)}
    joined = {key: np.concatenate(arrays) for key, arrays in parts.items()}
    for key, shape in empty.items():
        group, field = key.split("/")
        dtype = (TICK_FIELDS if group == "ticks" else FUSED_FIELDS)[field]
        joined.setdefault(key, np.zeros(shape, dtype))
    chosen = joined["ticks/chosen"]
    streams = []
    for k, entry in enumerate(entries):
        arrays = {field: joined.get(f"{k}/{field}") for field in CAMERA_FIELDS}
        if arrays["timestamps"] is None:
            arrays = _empty_camera(entry, path)
        try:
            stream, stream_index, counts = _ordered_stream(entry, arrays, chosen[:, k])
        except InputError as error:
            raise error.located(path) from None
        except (KeyError, TypeError, ValueError, IndexError) as error:
            raise InputError(f"camera {k} is inconsistent: {error}", path) from None
        chosen[:, k] = _remap(chosen[:, k], stream_index)
        stream.metadata["live"] = counts
        if stream.n_frames:  # a camera that never sent a frame has no stream
            streams.append(stream.validate(path))
    if not streams:
        raise InputError(f"an unfinished live recording (it was not closed) without one "
                         f"complete chunk of frames ({len(chunks)} chunk(s)): nothing to read",
                         path)
    calibration = (Calibration.from_json(manifest["calibration"], path)
                   if manifest.get("calibration") else None)
    metadata = dict(manifest.get("metadata") or {})
    metadata["live"] = {**manifest["live"], "layout": FINAL, "recovered": True,
                        "ticks": int(chosen.shape[0]), "fused": int(joined["fused/times"].size)}
    last = max((s.timestamps[-1] for s in streams if s.n_frames), default=float("nan"))
    tail = getattr(archive, "tail", 0)
    logger.warning("%s: recovered an unfinished live recording (it was not closed): %d "
                   "complete chunk(s), frames up to %.3f s on the hub clock; %d byte(s) after "
                   "them left out", path, len(chunks), last, tail)
    recording = Recording.from_streams(streams, calibration=calibration, metadata=metadata)
    return _checked(LiveData(recording, joined["ticks/times"], chosen,
                             {f: joined[f"fused/{f}"] for f in FUSED_FIELDS},
                             _text(archive, path), skeleton, True,
                             *_camera_lists(manifest, path), _chunk_retunes(chunks, path)),
                    path)


def _joints(skeleton: str, path: str) -> int:
    from ..model.skeletons import get_skeleton

    try:
        return get_skeleton(skeleton).n_joints
    except InputError as error:
        raise error.located(path) from None


def _empty_camera(entry: dict[str, Any], path: str) -> dict[str, np.ndarray]:
    slots, joints = int(entry["body_slots"]), _joints(str(entry["skeleton"]), path)
    return {"timestamps": np.zeros(0), "positions": np.zeros((0, slots, joints, 3)),
            "states": np.zeros((0, slots, joints), np.uint8),
            "body_ids": np.zeros((0, slots), np.int64)}


def _ordered_stream(entry: dict[str, Any], arrays: dict[str, np.ndarray], chosen: np.ndarray):
    """A camera's arrival-order frames as a stream in time order: ``(stream, arrival ->
    stream index, counts for its metadata)``."""
    times = arrays["timestamps"]
    used = np.zeros(times.shape[0], bool)
    used[chosen[chosen >= 0]] = True
    keep, stream_index = order_frames(times, used)
    stream = CameraStream(
        name=str(entry["name"]), skeleton=str(entry["skeleton"]), source_format="live",
        timestamps_nominal=False, metadata=dict(entry.get("metadata") or {}),
        **{field: arrays[field][keep] for field in CAMERA_FIELDS})
    counts = {"received": int(times.shape[0]), "left_out": int(times.shape[0] - keep.size),
              "out_of_order": int((np.diff(keep) < 0).sum())}
    return stream, stream_index, counts


# ----- closing ------------------------------------------------------------------------

def finalize(path: str) -> None:
    """Turn the journal at ``path`` into the native layout, atomically (written beside it,
    fsynced, renamed over it): a kill during this leaves the journal as it was.

    Memory: the timestamps, tick table and fused output are loaded; positions, states and
    body ids are copied a block of frames at a time straight from the journal.
    """
    from .zip_recovery import recover

    archive = recover(path)
    if archive is None:
        raise InputError("not a live journal", path)
    manifest = native._manifest(archive, path)
    chunks = _chunks(archive, path)
    entries = manifest["cameras"]
    joints = _joints(str(manifest["live"].get("skeleton")), path)
    ticks = {f: _joined(archive, chunks, f"ticks/{f}.npy", d, path)
             for f, d in TICK_FIELDS.items()}
    fused = {f: _joined(archive, chunks, f"fused/{f}.npy", d, path)
             for f, d in FUSED_FIELDS.items()}
    fused["positions"] = fused["positions"].reshape(-1, joints, 3)
    chosen = ticks["chosen"].reshape(-1, len(entries))
    plans = []
    for k, entry in enumerate(entries):
        times = _joined(archive, chunks, f"cameras/{k}/timestamps.npy", np.float64, path)
        used = np.zeros(times.shape[0], bool)
        used[chosen[:, k][chosen[:, k] >= 0]] = True
        keep, stream_index = order_frames(times, used)
        chosen[:, k] = _remap(chosen[:, k], stream_index)
        entry["frames"] = int(keep.size)
        entry["metadata"] = {**entry.get("metadata", {}), "live": {
            "received": int(times.shape[0]), "left_out": int(times.shape[0] - keep.size),
            "out_of_order": int((np.diff(keep) < 0).sum())}}
        plans.append((k, times, keep))
    plans = [plan for plan in plans if plan[2].size]  # a camera that sent nothing: no stream
    manifest["cameras"] = [entries[k] for k, _, _ in plans]
    manifest["live"] = {**manifest["live"], "layout": FINAL, "ticks": int(chosen.shape[0]),
                        "fused": int(fused["times"].shape[0])}
    manifest["metadata"] = {**manifest.get("metadata", {}),
                            "live": {**manifest["live"], "recovered": False}}
    config = _text(archive, path)
    with atomic_open(path, "wb") as f, zipfile.ZipFile(f, "w", zipfile.ZIP_STORED,
                                                       allowZip64=True) as out:
        native._put(out, native.MANIFEST, json.dumps(manifest, indent=1).encode(),
                    zipfile.ZIP_STORED)
        for number, (k, times, keep) in enumerate(plans):
            native._put(out, f"cameras/{number}/timestamps.npy",
                        native._npy_bytes(times[keep]), zipfile.ZIP_STORED)
            slots = int(entries[k]["body_slots"])
            joints_k = _joints(str(entries[k]["skeleton"]), path)
            for field, row in (("positions", (slots, joints_k, 3)),
                               ("states", (slots, joints_k)), ("body_ids", (slots,))):
                _copy_rows(archive, chunks, out, (k, number, field), row, keep, path)
        native._put(out, CONFIG, config.encode(), zipfile.ZIP_STORED)
        retunes = _chunk_retunes(chunks, path)
        if retunes:
            native._put(out, RETUNES, json.dumps([list(r) for r in retunes]).encode(),
                        zipfile.ZIP_STORED)
        for name, arrays in (("ticks", {"times": ticks["times"], "chosen": chosen}),
                             ("fused", fused)):
            for field, array in arrays.items():
                native._put(out, f"live/{name}/{field}.npy", native._npy_bytes(array),
                            zipfile.ZIP_STORED)


def _joined(archive, chunks, member: str, dtype, path: str) -> np.ndarray:
    arrays = [native._array(archive, f"{prefix}/{member}", dtype, path) for prefix, _ in chunks]
    if not arrays:
        return np.zeros(0, dtype)
    return np.concatenate(arrays)


#: Frames copied at a time when a journal is finalized.
_COPY_FRAMES = 2048


def _copy_rows(archive, chunks, out: zipfile.ZipFile, which: tuple[int, int, str],
               row_shape: tuple, keep: np.ndarray, path: str) -> None:
    """Write ``cameras/NUMBER/FIELD.npy`` from the journal's camera ``k`` (``which`` is
    ``(k, number, field)``): its rows ``keep`` (arrival indices), in that order, streamed
    from memory maps of the chunks' members."""
    k, number, field = which
    name = f"cameras/{number}/{field}.npy"
    dtype = np.dtype(CAMERA_FIELDS[field])
    maps = []
    for prefix, _ in chunks:
        member = native._stored_member(archive, f"{prefix}/cameras/{k}/{field}.npy", dtype,
                                       path)
        if member.shape[1:] != row_shape:
            raise InputError(f"damaged live journal: {prefix}/{name} has rows "
                             f"{member.shape[1:]}, expected {row_shape}", path)
        maps.append(np.memmap(path, dtype, "r", member.offset, member.shape)
                    if member.shape[0] else np.zeros(member.shape, dtype))
    starts = np.cumsum([0] + [m.shape[0] for m in maps])
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {
        "descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
        "shape": (int(keep.size), *row_shape)})
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.external_attr = 0o644 << 16
    with out.open(info, "w", force_zip64=True) as member:
        member.write(header.getvalue())
        for a in range(0, keep.size, _COPY_FRAMES):
            rows = keep[a:a + _COPY_FRAMES]
            chunk_of = np.searchsorted(starts, rows, side="right") - 1
            block = np.empty((rows.size, *row_shape), dtype)
            for c in np.unique(chunk_of):
                mine = chunk_of == c
                block[mine] = maps[c][rows[mine] - starts[c]]
            member.write(block.tobytes())
    del maps
