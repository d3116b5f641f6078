"""Biovision Hierarchy (BVH) motion capture files: reader, writer and forward kinematics.

A BVH file has two parts. ``HIERARCHY`` nests ``ROOT``/``JOINT`` blocks, each with an
``OFFSET`` (its origin in the parent's frame, file units), a ``CHANNELS`` line (any subset of
the six channels ``Xposition Yposition Zposition Xrotation Yrotation Zrotation`` in any order)
and ``End Site`` leaves that have an ``OFFSET`` only. ``MOTION`` gives ``Frames: F``,
``Frame Time: dt`` (seconds) and then one line per frame holding every joint's channel values
in hierarchy order.

Conventions, as BVH defines them and as the common exporters (CMU/cgspeed, MotionBuilder,
Blender, the Bandai Namco dataset) write them:

- rotation channels are Euler angles in degrees, applied in the order they are listed:
  ``CHANNELS 3 Zrotation Xrotation Yrotation`` means the joint's local rotation is
  ``R = Rz(z) @ Rx(x) @ Ry(y)`` (intrinsic rotations, the first listed outermost). A joint with
  only some of the rotation channels rotates about those axes only.
- position channels give the joint's translation in its parent's frame and replace the
  ``OFFSET`` along their axis. (The root's offset is usually zero; files that put all six
  channels on every joint, such as Bandai Namco's, repeat the offsets there.)
- globally ``R_j = R_parent @ R_local`` and ``p_j = p_parent + R_parent @ t_j`` where ``t_j``
  is the offset (with position channels applied).

End Sites are kept as extra leaf joints named ``<parent>_End`` with no channels, so every
point of the figure has a position.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from functools import cached_property
from itertools import chain
from os import PathLike, fspath

import numpy as np

from ..errors import InputError

__all__ = [
    "CHANNEL_NAMES",
    "BvhMotion",
    "format_bvh",
    "forward_kinematics",
    "global_transforms",
    "local_transforms",
    "parse_bvh",
    "read_bvh",
    "write_bvh",
]

logger = logging.getLogger(__name__)

#: The six BVH channel names, in their canonical spelling.
CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CHANNEL_KEY = {name.lower(): name for name in CHANNEL_NAMES}
_AXIS = {"X": 0, "Y": 1, "Z": 2}

_FRAMES = re.compile(r"frames\s*:\s*(\S*)\s*$", re.IGNORECASE)
_FRAME_TIME = re.compile(r"frame\s+time\s*:\s*(\S*)\s*$", re.IGNORECASE)


@dataclass(frozen=True, eq=False)
class BvhMotion:
    """A parsed BVH file: the skeleton and its channel values per frame.

    Attributes
    ----------
    joint_names:
        ``(J,)`` names in file (depth-first) order; End Sites are ``"<parent>_End"``.
    parents:
        ``(J,)`` int index of each joint's parent, -1 for a root; parents come first.
    offsets:
        ``(J, 3)`` float64 origin of each joint in its parent's frame, file units.
    channels:
        Per joint, its channel names in file order (``()`` for End Sites), canonical spelling
        from :data:`CHANNEL_NAMES`.
    frame_time:
        Seconds between frames.
    motion:
        ``(F, C)`` float64 channel values, one column per channel in hierarchy order;
        positions in file units, rotations in degrees.
    end_site:
        ``(J,)`` bool, True for the End Site leaves.
    path:
        The file it was read from, if any (used in error messages).
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    frame_time: float
    motion: np.ndarray
    end_site: np.ndarray
    path: str | None = None

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        if self.parents.shape != (n,) or self.offsets.shape != (n, 3):
            raise ValueError(
                f"expected parents ({n},) and offsets ({n}, 3), "
                f"got {self.parents.shape} and {self.offsets.shape}"
            )
        if len(self.channels) != n or self.end_site.shape != (n,):
            raise ValueError(f"expected {n} channel lists and end_site flags")
        if np.any(self.parents >= np.arange(n)):
            raise ValueError("every joint's parent must come before it")
        n_channels = sum(len(c) for c in self.channels)
        if self.motion.ndim != 2 or self.motion.shape[1] != n_channels:
            raise ValueError(f"expected motion (F, {n_channels}), got {self.motion.shape}")

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def n_channels(self) -> int:
        return int(self.motion.shape[1])

    @property
    def frame_rate(self) -> float:
        """Frames per second, ``1 / frame_time``."""
        return 1.0 / self.frame_time

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.n_frames - 1) * self.frame_time

    @cached_property
    def channel_start(self) -> np.ndarray:
        """``(J,)`` int: column of ``motion`` holding each joint's first channel."""
        counts = np.array([len(c) for c in self.channels], dtype=np.intp)
        return np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.intp)

    @cached_property
    def children(self) -> tuple[tuple[int, ...], ...]:
        """Per joint, the indices of its children in file order."""
        out: list[list[int]] = [[] for _ in range(self.n_joints)]
        for joint, parent in enumerate(self.parents):
            if parent >= 0:
                out[parent].append(joint)
        return tuple(tuple(c) for c in out)

    def index(self, name: str) -> int:
        """Index of the joint called ``name`` (exact spelling)."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise InputError(f"no joint {name!r} in the BVH hierarchy", self.path) from None


# ----------------------------------------------------------------------------------------
# Reading


def read_bvh(path: str | PathLike[str]) -> BvhMotion:
    """Read a BVH file; see :func:`parse_bvh`.

    Raises :class:`~skelfuse.errors.InputError` naming the file and line for anything that
    is not a valid BVH file (unreadable, not UTF-8, truncated, bad numbers, ...).
    """
    path = fspath(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except IsADirectoryError:
        raise InputError("is a folder, not a BVH file", path) from None
    except OSError as error:
        raise InputError(f"cannot read: {error.strerror}", path) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = raw.count(b"\n", 0, error.start) + 1
        raise InputError(
            f"not UTF-8 text: byte 0x{raw[error.start]:02x} at offset {error.start}",
            path,
            line=line,
        ) from None
    return parse_bvh(text, path)


def parse_bvh(text: str, path: str | PathLike[str] | None = None) -> BvhMotion:
    """Parse BVH text (the contents of a file).

    Parameters
    ----------
    text:
        The whole file. Line endings may be ``\\n``, ``\\r\\n`` or ``\\r``; keywords are
        case-insensitive; blank lines are ignored.
    path:
        Named in error messages.

    Returns
    -------
    BvhMotion
        ``motion`` is ``(F, C)`` float64 with ``F`` the declared ``Frames:`` count.

    Raises
    ------
    InputError
        Naming the line, for: a missing ``HIERARCHY``/``ROOT``/``MOTION``, unbalanced braces,
        bad ``OFFSET``/``CHANNELS``, a missing or non-positive ``Frames``/``Frame Time``,
        zero frames, a frame line with the wrong number of values, a value that is not a
        finite number, and fewer or more frame lines than declared (a truncated file).
    """
    path = None if path is None else fspath(path)
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    motion_at = _find_motion_line(lines)
    if motion_at is None:
        hierarchy = _HierarchyParser(lines, path, end_line=len(lines))
    else:
        hierarchy = _HierarchyParser(lines[:motion_at], path, end_line=motion_at + 1)
    names, parents, offsets, channels, end_site = hierarchy.parse()
    if motion_at is None:
        raise InputError("no MOTION section (file truncated?)", path, line=len(lines))
    extra = lines[motion_at].split()[1:]
    if extra:
        raise InputError(f"unexpected {extra[0]!r} after MOTION", path, line=motion_at + 1)
    n_channels = sum(len(c) for c in channels)
    if n_channels == 0:
        raise InputError("the hierarchy has no CHANNELS", path, line=motion_at + 1)
    frame_time, motion = _parse_motion(lines, motion_at + 1, channels, names, path)
    return BvhMotion(
        joint_names=tuple(names),
        parents=np.array(parents, dtype=np.intp),
        offsets=np.array(offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(channels),
        frame_time=frame_time,
        motion=motion,
        end_site=np.array(end_site, dtype=bool),
        path=path,
    )


def _find_motion_line(lines: list[str]) -> int | None:
    """0-based index of the line starting with ``MOTION``, None if there is none."""
    for index, line in enumerate(lines):
        head = line.lstrip()[:6]
        if head.upper() == "MOTION":
            tokens = line.split()
            if tokens and tokens[0].upper() == "MOTION":
                return index
    return None


class _HierarchyParser:
    """Token-by-token parse of the HIERARCHY section (no recursion: depth is unbounded)."""

    def __init__(self, lines: list[str], path: str | None, end_line: int) -> None:
        self.path = path
        self.tokens = [(token, number) for number, line in enumerate(lines, 1)
                       for token in line.split()]
        self.pos = 0
        self.last_line = max(end_line, 1)  # named when the hierarchy ends too early

    def error(self, message: str, line: int) -> InputError:
        return InputError(message, self.path, line=line)

    def next(self, expected: str) -> tuple[str, int]:
        if self.pos >= len(self.tokens):
            raise self.error(f"file ends where {expected} was expected (truncated?)",
                             self.last_line)
        token = self.tokens[self.pos]
        self.pos += 1
        return token

    def rest_of_line(self, line: int) -> list[str]:
        out = []
        while self.pos < len(self.tokens) and self.tokens[self.pos][1] == line:
            out.append(self.tokens[self.pos][0])
            self.pos += 1
        return out

    def number(self, what: str) -> float:
        token, line = self.next(what)
        try:
            value = float(token)
        except ValueError:
            raise self.error(f"{what}: expected a number, got {token!r}", line) from None
        if not np.isfinite(value):
            raise self.error(f"{what}: {token!r} is not a finite number", line)
        return value

    def parse(self):
        names: list[str] = []
        parents: list[int] = []
        offsets: list[tuple[float, float, float] | None] = []
        channels: list[tuple[str, ...]] = []
        end_site: list[bool] = []
        opened_at: list[int] = []
        seen: set[str] = set()

        token, line = self.next("HIERARCHY")
        if token.upper() != "HIERARCHY":
            raise self.error(f"expected HIERARCHY, got {token!r} (not a BVH file?)", line)

        def open_block(parent: int, is_end: bool, keyword: str, line: int) -> None:
            words = self.rest_of_line(line)
            brace = bool(words) and words[-1] == "{"
            if brace:
                words = words[:-1]
            if is_end:
                if not words or words[0].lower() != "site":
                    raise self.error("expected 'End Site'", line)
                words = words[1:]
                if words:
                    raise self.error(f"unexpected {words[0]!r} after 'End Site'", line)
                base = f"{names[parent]}_End"
                name, k = base, 2
                while name in seen:
                    name, k = f"{base}{k}", k + 1
            else:
                if not words:
                    raise self.error(f"{keyword} without a name", line)
                name = " ".join(words)
                if name in seen:
                    base, k = name, 2
                    while f"{base}_{k}" in seen:
                        k += 1
                    logger.warning("%s: line %d: duplicate joint name %r renamed %r",
                                   self.path, line, base, f"{base}_{k}")
                    name = f"{base}_{k}"
            if not brace:
                token, brace_line = self.next(f"'{{' opening {name!r}")
                if token != "{":
                    raise self.error(f"expected '{{' after {keyword} {name}, got {token!r}",
                                     brace_line)
            seen.add(name)
            names.append(name)
            parents.append(parent)
            offsets.append(None)
            channels.append(())
            end_site.append(is_end)
            opened_at.append(line)
            stack.append(len(names) - 1)

        stack: list[int] = []
        has_channels: set[int] = set()
        while True:
            if not stack:
                if self.pos >= len(self.tokens):
                    break
                token, line = self.next("ROOT")
                if token.upper() != "ROOT":
                    expected = "ROOT" if not names else "ROOT or MOTION"
                    raise self.error(f"expected {expected}, got {token!r}", line)
                open_block(-1, False, "ROOT", line)
                continue
            current = stack[-1]
            if self.pos >= len(self.tokens):
                raise self.error(
                    f"the hierarchy ends inside {names[current]!r} (opened at line "
                    f"{opened_at[current]}): missing '}}' or truncated file", self.last_line)
            token, line = self.next("'}'")
            key = token.upper()
            if key == "OFFSET":
                if offsets[current] is not None:
                    raise self.error(f"second OFFSET in {names[current]!r}", line)
                what = f"OFFSET of {names[current]!r}"
                offsets[current] = (self.number(what), self.number(what), self.number(what))
            elif key == "CHANNELS":
                if end_site[current]:
                    raise self.error("an End Site has no CHANNELS", line)
                if current in has_channels:
                    raise self.error(f"second CHANNELS in {names[current]!r}", line)
                channels[current] = self.channel_list(names[current])
                has_channels.add(current)
            elif key in ("JOINT", "END"):
                if end_site[current]:
                    raise self.error(f"unexpected {token!r} inside an End Site", line)
                if offsets[current] is None:
                    raise self.error(f"{names[current]!r} has no OFFSET before its children",
                                     line)
                open_block(current, key == "END", token, line)
            elif token == "}":
                if offsets[current] is None:
                    raise self.error(f"{names[current]!r} has no OFFSET", line)
                stack.pop()
            elif token == "{":
                raise self.error("unexpected '{' (unbalanced braces)", line)
            else:
                raise self.error(f"unexpected {token!r} in {names[current]!r}", line)
        if not names:
            raise self.error("no ROOT in the HIERARCHY", self.last_line)
        return names, parents, offsets, channels, end_site

    def channel_list(self, joint: str) -> tuple[str, ...]:
        token, line = self.next(f"the channel count of {joint!r}")
        if not (token.isascii() and token.isdigit()) or int(token) > 6:
            raise self.error(f"CHANNELS of {joint!r}: expected a count 0-6, got {token!r}", line)
        out: list[str] = []
        for _ in range(int(token)):
            name, line = self.next(f"a channel name of {joint!r}")
            canonical = _CHANNEL_KEY.get(name.lower())
            if canonical is None:
                raise self.error(
                    f"CHANNELS of {joint!r}: unknown channel {name!r} "
                    f"(expected one of {', '.join(CHANNEL_NAMES)})", line)
            if canonical in out:
                raise self.error(f"CHANNELS of {joint!r}: {name} twice", line)
            out.append(canonical)
        return tuple(out)


def _header_value(lines: list[str], start: int, pattern: re.Pattern, what: str,
                  path: str | None) -> tuple[str, int]:
    """The value of the next non-blank line, which must match ``pattern``; and its index."""
    index = start
    while index < len(lines) and not lines[index].strip():
        index += 1
    if index >= len(lines):
        raise InputError(f"file ends before the '{what}' line (truncated?)", path,
                         line=len(lines))
    match = pattern.match(lines[index].strip())
    if match is None:
        raise InputError(f"expected '{what} ...', got {lines[index].strip()[:40]!r}", path,
                         line=index + 1)
    return match.group(1), index


def _parse_motion(lines: list[str], start: int, channels: list[tuple[str, ...]],
                  names: list[str], path: str | None) -> tuple[float, np.ndarray]:
    value, index = _header_value(lines, start, _FRAMES, "Frames:", path)
    if not (value.isascii() and value.isdigit()):
        raise InputError(f"Frames: expected a whole number, got {value!r}", path,
                         line=index + 1)
    n_frames = int(value)
    if n_frames == 0:
        raise InputError("the file has no frames (Frames: 0)", path, line=index + 1)
    value, index = _header_value(lines, index + 1, _FRAME_TIME, "Frame Time:", path)
    try:
        frame_time = float(value)
    except ValueError:
        frame_time = float("nan")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise InputError(f"Frame Time: expected a positive number of seconds, got {value!r}",
                         path, line=index + 1)

    first = index + 1
    rows = [line.split() for line in lines[first:]]
    counts = np.fromiter(map(len, rows), dtype=np.intp, count=len(rows))
    filled = np.flatnonzero(counts)
    n_channels = sum(len(c) for c in channels)
    line_of = filled + first + 1  # 1-based line number of each frame
    if len(filled) == 0:
        raise InputError(f"no frame lines after 'Frame Time:' (expected {n_frames})", path,
                         line=len(lines))
    wrong = np.flatnonzero(counts[filled] != n_channels)
    if wrong.size and wrong[0] < n_frames:
        k = int(wrong[0])
        got = int(counts[filled[k]])
        hint = " (truncated?)" if k == len(filled) - 1 and got < n_channels else ""
        raise InputError(
            f"frame {k}: expected {n_channels} values (one per channel), got {got}{hint}",
            path, line=int(line_of[k]))
    if len(filled) < n_frames:
        raise InputError(
            f"'Frames: {n_frames}' but the file holds {len(filled)} frame lines (truncated?)",
            path, line=len(lines))
    if len(filled) > n_frames:
        raise InputError(f"more frame lines than 'Frames: {n_frames}'", path,
                         line=int(line_of[n_frames]))
    tokens = list(chain.from_iterable(rows[i] for i in filled))
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        bad = _first_unparsable(tokens)
        frame, column = divmod(bad, n_channels)
        raise InputError(
            f"frame {frame}: {tokens[bad][:20]!r} is not a number "
            f"({_channel_label(column, channels, names)})",
            path, line=int(line_of[frame])) from None
    values = values.reshape(n_frames, n_channels)
    finite = np.isfinite(values)
    if not finite.all():
        frame, column = (int(i) for i in np.argwhere(~finite)[0])
        raise InputError(
            f"frame {frame}: {tokens[frame * n_channels + column][:20]!r} is not a finite "
            f"number ({_channel_label(column, channels, names)})",
            path, line=int(line_of[frame]))
    return frame_time, values


def _first_unparsable(tokens: list[str]) -> int:
    for index, token in enumerate(tokens):
        try:
            np.float64(token)
        except ValueError:
            return index
    return len(tokens) - 1


def _channel_label(column: int, channels: list[tuple[str, ...]], names: list[str]) -> str:
    for name, joint_channels in zip(names, channels, strict=True):
        if column < len(joint_channels):
            return f"{name} {joint_channels[column]}"
        column -= len(joint_channels)
    return f"column {column}"


# ----------------------------------------------------------------------------------------
# Forward kinematics


def _axis_rotations(axis: str, degrees: np.ndarray) -> np.ndarray:
    """``(F, 3, 3)`` rotation matrices about ``axis`` (``"X"``, ``"Y"``, ``"Z"``)."""
    radians = np.radians(degrees)
    c, s = np.cos(radians), np.sin(radians)
    out = np.zeros(radians.shape + (3, 3))
    i = _AXIS[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    out[:, i, i] = 1.0
    out[:, j, j] = c
    out[:, k, k] = c
    out[:, j, k] = -s
    out[:, k, j] = s
    return out


def local_transforms(motion: BvhMotion, joint: int) -> tuple[np.ndarray, np.ndarray]:
    """One joint's local rotation ``(F, 3, 3)`` and translation ``(F, 3)`` (file units)."""
    n_frames = motion.n_frames
    translation = np.broadcast_to(motion.offsets[joint], (n_frames, 3)).copy()
    rotation = None
    start = motion.channel_start[joint]
    for k, channel in enumerate(motion.channels[joint]):
        values = motion.motion[:, start + k]
        if channel.endswith("position"):
            translation[:, _AXIS[channel[0]]] = values
        else:
            step = _axis_rotations(channel[0], values)
            rotation = step if rotation is None else rotation @ step
    if rotation is None:
        rotation = np.broadcast_to(np.eye(3), (n_frames, 3, 3)).copy()
    return rotation, translation


