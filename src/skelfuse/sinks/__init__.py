"""Sinks: where fused people go, a tick (live) or a chunk of ticks (offline) at a time.

:class:`Sink` is the protocol (``open``, ``write``, ``write_chunk``, ``close``; a context
manager); :class:`CsvSink` writes the fused-skeleton CSV and :class:`MemorySink` gathers a
:class:`~skelfuse.model.recording.PoseSequence`; :class:`MailboxSink` puts a slow sink
behind a one-slot mailbox and a thread of its own. :func:`open_sink` picks one by the output's
extension or the sink's name (``-`` is standard output), from :data:`SINKS`, to which the
live hub adds its streams with :func:`register_sink`. See ``docs/sinks.md``.
"""

from .base import BaseSink, Sink, Tally, chunk_of, frames_of
from .csv import CsvSink
from .mailbox import MailboxSink
from .memory import MemorySink
from .registry import (
    SINKS,
    STREAM_SINK,
    SinkKind,
    open_sink,
    register_sink,
    resolve_sink,
    unregister_sink,
)
from .skf import SkfSink
from .tee import TeeSink

__all__ = ["SINKS", "STREAM_SINK", "BaseSink", "CsvSink", "MailboxSink", "MemorySink", "Sink",
           "SinkKind", "SkfSink", "Tally", "TeeSink", "chunk_of", "frames_of", "open_sink",
           "register_sink", "resolve_sink", "unregister_sink"]
