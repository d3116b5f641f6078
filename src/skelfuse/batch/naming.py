"""Which files of a dataset folder make which take of which rig: naming schemes.

A dataset names its files by what they hold. A scheme reads three things from a file's path
(relative to the folder, ``/``-separated): the **rig** (cameras that stood still, so one
calibration serves all its takes), the **take** (one performance, seen by several cameras at
once) and the **camera**. Built in:

``ntu``
    NTU RGB+D (60 and 120): ``SsssCcccPpppRrrrAaaa.skeleton``. The camera is ``Cccc``; the
    setup ``Ssss`` is the rig (its cameras' heights and distances were fixed); files that share
    S, P, R and A are one take, named ``SsssPpppRrrrAaaa``.
``nwucla``
    Northwestern-UCLA Multiview Action3D: ``a<action>_s<subject>_e<episode>_v<view>.json``.
    The view is the camera, ``a.._s.._e..`` the take, and a subject's episodes share a rig
    (``s..``).

Both match any extension a reader knows (a dataset converted to CSV keeps its names). A
user pattern says the same with fields, as in ``{rig}/{take}_{camera}.json``: ``{rig}``,
``{take}`` and ``{camera}`` each stand for part of one path component (no ``/``), ``*``
for anything within one component, and everything else is literal. A field takes as much
as it can, so ``{take}_{camera}`` splits ``a01_s01_e00_v01`` at its last ``_``. A pattern
without ``{rig}`` puts every take in one rig, ``rig``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import PurePosixPath

from ..errors import InputError

__all__ = ["SCHEMES", "Plan", "Rig", "Scheme", "Take", "discover", "pattern_scheme"]

#: Extensions a reader knows (a file with another extension never belongs to a take).
READABLE = (".skeleton", ".json", ".csv", ".skf")


@dataclass(frozen=True)
class Take:
    """One take: ``cameras`` maps a camera's name to its file (absolute path)."""

    rig: str
    name: str
    cameras: dict[str, str]

    @property
    def key(self) -> str:
        """``rig/take``: unique over a batch, and where its outputs go under OUT_DIR."""
        return f"{self.rig}/{self.name}"

    def inputs(self) -> list[str]:
        """The take as ``fuse`` inputs: ``CAMERA=PATH``, cameras in name order."""
        return [f"{camera}={path}" for camera, path in sorted(self.cameras.items())]


@dataclass
class Rig:
    """A rig's takes, in name order."""

    name: str
    takes: list[Take] = field(default_factory=list)

    @property
    def cameras(self) -> list[str]:
        """Every camera seen in any take, in name order."""
        return sorted({camera for take in self.takes for camera in take.cameras})


@dataclass
class Plan:
    """What :func:`discover` found in a folder.

    Attributes
    ----------
    root:
        The folder (absolute).
    scheme:
        The scheme's name (``ntu``, ``nwucla``, or the pattern).
    rigs:
        Rigs by name, in name order, each with its takes.
    ignored:
        Files the scheme does not name (relative paths), in order.
    problems:
        ``(take key, message)`` for takes that cannot be fused as named (two files for one
        camera): they are reported as failed, never silently dropped.
    """

    root: str
    scheme: str
    rigs: dict[str, Rig]
    ignored: list[str] = field(default_factory=list)
    problems: list[tuple[str, str]] = field(default_factory=list)

    @property
    def takes(self) -> list[Take]:
        return [take for rig in self.rigs.values() for take in rig.takes]

    @property
    def files(self) -> int:
        return sum(len(take.cameras) for take in self.takes)


@dataclass(frozen=True)
class Scheme:
    """A naming scheme: ``regex`` matches a relative path and names the groups ``rig``,
    ``take`` and ``camera`` (``rig`` optional); ``take_name`` builds a take's name from the
    match (default: the ``take`` group)."""

    name: str
    regex: re.Pattern
    take_name: object = None  # Callable[[re.Match], str] | None

    def parse(self, relative: str) -> tuple[str, str, str] | None:
        """``(rig, take, camera)`` of a relative path, or None when it is not named so."""
        match = self.regex.fullmatch(relative)
        if match is None:
            return None
        groups = match.groupdict()
        take = self.take_name(match) if self.take_name is not None else groups["take"]
        return groups.get("rig") or "rig", take, groups["camera"]


_EXTENSIONS = "(?:" + "|".join(re.escape(ext) for ext in READABLE) + ")"

SCHEMES: dict[str, Scheme] = {
    "ntu": Scheme(
        "ntu",
        re.compile(r"(?:.*/)?(?P<rig>S\d{3})(?P<camera>C\d{3})(?P<rest>P\d{3}R\d{3}A\d{3})"
                   + _EXTENSIONS, re.IGNORECASE),
        lambda m: m["rig"] + m["rest"]),
    "nwucla": Scheme(
        "nwucla",
        re.compile(r"(?:.*/)?(?P<take>a\d+_(?P<rig>s\d+)_e\d+)_(?P<camera>v\d+)" + _EXTENSIONS,
                   re.IGNORECASE)),
}

