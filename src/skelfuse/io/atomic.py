"""Writing outputs without ever losing data: atomic replacement, links, streams, inputs.

:func:`atomic_open` is how every skelfuse writer opens its output:

- A regular file (new or existing) is written to a temporary file in the same folder, flushed
  to disk, and renamed over the target, so a crash, a full disk or Ctrl-C never leaves a
  half-written output or destroys an old one. An existing target keeps its permissions (and,
  where the process may set it, its owner); a target the user cannot write is refused.
- A symbolic link is followed: its target is replaced atomically and the link stays a link.
- ``-`` is standard output, and a FIFO, a device or a process's file (``/dev/stdout``,
  ``/proc/self/fd/1``) is streamed to directly: such files cannot be replaced, only written.
- Problems are :class:`~skelfuse.errors.InputError` (or ``OSError``) naming the path the user
  gave, never a temporary file.

:func:`refuse_inputs` is the other half: an output that is one of the command's inputs (the
same file on disk, through any path, symbolic or hard link) is refused before any work.
"""

from __future__ import annotations

import contextlib
import io
import os
import stat
import sys
import tempfile
from collections.abc import Iterable, Iterator
from os import PathLike, fspath
from typing import IO

from ..errors import InputError

__all__ = ["STDOUT", "atomic_open", "atomic_path", "atomic_write_bytes", "atomic_write_text",
           "is_stream", "output_folder", "refuse_inputs"]

#: The output name that means standard output.
STDOUT = "-"


def is_stream(path: str | PathLike[str]) -> bool:
    """True when ``path`` is written as a stream rather than replaced: ``-``, a path in
    ``/dev`` or ``/proc`` (``/dev/stdout`` is a link into ``/proc/self/fd``, whatever it
    points at), or an existing FIFO, character or block device or socket."""
    path = fspath(path)
    if path == STDOUT or os.path.abspath(path).startswith(("/dev/", "/proc/")):
        return True
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not stat.S_ISREG(mode) and not stat.S_ISDIR(mode)


def _writable_target(path: str) -> str:
    """The regular file to replace for output ``path`` (a link's target), checked."""
    real = os.path.realpath(path)
    folder = os.path.dirname(real) or "."
    if os.path.isdir(real):
        raise InputError("is a folder: give a file name for the output", path)
    if not os.path.isdir(folder):
        raise InputError(f"cannot write: folder {os.path.dirname(path) or '.'!r} does not exist",
                         path)
    try:
        info = os.stat(real)
    except FileNotFoundError:
        info = None
    if info is not None and (not os.access(real, os.W_OK) or not info.st_mode & 0o222):
        # renaming over it would work (the folder is writable), but the file says no
        raise InputError("cannot write: the file is read-only (change its permissions or "
                         "choose another output)", path)
    return real


@contextlib.contextmanager
def _stream(path: str, mode: str, kwargs: dict) -> Iterator[IO]:
    """Write straight into ``-`` (standard output) or a FIFO or device."""
    if path == STDOUT:
        sys.stdout.flush()
        if "b" in mode:
            yield sys.stdout.buffer
            sys.stdout.buffer.flush()
            return
        text = io.TextIOWrapper(sys.stdout.buffer, **{"encoding": "utf-8", **kwargs})
        try:
            yield text
            text.flush()
        finally:
            text.detach()  # standard output stays open
        return
    try:
        f = open(path, mode, **kwargs)  # noqa: SIM115 - closed below, after the body
    except OSError as error:
        raise InputError(f"cannot write: {error.strerror}", path) from None
    with f:
        yield f


