"""The sink registry: which sink an output target names, and :func:`open_sink`.

A target is one of

- ``-`` (standard output), or a FIFO or device: the fused CSV, streamed;
- a name that ends in an extension a sink claims (``out.csv``);
- a sink's name, alone when it takes no argument (``memory``), or as ``NAME:ARGUMENT``
  (``csv:/tmp/fused``, ``vmc:127.0.0.1:39539``);
- a sink already made (:func:`open_sink` opens it).

A sink's name wins over a file of that name. The live hub adds its sinks (WebSocket feed,
LSL outlet, VMC/OSC, viewer) with one :func:`register_sink` each::

    register_sink(SinkKind("websocket", "WebSocket feed of the fused people", (),
                           WebSocketSink, argument="PORT"))
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from os import PathLike, fspath
from typing import Any

from ..errors import InputError
from ..io.atomic import is_stream
from ..io.registry import Registry, one_of
from ..model.skeletons import SkeletonDefinition
from .animation import ExportSink
from .base import Sink
from .csv import CsvSink
from .memory import MemorySink
from .skf import SkfSink
from .vmc import VmcSink

__all__ = ["SINKS", "STREAM_SINK", "SinkKind", "open_sink", "register_sink", "resolve_sink",
           "unregister_sink"]

#: The sink that writes ``-`` (standard output), FIFOs and devices.
STREAM_SINK = "csv"


@dataclass(frozen=True)
class SinkKind:
    """One kind of sink, as the registry knows it.

    Attributes
    ----------
    name:
        What a target calls it (``csv`` in ``csv:PATH``, ``memory``).
    title:
        For people (``"fused-skeleton CSV"``).
    extensions:
        Output names ending in these (lower case, with the dot) go to this sink, the whole
        name its argument.
    make:
        ``make(argument, **options) -> Sink`` (``make(**options)`` when ``argument`` is
        None): a sink not yet opened.
    argument:
        What the sink needs after ``NAME:`` (``"PATH"``, ``"PORT"``), or None when it
        takes nothing.
    keeps_calibration:
        The sink stores the calibration the people are fused in: ``make`` takes a
        ``calibration=`` option (:func:`open_sink` gives it one when told the calibration).
    """

    name: str
    title: str
    extensions: tuple[str, ...]
    make: Callable[..., Sink]
    argument: str | None = None
    keeps_calibration: bool = False

    @property
    def usage(self) -> str:
        """How a target names it: ``csv:PATH``, ``memory``."""
        return self.name if self.argument is None else f"{self.name}:{self.argument}"


#: Every sink, by name.
SINKS: Registry[SinkKind] = Registry("sink")


def register_sink(kind: SinkKind) -> SinkKind:
    """Add ``kind`` to :data:`SINKS` (a name or extension already taken: ``ValueError``)."""
    if ":" in kind.name or kind.name == "-":
        raise ValueError(f"sink name {kind.name!r}: no ':' and not '-'")
    return SINKS.register(kind)


def unregister_sink(name: str) -> SinkKind:
    """Remove the sink called ``name`` from :data:`SINKS` and return it."""
    return SINKS.unregister(name)


def resolve_sink(target: str | PathLike[str]) -> tuple[SinkKind, str | None]:
    """The sink ``target`` names and its argument (see the module docstring); anything
    else is an :class:`InputError` listing what a target may be."""
    target = fspath(target)
    if is_stream(target):
        return SINKS.lookup(STREAM_SINK), target
    name, colon, argument = target.partition(":")
    kind = SINKS.get(name)
    if kind is not None:
        if kind.argument is None and colon:
            raise InputError(f"the {name} sink takes no argument: write {name}", target)
        if kind.argument is not None and not argument:
            raise InputError(f"the {name} sink needs a {kind.argument}: write {kind.usage}",
                             target)
        return kind, argument if kind.argument is not None else None
    ext = os.path.splitext(target)[1].lower()
    kind = SINKS.by_extension(ext)
    if kind is not None:
        return kind, target
    choices = [f"a name ending in {ext}" for ext in SINKS.extensions()]
    choices += ["- (standard output)", *(kind.usage for kind in SINKS.values())]
    raise InputError(f"no sink writes {ext or 'a name without an extension'} (expected "
                     f"{one_of(choices)})", target)


def open_sink(target: str | PathLike[str] | Sink, skeleton: SkeletonDefinition, *,
              rate: float | None = None, calibration: Any = None, **options: Any) -> Sink:
    """The sink ``target`` names (:func:`resolve_sink`), opened for ``skeleton``'s joints
    at ``rate`` ticks per second; ``options`` go to its maker, and so does ``calibration``
    (a :class:`~skelfuse.model.calibration.Calibration`, the frame of the fused people)
    where the sink keeps one (:attr:`SinkKind.keeps_calibration`). Use it as a context
    manager, so that an error inside the block leaves no partial output::

        with open_sink("fused.csv", fuser.skeleton) as sink:
            for chunk in fuser.chunks(recording):
                sink.write_chunk(chunk)
    """
    if isinstance(target, Sink):
        sink = target
    else:
        kind, argument = resolve_sink(target)
        if kind.keeps_calibration and calibration is not None:
            options["calibration"] = calibration
        sink = kind.make(**options) if kind.argument is None else kind.make(argument,
                                                                             **options)
    sink.open(skeleton, rate=rate)
    return sink


register_sink(SinkKind("csv", "fused-skeleton CSV (frame,time,body,joint,x,y,z,spread)", (".csv",),
                       CsvSink, argument="PATH"))
register_sink(SinkKind("skf", "skelfuse recording of the fused people (no cameras)", (".skf",),
                       SkfSink, argument="PATH", keeps_calibration=True))
register_sink(SinkKind("memory", "in memory, as one PoseSequence", (), MemorySink))
register_sink(SinkKind("bvh", "BVH animation, one file per person", (".bvh",), ExportSink,
                       argument="PATH"))
register_sink(SinkKind("c3d", "C3D markers, one file per person", (".c3d",), ExportSink,
                       argument="PATH"))
register_sink(SinkKind("trc", "TRC markers (OpenSim), one file per person", (".trc",),
                       ExportSink, argument="PATH"))
register_sink(SinkKind("vmc", "VMC/OSC to avatars over UDP", (), VmcSink,
                       argument="HOST:PORT"))
