"""Text and JSON helpers shared by the readers: whole-file reads with clear errors."""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["first_unparsable", "int64", "int64_column", "json_top_level_keys", "load_json",
           "read_text"]


def read_text(path: str) -> str:
    """The whole file as text (UTF-8, an optional byte-order mark dropped).

    Raises :class:`InputError` for an unreadable or empty file and for bytes that are not
    UTF-8 (naming the line of the first bad byte).
    """
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except IsADirectoryError:
        raise InputError("is a folder, not a recording", path) from None
    except OSError as error:
        raise InputError(f"cannot read: {error.strerror}", path) from None
    bom = 3 if raw.startswith(b"\xef\xbb\xbf") else 0
    try:
        text = raw[bom:].decode("utf-8")
    except UnicodeDecodeError as error:
        start = error.start + bom
        line = raw.count(b"\n", 0, start) + 1
        raise InputError(
            f"not UTF-8 text: byte 0x{raw[start]:02x} at offset {start}",
            path,
            line=line,
        ) from None
    if not text.strip():
        raise InputError("empty file", path)
    return text


def load_json(path: str) -> Any:
    """Parse the file as JSON; a syntax error (a truncated file) names its line.

    ``NaN`` and ``Infinity`` literals parse to non-finite floats, which the readers reject
    where they check numbers.
    """
    text = read_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        raise InputError(
            f"not valid JSON (truncated?): {error.msg} at column {error.colno}",
            path,
            line=error.lineno,
        ) from None
    except RecursionError:
        raise InputError("not valid JSON: nested too deeply", path) from None
    except ValueError as error:  # an integer of thousands of digits
        raise InputError(f"not usable JSON: {error}", path) from None


_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_JSON_COLON = re.compile(rb"\s*:")


def json_top_level_keys(head: bytes) -> set[str] | None:
    """Keys of the top-level JSON object seen in the first bytes of a file.

    Returns ``None`` when ``head`` does not start (after whitespace and a byte-order mark)
    with ``{``. Works on a truncated head: it reports the keys met so far. Never raises.
    """
    data = head.removeprefix(b"\xef\xbb\xbf").lstrip()
    if not data.startswith(b"{"):
        return None
    keys: set[str] = set()
    depth = 0
    pos = 0
    end = len(data)
    while pos < end:
        char = data[pos : pos + 1]
        if char == b'"':
            match = _JSON_STRING.match(data, pos)
            if match is None:  # the head ends inside a string
                break
            pos = match.end()
            if depth == 1 and _JSON_COLON.match(data, pos):
                keys.add(match.group()[1:-1].decode("utf-8", "replace"))
            continue
        if char in (b"{", b"["):
            depth += 1
        elif char in (b"}", b"]"):
            depth -= 1
        pos += 1
    return keys


def first_unparsable(tokens: Sequence[str], convert: Callable[[str], Any]) -> int:
    """Index of the first token ``convert`` refuses (after a bulk conversion failed)."""
    for index, token in enumerate(tokens):
        try:
            convert(token)
        except (ValueError, OverflowError):
            return index
    return len(tokens) - 1


def int64(text: str) -> int:
    """An integer in int64 range from text; ValueError or OverflowError otherwise."""
    value = int(text)
    if not -(2**63) <= value < 2**63:
        raise OverflowError(f"{value} is out of the int64 range")
    return value


def int64_column(values: Sequence[str]) -> np.ndarray:
    """``(N,)`` int64 from integer texts; ValueError or OverflowError on a bad one.

    numpy parses each text with Python's ``int`` (the same texts are integers) and refuses
    values beyond int64 with OverflowError, in one call."""
    return np.array(values, dtype=np.int64)
