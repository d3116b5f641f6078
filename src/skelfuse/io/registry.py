"""The format registry: every file format skelfuse reads or writes, one entry each.

A :class:`Format` says how to recognise a file (``sniff``), read it whole (``read``), read a
long one a range of frames at a time (``index``, optional) and write a recording in it
(``write``, optional). :data:`FORMATS` holds them in the order they are sniffed: the first
whose ``sniff`` says yes reads the file. Adding a format is one call::

    register_format(Format("trc", "OpenSim TRC markers", (".trc",), sniff=trc_sniff,
                           read=trc_read, write=trc_write))

after which every command that reads inputs (``fuse``, ``calibrate``, ``info``,
``convert``) reads it, ``skelfuse info`` shows its title and, since it writes,
``convert -o OUT.trc`` writes it. The built-in formats' modules are imported only when a file
needs them, so ``import skelfuse.io`` stays light.

:class:`Registry` is the part every registry shares (the sinks' too): entries by name in
registration order, an unknown name an :class:`~skelfuse.errors.InputError` that lists the
valid ones, and lookup by extension.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar

from ..errors import InputError
from ..model.recording import Recording

__all__ = ["FORMATS", "STREAM_FORMAT", "Format", "FormatRegistry", "Registry", "format_title",
           "get_format", "one_of", "register_format", "unregister_format"]

#: The output name :func:`~skelfuse.io.output_format` gives an output whose name cannot say
#: (``-``, a FIFO, a device).
STREAM_FORMAT = "csv"


def one_of(names: list[str]) -> str:
    """``"a, b or c"``: the choices of an error message."""
    names = list(names)
    if len(names) < 2:
        return "".join(names)
    return f"{', '.join(names[:-1])} or {names[-1]}"


class _Entry(Protocol):
    @property
    def name(self) -> str: ...

    @property
    def extensions(self) -> tuple[str, ...]: ...


E = TypeVar("E", bound=_Entry)


class Registry(Mapping[str, E], Generic[E]):
    """Entries (anything with a ``name`` and ``extensions``) by name, in registration order.

    A read-only mapping (``registry[name]`` raises ``KeyError`` as a dict does;
    :meth:`lookup` raises the user-facing :class:`InputError`), changed only through
    :meth:`register` and :meth:`unregister`. ``what`` names the entries in messages
    (``"format"``, ``"sink"``).
    """

    def __init__(self, what: str) -> None:
        self.what = what
        self._entries: dict[str, E] = {}

    def __getitem__(self, name: str) -> E:
        return self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} of {self.what}s: {', '.join(self._entries)}>"

    def lookup(self, name: str) -> E:
        """The entry called ``name``; an unknown name is an :class:`InputError` listing the
        valid ones."""
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise InputError(f"unknown {self.what} {name!r} (expected "
                             f"{one_of(list(self._entries))})") from None

    def claims(self, entry: E) -> bool:
        """Whether ``entry``'s extensions pick it in :meth:`by_extension` (all do here)."""
        return True

    def by_extension(self, extension: str) -> E | None:
        """The entry an output named ``*extension`` (with the dot, any case) goes to, if any."""
        extension = extension.lower()
        for entry in self._entries.values():
            if self.claims(entry) and extension in entry.extensions:
                return entry
        return None

    def extensions(self) -> list[str]:
        """Every extension that picks an entry, sorted (for messages)."""
        return sorted(ext for entry in self._entries.values() if self.claims(entry)
                      for ext in entry.extensions)

    def register(self, entry: E, *, before: str | None = None) -> E:
        """Add ``entry`` last, or just before the entry called ``before``; returns it.

        A name already taken, or an extension another entry already claims, is a
        ``ValueError``: two entries would answer for the same files.
        """
        if entry.name in self._entries:
            raise ValueError(f"a {self.what} called {entry.name!r} is already registered")
        for ext in entry.extensions:
            if not ext.startswith(".") or ext != ext.lower():
                raise ValueError(f"{self.what} {entry.name!r}: extensions are lower case with "
                                 f"the dot ('.csv'), got {ext!r}")
        if self.claims(entry):
            taken = [ext for ext in entry.extensions if self.by_extension(ext) is not None]
            if taken:
                owner = self.by_extension(taken[0]).name
                raise ValueError(f"{self.what} {entry.name!r}: {taken[0]} already goes to "
                                 f"{owner!r}")
        if before is None:
            self._entries[entry.name] = entry
            return entry
        self.lookup(before)
        entries = {}
        for name, old in self._entries.items():
            if name == before:
                entries[entry.name] = entry
            entries[name] = old
        self._entries = entries
        return entry

    def unregister(self, name: str) -> E:
        """Remove the entry called ``name`` and return it (unknown: :class:`InputError`)."""
        entry = self.lookup(name)
        del self._entries[name]
        return entry


