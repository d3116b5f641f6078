"""Readers and writers of every input and output format, chosen by content.

Each format module provides ``sniff(head, path) -> bool`` (does this file look like mine?) and
``read(path, name) -> list[CameraStream]`` (or, for the native format, a whole
:class:`~skelfuse.recording.Recording`). :func:`read_recording` turns command-line inputs
(``PATH`` or ``NAME=PATH``) into one recording.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Sequence
from os import PathLike, fspath

from ..errors import InputError
from ..model.recording import MAX_RANGE_M, CameraStream, Recording, limit_range

__all__ = ["FORMATS", "detect_format", "distinct_inputs", "parse_input", "read_file",
           "read_recording", "write"]

#: Format name -> module (inside :mod:`skelfuse.io`), in the order they are sniffed.
FORMATS: dict[str, str] = {
    "native": "native",
    "ntu": "ntu",
    "azure-json": "azure_json",
    "nw-ucla": "nwucla",
    "azure-csv": "azure_csv",
    "csv": "csv",
}

_HEAD_BYTES = 4096


def _module(fmt: str):
    return importlib.import_module(f".{FORMATS[fmt]}", __name__)


def parse_input(spec: str) -> tuple[str | None, str]:
    """Split ``NAME=PATH`` into ``(NAME, PATH)``; a plain path gives ``(None, PATH)``.

    A path that exists as given wins over the split, so a file whose name holds ``=`` still
    reads.
    """
    if "=" in spec and not os.path.exists(spec):
        name, path = spec.split("=", 1)
        if name and path:
            return name, path
    return None, spec


def detect_format(path: str | PathLike[str]) -> str:
    """Name of the format of ``path``, decided from its content (and extension where shared)."""
    path = fspath(path)
    try:
        with open(path, "rb") as f:
            head = f.read(_HEAD_BYTES)
    except IsADirectoryError:
        raise InputError("is a folder, not a recording", path) from None
    except OSError as error:
        raise InputError(f"cannot read: {error.strerror}", path) from None
    if not head.strip():
        raise InputError("empty file", path)
    if head.lstrip().startswith(b"HIERARCHY"):
        raise InputError(
            "a BVH motion-capture file, not a camera recording: it is motion for "
            "'skelfuse simulate --motion'", path,
        )
    for fmt in FORMATS:
        if _module(fmt).sniff(head, path):
            return fmt
    raise InputError(
        "unrecognised format (expected an NTU .skeleton, Azure Kinect JSON or CSV, "
        "Northwestern-UCLA JSON, skelfuse CSV or a skelfuse recording)",
        path,
    )


def read_file(path: str | PathLike[str], name: str | None = None, *,
              max_range: float = MAX_RANGE_M, out_of_range: str = "error") -> Recording:
    """Read one file of any supported format into a :class:`Recording`.

    ``name`` renames the camera of a single-camera file (the default is the file's stem).
    Joints beyond ``max_range`` metres of their camera are an error or are left out, as
    ``out_of_range`` says (:func:`~skelfuse.recording.limit_range`).
    """
    path = fspath(path)
    fmt = detect_format(path)
    result = _limited(_module(fmt).read(path, name), max_range, out_of_range, path)
    if isinstance(result, Recording):
        if name is not None:
            if len(result.cameras) != 1:
                raise InputError(
                    f"NAME=PATH names one camera, but the file holds {len(result.cameras)}", path
                )
            old = result.camera_names[0]
            stream = result.streams()[0].renamed(name)
            calibration = result.calibration
            if calibration is not None and old in calibration.cameras:
                from ..model.calibration import Calibration

                calibration = Calibration({name: calibration.cameras[old]},
                                          calibration.floor_normal, calibration.floor_d,
                                          calibration.extra)
            result = Recording({name: stream}, calibration, result.truth, result.metadata)
        return result
    streams: list[CameraStream] = result
    if name is not None:
        if len(streams) != 1:
            raise InputError(f"NAME=PATH names one camera, but the file holds {len(streams)}", path)
        streams = [streams[0].renamed(name)]
    return Recording.from_streams(streams, metadata={"sources": [path]})


def _limited(result, max_range: float, policy: str, path: str):
    """A reader's result with every camera held to :func:`limit_range`."""
    if isinstance(result, Recording):
        cameras = {name: limit_range(stream, max_range, policy, path)
                   for name, stream in result.cameras.items()}
        return Recording(cameras, result.calibration, result.truth, result.metadata)
    return [limit_range(stream, max_range, policy, path) for stream in result]


def distinct_inputs(inputs: Sequence[str | PathLike[str]]) -> list[tuple[str | None, str]]:
    """``(NAME, PATH)`` of each input, refusing one file given twice (under two names, or
    two paths to it): its cameras would count as two cameras that agree perfectly."""
    seen: dict[tuple[int, int], str] = {}
    out = []
    for spec in inputs:
        name, path = parse_input(fspath(spec))
        try:
            info = os.stat(path)
        except OSError:
            info = None  # the reader says what is wrong with it
        if info is not None and (info.st_dev, info.st_ino) in seen:
            raise InputError(f"is given twice (also as {seen[(info.st_dev, info.st_ino)]}): "
                             "one file is one set of cameras", path)
        if info is not None:
            seen[(info.st_dev, info.st_ino)] = fspath(spec)
        out.append((name, path))
    return out


def read_recording(inputs: Sequence[str | PathLike[str]], *, max_range: float = MAX_RANGE_M,
                   out_of_range: str = "error") -> Recording:
    """Read command-line inputs (``PATH`` or ``NAME=PATH``) into one recording.

    Cameras keep input order. Calibration and ground truth come from the inputs that carry
    them (native recordings); two inputs carrying them is an error, and so is one file given
    twice. ``max_range`` and ``out_of_range`` are :func:`read_file`'s.
    """
    if not inputs:
        raise InputError("no input files given")
    streams: list[CameraStream] = []
    calibration = truth = None
    metadata: dict = {"sources": []}
    for name, path in distinct_inputs(inputs):
        part = read_file(path, name, max_range=max_range, out_of_range=out_of_range)
        streams.extend(part.streams())
        metadata["sources"].append(path)
        for attr in ("calibration", "truth"):
            value = getattr(part, attr)
            if value is None:
                continue
            if (calibration if attr == "calibration" else truth) is not None:
                raise InputError(f"more than one input carries a {attr}", path)
            if attr == "calibration":
                calibration = value
            else:
                truth = value
    return Recording.from_streams(streams, calibration=calibration, truth=truth, metadata=metadata)


#: Output extension -> the format :func:`write` gives it.
WRITE_FORMATS = {".csv": "csv", ".skeleton": "skeleton", ".skf": "skf"}


def output_format(path: str | PathLike[str], fmt: str | None = None) -> str:
    """The format to write ``path`` in: ``csv``, ``skeleton`` or ``skf``.

    The extension decides; ``fmt`` names it for outputs whose name cannot (``-``, a device,
    a FIFO, a name without one of the extensions), where it defaults to ``csv``. An
    extension that names another format than ``fmt``, or none that skelfuse writes, is an
    :class:`InputError`.
    """
    from .atomic import is_stream

    path = fspath(path)
    choices = ", ".join(WRITE_FORMATS)
    if fmt is not None and fmt not in WRITE_FORMATS.values():
        raise InputError(f"unknown output format {fmt!r} (expected csv, skeleton or skf)")
    ext = os.path.splitext(path)[1].lower()
    named = WRITE_FORMATS.get(ext)
    if named is not None:
        if fmt is not None and fmt != named:
            raise InputError(f"the name says {ext} but the format asked for is {fmt}", path)
        return named
    if fmt is not None:
        return fmt
    if is_stream(path):
        return "csv"
    raise InputError(f"cannot write {ext or 'a file without an extension'}: name the output "
                     f"{choices} (the extension picks the format)", path)


def write(recording: Recording, path: str | PathLike[str], fmt: str | None = None, *,
          compress: bool = False) -> None:
    """Write ``recording`` in the format :func:`output_format` picks (atomically).

    ``csv`` is the per-camera CSV layout, ``skeleton`` the NTU format (one Kinect v2 camera),
    ``skf`` the native recording (``compress`` deflates it).
    """
    path = fspath(path)
    fmt = output_format(path, fmt)
    if fmt == "csv":
        from .csv import write_camera_csv

        write_camera_csv(recording.streams(), path)
    elif fmt == "skeleton":
        from .ntu import write_ntu

        if len(recording.cameras) != 1:
            raise InputError(
                f"an NTU .skeleton file holds one camera, the input has {len(recording.cameras)}; "
                "convert each camera on its own",
                path,
            )
        write_ntu(recording.streams()[0], path)
    else:
        from .native import write_native

        write_native(recording, path, compress=compress)
