"""Readers and writers of every input and output format, chosen by content.

Formats live in one registry (:mod:`skelfuse.io.registry`): each says how to ``sniff`` a
file (does this look like mine?), ``read`` it (``list[CameraStream]``, or for the native
format a whole :class:`~skelfuse.model.recording.Recording`), optionally ``index`` a long one
and ``write`` a recording. :func:`detect_format` asks them in turn, :func:`read_recording`
turns command-line inputs (``PATH`` or ``NAME=PATH``) into one recording, and
:func:`write` picks the writer by the output's extension.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from os import PathLike, fspath

from ..errors import InputError
from ..model.recording import MAX_RANGE_M, CameraStream, Recording, limit_range
from .registry import (
    FORMATS,
    STREAM_FORMAT,
    Format,
    format_title,
    get_format,
    register_format,
    unregister_format,
)

__all__ = ["FORMATS", "Format", "detect_format", "distinct_inputs", "format_title",
           "get_format", "output_format", "parse_input", "read_file", "read_recording",
           "register_format", "unregister_format", "write"]

_HEAD_BYTES = 4096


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
    fmt = FORMATS.sniff(head, path)
    if fmt is None:
        raise InputError(f"unrecognised format (expected {FORMATS.titles()})", path)
    return fmt.name


def read_file(path: str | PathLike[str], name: str | None = None, *,
              max_range: float = MAX_RANGE_M, out_of_range: str = "error") -> Recording:
    """Read one file of any supported format into a :class:`Recording`.

    ``name`` renames the camera of a single-camera file (the default is the file's stem).
    Joints beyond ``max_range`` metres of their camera are an error or are left out, as
    ``out_of_range`` says (:func:`~skelfuse.model.recording.limit_range`).
    """
    path = fspath(path)
    fmt = detect_format(path)
    result = _limited(get_format(fmt).read(path, name), max_range, out_of_range, path)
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
                if part.metadata.get("poses"):  # what the poses are: a truth, or fused
                    metadata["poses"] = part.metadata["poses"]
    return Recording.from_streams(streams, calibration=calibration, truth=truth, metadata=metadata)


def output_format(path: str | PathLike[str], fmt: str | None = None) -> str:
    """The output name of the format to write ``path`` in (``csv``, ``skeleton``, ``skf``:
    :attr:`Format.output_name`, what ``convert --to`` takes).

    The extension decides; ``fmt`` names it for outputs whose name cannot (``-``, a device,
    a FIFO, a name without one of the extensions), where it defaults to ``csv``. An
    extension that names another format than ``fmt``, or none that skelfuse writes, is an
    :class:`InputError`.
    """
    from .atomic import is_stream

    path = fspath(path)
    if fmt is not None:
        FORMATS.writer(fmt)  # an unknown name: the error lists the valid ones
    ext = os.path.splitext(path)[1].lower()
    named = FORMATS.by_extension(ext)
    if named is not None:
        if fmt is not None and fmt != named.output_name:
            raise InputError(f"the name says {ext} but the format asked for is {fmt}", path)
        return named.output_name
    if fmt is not None:
        return fmt
    if is_stream(path):
        return STREAM_FORMAT
    choices = ", ".join(FORMATS.extensions())
    raise InputError(f"cannot write {ext or 'a file without an extension'}: name the output "
                     f"{choices} (the extension picks the format)", path)


def write(recording: Recording, path: str | PathLike[str], fmt: str | None = None, *,
          compress: bool = False) -> None:
    """Write ``recording`` in the format :func:`output_format` picks (atomically).

    ``csv`` is the per-camera CSV layout, ``skeleton`` the NTU format (one Kinect v2 camera),
    ``skf`` the native recording. ``compress`` deflates a format that can (``skf``); the
    others ignore it.
    """
    path = fspath(path)
    writer = FORMATS.writer(output_format(path, fmt))
    options = {"compress": compress} if "compress" in writer.write_options else {}
    writer.write(recording, path, **options)