@dataclass(frozen=True)
class Format:
    """One file format: how to recognise, read, index and write it.

    Attributes
    ----------
    name:
        What messages, ``skelfuse info --json`` and a stream's ``source_format`` call it
        (``"azure-csv"``).
    title:
        What ``skelfuse info`` calls it (``"Azure Kinect CSV"``).
    extensions:
        How its files are usually named, lower case with the dot (``(".csv",)``). For a
        format that writes, an output ending in one of them is written in it, and the first
        without its dot is its :attr:`output_name`; a format that only reads lists them for
        the reader's information (content, not the name, decides what a file is).
    sniff:
        ``sniff(head, path) -> bool``: does a file whose first bytes (4,096 at most) are
        ``head`` look like this format? Never raises; may look at ``path``'s extension when
        the content is ambiguous.
    read:
        ``read(path, name) -> list[CameraStream] | Recording``: the whole file, positions in
        metres in each camera's frame; ``name`` renames the camera of a one-camera file
        (None: the file's stem). Bad content is an :class:`InputError` naming ``path``.
    index:
        Optional, for long files: ``index(path, name, *, max_range, out_of_range) ->
        list[StreamSource] | RecordingSource`` checks every value once and reads frames
        back a range at a time (:mod:`skelfuse.io.source`).
    write:
        Optional: ``write(recording, path, **options)`` writes a
        :class:`~skelfuse.model.recording.Recording` to ``path`` atomically
        (:func:`~skelfuse.io.atomic.atomic_open`); a recording the format cannot hold is an
        :class:`InputError` naming ``path``.
    write_options:
        The keyword options ``write`` takes (``("compress", "created")`` for ``.skf``).
    """

    name: str
    title: str
    extensions: tuple[str, ...]
    sniff: Callable[[bytes, str], bool]
    read: Callable[[str, str | None], Any]
    index: Callable[..., Any] | None = None
    write: Callable[..., None] | None = None
    write_options: tuple[str, ...] = ()

    @property
    def output_name(self) -> str | None:
        """The name ``convert --to`` and :func:`~skelfuse.io.output_format` use for it
        (its first extension without the dot: ``skf``); None when it does not write."""
        if self.write is None or not self.extensions:
            return None
        return self.extensions[0][1:]


class FormatRegistry(Registry[Format]):
    """The formats, in sniffing order; only formats that write claim output extensions."""

    def claims(self, entry: Format) -> bool:
        return entry.write is not None

    def sniff(self, head: bytes, path: str) -> Format | None:
        """The first format whose ``sniff`` recognises ``head``, or None."""
        for fmt in self._entries.values():
            if fmt.sniff(head, path):
                return fmt
        return None

    def titles(self) -> str:
        """``"A, B or C"``: every format's title, for "unrecognised format" messages."""
        return one_of([fmt.title for fmt in self._entries.values()])

    def writable(self) -> list[Format]:
        """The formats that write, in registration order."""
        return [fmt for fmt in self._entries.values() if fmt.write is not None]

    def writer(self, output_name: str) -> Format:
        """The format whose :attr:`~Format.output_name` is ``output_name``; another is an
        :class:`InputError` listing the valid ones."""
        names = sorted(fmt.output_name for fmt in self.writable())
        for fmt in self.writable():
            if fmt.output_name == output_name:
                return fmt
        raise InputError(f"unknown output format {output_name!r} (expected {one_of(names)})")


@dataclass(frozen=True)
class _Deferred:
    """``module.attr``, imported on the first call: a built-in format's code loads only
    when a file needs it."""

    module: str
    attr: str

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return getattr(importlib.import_module(self.module), self.attr)(*args, **kwargs)


def _builtin(module: str, attr: str) -> _Deferred:
    return _Deferred(f"{__package__}.{module}", attr)


def _write_camera_csv(recording: Recording, path: str) -> None:
    from .csv import write_camera_csv

    write_camera_csv(recording.streams(), path)


def _write_ntu(recording: Recording, path: str) -> None:
    from .ntu import write_ntu

    if len(recording.cameras) != 1:
        raise InputError(
            f"an NTU .skeleton file holds one camera, the input has {len(recording.cameras)}; "
            "convert each camera on its own",
            path,
        )
    write_ntu(recording.streams()[0], path)


def _write_native(recording: Recording, path: str, **options: Any) -> None:
    from .native import write_native

    write_native(recording, path, **options)


#: Every format, in sniffing order. The more particular sniffers come first: a ZIP with
#: the manifest, NTU's bare integers, JSON by its top-level key, then the two CSVs.
FORMATS = FormatRegistry("format")


def register_format(fmt: Format, *, before: str | None = None) -> Format:
    """Add ``fmt`` to :data:`FORMATS`: sniffed last, or just before the format called
    ``before`` (when an earlier sniffer would claim its files); returns it."""
    return FORMATS.register(fmt, before=before)


def unregister_format(name: str) -> Format:
    """Remove the format called ``name`` from :data:`FORMATS` and return it."""
    return FORMATS.unregister(name)


def get_format(name: str) -> Format:
    """The format called ``name``; unknown: an :class:`InputError` listing the valid ones."""
    return FORMATS.lookup(name)


def format_title(name: str) -> str:
    """The title of the format called ``name``; the name itself for one not registered
    (a simulated stream's ``source_format``, a format of a newer skelfuse)."""
    fmt = FORMATS.get(name)
    return name if fmt is None else fmt.title


register_format(Format("native", "skelfuse recording", (".skf",), _builtin("native", "sniff"),
                       _builtin("native", "read"), index=_builtin("native", "index"),
                       write=_write_native, write_options=("compress", "created")))
register_format(Format("ntu", "NTU RGB+D .skeleton", (".skeleton",), _builtin("ntu", "sniff"),
                       _builtin("ntu", "read"), write=_write_ntu))
register_format(Format("azure-json", "Azure Kinect Body Tracking JSON", (".json",),
                       _builtin("azure_json", "sniff"), _builtin("azure_json", "read")))
register_format(Format("nw-ucla", "Northwestern-UCLA Multiview JSON", (".json",),
                       _builtin("nwucla", "sniff"), _builtin("nwucla", "read")))
register_format(Format("azure-csv", "Azure Kinect CSV", (".csv",),
                       _builtin("azure_csv", "sniff"), _builtin("azure_csv", "read"),
                       index=_builtin("azure_csv", "index")))
register_format(Format("csv", "skelfuse CSV", (".csv",), _builtin("csv", "sniff"),
                       _builtin("csv", "read"), index=_builtin("csv", "index"),
                       write=_write_camera_csv))
