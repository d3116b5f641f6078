"""Open Sound Control 1.0 encoding, as much of it as VMC needs, with :mod:`struct`.

An OSC message is its address, its type tags (``,sfi``…) and its arguments, each string
NUL-terminated and padded to a multiple of four bytes, numbers big-endian 32-bit. A bundle
is ``#bundle``, a 64-bit time tag (1: at once) and size-prefixed elements. python-osc
builds the same bytes (the tests hold them equal) at about 30 times the cost; a VMC frame
is twenty-odd messages, thirty times a second, per person.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable

__all__ = ["BUNDLE_LIMIT", "bundles", "message", "padded"]

#: Largest bundle, bytes: a UDP datagram that fits one Ethernet frame (1500-byte MTU less
#: 20 of IPv4 and 8 of UDP header), so no datagram is ever split into IP fragments.
BUNDLE_LIMIT = 1472

_BUNDLE_HEAD = b"#bundle\x00" + struct.pack(">Q", 1)  # time tag 1: "immediately"


def padded(text: str) -> bytes:
    """An OSC string: UTF-8, NUL-terminated, padded with NULs to a multiple of 4 bytes."""
    raw = text.encode("utf-8")
    return raw + b"\x00" * (4 - len(raw) % 4)


def message(address: str, *args: str | float | int) -> bytes:
    """One OSC message; ``str`` goes as ``s``, ``int`` as ``i``, ``float`` as ``f``."""
    tags, data = [","], []
    for arg in args:
        if isinstance(arg, str):
            tags.append("s")
            data.append(padded(arg))
        elif isinstance(arg, bool | int):
            tags.append("i")
            data.append(struct.pack(">i", int(arg)))
        elif isinstance(arg, float):
            tags.append("f")
            data.append(struct.pack(">f", arg))
        else:
            raise TypeError(f"OSC argument {arg!r}: expected str, int or float")
    return padded(address) + padded("".join(tags)) + b"".join(data)


def bundles(messages: Iterable[bytes], limit: int = BUNDLE_LIMIT) -> list[bytes]:
    """The messages, in order, in as few bundles of at most ``limit`` bytes as they fit
    (a message too big for any bundle is a ``ValueError``)."""
    out: list[bytes] = []
    parts: list[bytes] = [_BUNDLE_HEAD]
    size = len(_BUNDLE_HEAD)
    for data in messages:
        element = len(data) + 4
        if len(_BUNDLE_HEAD) + element > limit:
            raise ValueError(f"an OSC message of {len(data)} bytes fits no bundle of {limit}")
        if size + element > limit:
            out.append(b"".join(parts))
            parts, size = [_BUNDLE_HEAD], len(_BUNDLE_HEAD)
        parts.append(struct.pack(">i", len(data)))
        parts.append(data)
        size += element
    if len(parts) > 1:
        out.append(b"".join(parts))
    return out

