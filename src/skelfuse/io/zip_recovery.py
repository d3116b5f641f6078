"""Reading a ZIP whose central directory is missing: members found by their local headers.

A ZIP names its members in the central directory at its end, so a file cut short (a process
killed while writing it) has none, and :mod:`zipfile` refuses it. Every member is also
preceded by a *local file header* (signature ``PK\\x03\\x04``, the name, the CRC-32 and both
sizes), so a file whose members are stored (not deflated) with their sizes in that header
can be read by walking from header to header, as ``zip -FF`` does. skelfuse's live journal
(:mod:`skelfuse.io.live_file`) is written that way.

:func:`recover` walks the file and stops at the first header that is not whole, or whose
member's bytes run past the end of the file; what it found is a :class:`RecoveredArchive`,
which answers the few :class:`zipfile.ZipFile` calls the native reader makes (``getinfo``,
``infolist``, ``read``). A member's CRC is checked when it is read.
"""

from __future__ import annotations

import os
import struct
import zipfile
import zlib

__all__ = ["RecoveredArchive", "recover"]

_LOCAL = b"PK\x03\x04"
_LOCAL_SIZE = 30
#: General-purpose flag bit 3: sizes and CRC follow the data (unknown when the header was
#: written), so the header alone cannot say where the member ends.
_DATA_DESCRIPTOR = 0x08
_ZIP64_EXTRA = 0x0001
#: Members a recovered archive may list: far more than a live session writes.
_MAX_MEMBERS = 10_000_000


class _Member(zipfile.ZipInfo):
    """A member's entry, with where its bytes start (``data_offset``)."""

    __slots__ = ("data_offset",)


class RecoveredArchive:
    """The members of a ZIP found by walking its local headers (see :func:`recover`).

    Attributes
    ----------
    path:
        The file.
    tail:
        Bytes after the last whole member (a member cut short, or garbage).
    """

    def __init__(self, path: str, members: list[zipfile.ZipInfo], tail: int) -> None:
        self.path = path
        self._members = members
        self._by_name = {info.filename: info for info in members}
        self.tail = tail

    def __enter__(self) -> RecoveredArchive:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Nothing to release: every read opens the file afresh."""

    def infolist(self) -> list[zipfile.ZipInfo]:
        return list(self._members)

    def namelist(self) -> list[str]:
        return [info.filename for info in self._members]

    def getinfo(self, name: str) -> zipfile.ZipInfo:
        """The member's entry (``KeyError`` when absent, as :class:`zipfile.ZipFile`)."""
        return self._by_name[name]

    def read(self, name: str) -> bytes:
        """The member's bytes, CRC checked (:class:`zipfile.BadZipFile` when it fails)."""
        info = self.getinfo(name)
        with open(self.path, "rb") as f:
            f.seek(info.data_offset)
            data = f.read(info.file_size)
        if len(data) != info.file_size:
            raise zipfile.BadZipFile(f"{name} is truncated")
        if zlib.crc32(data) != info.CRC:
            raise zipfile.BadZipFile(f"{name} fails its CRC check")
        return data


def recover(path: str) -> RecoveredArchive | None:
    """The whole stored members at the start of ``path``, or None when its first bytes are
    not a local header (not a ZIP, or one that cannot be walked).

    A member that is deflated, has its sizes after its data (flag bit 3), or runs past the
    end of the file ends the walk: it and what follows count as the ``tail``.
    """
    size = os.path.getsize(path)
    members: list[zipfile.ZipInfo] = []
    offset = 0
    with open(path, "rb") as f:
        while offset + _LOCAL_SIZE <= size and len(members) < _MAX_MEMBERS:
            f.seek(offset)
            info = _member(f, offset, size)
            if info is None:
                break
            members.append(info)
            offset = info.data_offset + info.file_size
    if not members:
        return None
    return RecoveredArchive(path, members, size - offset)


def _member(f, offset: int, size: int) -> zipfile.ZipInfo | None:
    """The member whose local header is at ``offset`` (``f`` positioned there), or None
    when that is not a whole stored member."""
    head = f.read(_LOCAL_SIZE)
    if len(head) != _LOCAL_SIZE or head[:4] != _LOCAL:
        return None
    (_version, flags, method, _time, _date, crc, compressed, uncompressed, name_length,
     extra_length) = struct.unpack("<HHHHHIIIHH", head[4:])
    if flags & _DATA_DESCRIPTOR or method != zipfile.ZIP_STORED:
        return None
    name = f.read(name_length)
    extra = f.read(extra_length)
    if len(name) != name_length or len(extra) != extra_length:
        return None
    if 0xFFFFFFFF in (compressed, uncompressed):
        sizes = _zip64_sizes(extra)
        if sizes is None:
            return None
        uncompressed, compressed = sizes
    data_offset = offset + _LOCAL_SIZE + name_length + extra_length
    if compressed != uncompressed or data_offset + uncompressed > size:
        return None
    try:
        filename = name.decode("utf-8")
    except UnicodeDecodeError:
        return None
    info = _Member(filename)
    info.compress_type = zipfile.ZIP_STORED
    info.CRC, info.file_size, info.compress_size = crc, uncompressed, compressed
    info.header_offset = offset
    info.data_offset = data_offset
    return info


def _zip64_sizes(extra: bytes) -> tuple[int, int] | None:
    """``(uncompressed, compressed)`` from a local header's ZIP64 extra field."""
    at = 0
    while at + 4 <= len(extra):
        kind, length = struct.unpack("<HH", extra[at:at + 4])
        if kind == _ZIP64_EXTRA and length >= 16:
            return struct.unpack("<QQ", extra[at + 4:at + 20])
        at += 4 + length
    return None