@contextlib.contextmanager
def atomic_open(path: str | PathLike[str], mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open output ``path`` for writing; on a clean exit it holds exactly what was written.

    ``mode`` is ``"w"`` or ``"wb"``; ``kwargs`` go to :func:`open` (encoding, newline).
    Regular files and links to them are replaced atomically; ``-``, FIFOs and devices are
    streamed to (see the module docstring). On any exception, including ``KeyboardInterrupt``
    and the CLI's SIGTERM, the temporary file is removed and an old target stays as it was.
    """
    path = fspath(path)
    if is_stream(path):
        with _stream(path, mode, kwargs) as f:
            yield f
        return
    with atomic_path(path, sync=False) as tmp, open(tmp, mode, **kwargs) as f:
        yield f
        f.flush()
        os.fsync(f.fileno())


@contextlib.contextmanager
def atomic_path(path: str | PathLike[str], suffix: str = ".tmp", *,
                sync: bool = True) -> Iterator[str]:
    """A temporary file's name beside output ``path``, for a writer that takes a name
    rather than a file (ezc3d): on a clean exit the file written there replaces ``path``
    atomically (flushed to disk first unless ``sync`` is False), with ``path``'s
    permissions; on any exception it is removed and an old target stays as it was. The
    name ends in ``suffix`` (a writer may choose its format by it). ``-``, FIFOs and
    devices cannot be replaced: an :class:`~skelfuse.errors.InputError`."""
    path = fspath(path)
    if is_stream(path):
        raise InputError("cannot stream this format: give a file name", path)
    real = _writable_target(path)
    folder = os.path.dirname(real) or "."
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(real)}.", suffix=suffix,
                                   dir=folder)
    except OSError as error:
        raise InputError(f"cannot write into its folder: {error.strerror}", path) from None
    os.close(fd)
    try:
        _copy_permissions(real, tmp)
        yield tmp
        if sync:
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        os.replace(tmp, real)
    except OSError as error:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if error.filename in (None, tmp, real):
            # a full disk or a vanished folder: name the user's output, not the temporary
            raise OSError(error.errno, error.strerror, path) from None
        raise
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _copy_permissions(target: str, tmp: str) -> None:
    """Give ``tmp`` the permissions ``target`` has, or a new file's (``mkstemp`` makes
    its files private)."""
    try:
        info = os.stat(target)
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        return
    os.chmod(tmp, stat.S_IMODE(info.st_mode))
    if hasattr(os, "chown"):
        with contextlib.suppress(OSError):  # only root may give a file away
            os.chown(tmp, info.st_uid, info.st_gid)


def atomic_write_bytes(path: str | PathLike[str], data: bytes) -> None:
    with atomic_open(path, "wb") as f:
        f.write(data)


def atomic_write_text(path: str | PathLike[str], text: str) -> None:
    with atomic_open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(text)


def refuse_inputs(output: str | PathLike[str] | None, inputs: Iterable[str | PathLike[str]
                                                                        | None]) -> None:
    """Raise :class:`InputError` when ``output`` is the same file as one of ``inputs``.

    Paths are compared as files on disk (device and inode), so another spelling, a symbolic
    link or a hard link to an input is caught too. ``NAME=PATH`` inputs are compared by PATH.
    Inputs or outputs that do not exist yet cannot collide and are passed over.
    """
    if output is None or fspath(output) == STDOUT:
        return
    output = fspath(output)
    try:
        out = os.stat(output)
    except OSError:
        return
    from . import parse_input

    for spec in inputs:
        if spec is None:
            continue
        path = parse_input(fspath(spec))[1]
        try:
            info = os.stat(path)
        except OSError:
            continue
        if (info.st_dev, info.st_ino) == (out.st_dev, out.st_ino):
            raise InputError(f"is also an input ({fspath(spec)}): writing it would destroy "
                             "that input; choose another output", output)


def output_folder(path: str | PathLike[str], command: str) -> str:
    """Check that folder ``path`` may be written by ``command`` (its parent exists; it is not
    a file) and return its parent. No command creates missing parent folders."""
    path = fspath(path)
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise InputError(f"cannot write: folder {os.path.dirname(path) or '.'!r} does not "
                         "exist", path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise InputError(f"is a file; {command} writes a folder", path)
    return parent