def global_transforms(motion: BvhMotion) -> tuple[np.ndarray, np.ndarray]:
    """Global rotation and position of every joint in every frame.

    Returns
    -------
    rotations:
        ``(F, J, 3, 3)`` float64: maps a vector in the joint's frame to the file's world frame.
    positions:
        ``(F, J, 3)`` float64 joint origins in the file's world frame and units.
    """
    n_frames, n_joints = motion.n_frames, motion.n_joints
    rotations = np.empty((n_frames, n_joints, 3, 3))
    positions = np.empty((n_frames, n_joints, 3))
    with np.errstate(over="ignore", invalid="ignore"):  # huge values: callers check isfinite
        _chain(motion, rotations, positions)
    return rotations, positions


def _chain(motion: BvhMotion, rotations: np.ndarray, positions: np.ndarray) -> None:
    """Fill ``rotations`` and ``positions`` joint by joint down the hierarchy."""
    for joint in range(motion.n_joints):  # parents come first
        rotation, translation = local_transforms(motion, joint)
        parent = motion.parents[joint]
        if parent < 0:
            rotations[:, joint] = rotation
            positions[:, joint] = translation
        else:
            parent_rotation = rotations[:, parent]
            rotations[:, joint] = parent_rotation @ rotation
            positions[:, joint] = positions[:, parent] + np.einsum(
                "fij,fj->fi", parent_rotation, translation)