_FIELD = re.compile(r"\{(rig|take|camera)\}|\*")


def pattern_scheme(pattern: str) -> Scheme:
    """The scheme of a user pattern such as ``{rig}/{take}_{camera}.json`` (see the module
    docstring); a pattern without ``{take}`` and ``{camera}`` is an :class:`InputError`."""
    parts, seen, at = [], set(), 0
    for match in _FIELD.finditer(pattern):
        parts.append(re.escape(pattern[at:match.start()]))
        name = match.group(1)
        if name is None:
            parts.append("[^/]*")
        elif name in seen:
            raise InputError(f"--pattern {pattern!r} names {{{name}}} twice")
        else:
            seen.add(name)
            parts.append(f"(?P<{name}>[^/]+)")
        at = match.end()
    parts.append(re.escape(pattern[at:]))
    stray = re.search(r"\{[^}]*\}", re.sub(_FIELD, "", pattern))
    if stray:
        raise InputError(f"--pattern {pattern!r}: unknown field {stray.group()} (fields are "
                         "{rig}, {take} and {camera})")
    missing = [name for name in ("take", "camera") if name not in seen]
    if missing:
        raise InputError(f"--pattern {pattern!r} has no {{{missing[0]}}}: a pattern names "
                         "the {take} and the {camera} of each file (and may name its {rig}), "
                         "as in '{rig}/{take}_{camera}.json'")
    return Scheme(pattern, re.compile("".join(parts)))


def _files(root: str) -> Iterable[str]:
    """Every file under ``root`` as a relative ``/`` path, in a stable order; hidden files
    and folders (a batch's own temporary files among them) are left out."""
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        relative = os.path.relpath(folder, root)
        for name in sorted(files):
            if not name.startswith("."):
                yield name if relative == "." else str(PurePosixPath(*relative.split(os.sep),
                                                                      name))


def discover(root: str | os.PathLike[str], scheme: str | None = None,
             pattern: str | None = None, *, exclude: str | None = None) -> Plan:
    """The takes in folder ``root``, named by ``scheme`` (``ntu``, ``nwucla``) or
    ``pattern``; with neither, whichever built-in scheme names the most files.

    ``exclude`` is a folder whose contents are never inputs (the batch's own output folder,
    when it lies inside ``root``). A folder with no file the scheme names is an
    :class:`InputError`.
    """
    root = os.path.abspath(os.fspath(root))
    if not os.path.isdir(root):
        what = "does not exist" if not os.path.exists(root) else "is not a folder"
        raise InputError(f"{what}: skelfuse batch reads a folder of recordings", root)
    excluded = None if exclude is None else os.path.abspath(exclude)
    files = [f for f in _files(root)
             if excluded is None or not os.path.join(root, f).startswith(excluded + os.sep)]
    if pattern is not None:
        chosen = pattern_scheme(pattern)
    elif scheme is not None:
        if scheme not in SCHEMES:
            raise InputError(f"unknown scheme {scheme!r} (expected {', '.join(SCHEMES)}, or "
                             "--pattern)")
        chosen = SCHEMES[scheme]
    else:
        counts = {name: sum(s.parse(f) is not None for f in files)
                  for name, s in SCHEMES.items()}
        best = max(counts, key=counts.get)
        if not counts[best]:
            raise InputError(f"no file here is named as NTU RGB+D (SsssCcccPpppRrrrAaaa) or "
                             f"Northwestern-UCLA (a.._s.._e.._v..) takes ({len(files)} files "
                             "looked at): give --pattern, such as '{rig}/{take}_{camera}.csv'",
                             root)
        chosen = SCHEMES[best]
    rigs: dict[str, dict[str, dict[str, str]]] = {}
    ignored, problems = [], []
    for relative in files:
        parsed = chosen.parse(relative)
        if parsed is None or not relative.lower().endswith(READABLE):
            ignored.append(relative)
            continue
        rig, take, camera = parsed
        cameras = rigs.setdefault(rig, {}).setdefault(take, {})
        if camera in cameras:
            first = os.path.relpath(cameras[camera], root)
            problems.append((f"{rig}/{take}",
                             f"camera {camera} has two files: {first} and {relative}"))
            continue
        cameras[camera] = os.path.join(root, *relative.split("/"))
    if not rigs:
        raise InputError(f"no file here is named as the {chosen.name} scheme expects "
                         f"({len(files)} files looked at)", root)
    plan = Plan(root, chosen.name, {}, ignored, problems)
    failed = {key for key, _ in problems}
    for rig in sorted(rigs):
        takes = [Take(rig, name, dict(sorted(cameras.items())))
                 for name, cameras in sorted(rigs[rig].items())
                 if f"{rig}/{name}" not in failed]
        plan.rigs[rig] = Rig(rig, takes)
    return plan