def forward_kinematics(motion: BvhMotion) -> np.ndarray:
    """``(F, J, 3)`` float64 global joint positions, in the file's frame and units.

    Includes the End Sites (``<parent>_End``). Vectorised over frames.
    """
    return global_transforms(motion)[1]


# ----------------------------------------------------------------------------------------
# Writing


def _format_number(value: float, decimals: int) -> str:
    text = f"{value:.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def format_bvh(motion: BvhMotion, decimals: int = 6) -> str:
    """The BVH text of ``motion`` (tabs, ``\\n`` line ends, values rounded to ``decimals``)."""
    out = ["HIERARCHY"]
    depth_of: list[int] = []
    open_blocks: list[int] = []

    def close_to(depth: int) -> None:
        while len(open_blocks) > depth:
            open_blocks.pop()
            out.append("\t" * len(open_blocks) + "}")

    for joint in range(motion.n_joints):
        parent = int(motion.parents[joint])
        depth = 0 if parent < 0 else depth_of[parent] + 1
        depth_of.append(depth)
        close_to(depth)
        pad = "\t" * depth
        if motion.end_site[joint]:
            out.append(f"{pad}End Site")
        else:
            out.append(f"{pad}{'ROOT' if parent < 0 else 'JOINT'} {motion.joint_names[joint]}")
        out.append(pad + "{")
        offset = " ".join(_format_number(v, decimals) for v in motion.offsets[joint])
        out.append(f"{pad}\tOFFSET {offset}")
        if not motion.end_site[joint]:
            names = " ".join(motion.channels[joint])
            out.append(f"{pad}\tCHANNELS {len(motion.channels[joint])} {names}".rstrip())
        open_blocks.append(joint)
    close_to(0)
    out.append("MOTION")
    out.append(f"Frames: {motion.n_frames}")
    out.append(f"Frame Time: {_format_number(motion.frame_time, max(decimals, 6))}")
    rounded = np.round(motion.motion, decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    for row in rounded:
        out.append(" ".join(_format_number(v, decimals) for v in row))
    return "\n".join(out) + "\n"


def write_bvh(motion: BvhMotion, path: str | PathLike[str], decimals: int = 6) -> None:
    """Write ``motion`` as a BVH file (see :func:`format_bvh`), atomically."""
    from ..io.atomic import atomic_write_text

    atomic_write_text(fspath(path), format_bvh(motion, decimals))
