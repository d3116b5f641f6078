"""A slow sink behind a one-slot mailbox, so that it never slows the tick that writes to it.

:class:`MailboxSink` wraps any :class:`~skelfuse.sinks.Sink`: its ``write`` puts the frame
in a mailbox that holds one frame (the newest replaces one not yet taken) and returns at
once; its own daemon thread takes frames out and hands them to the wrapped sink. The
wrapped sink sees frames in tick order with gaps (the replaced ones), always ending on the
newest frame written before a clean close. Nothing queues: what the thread has not taken
when a newer frame arrives is counted in :attr:`MailboxSink.replaced` and dropped.
"""

from __future__ import annotations

import logging
import threading

from ..model.frames import FusedFrame
from ..model.skeletons import SkeletonDefinition
from .base import BaseSink, Sink

__all__ = ["MailboxSink"]

log = logging.getLogger(__name__)


class MailboxSink(BaseSink):
    """``inner`` written from a thread of its own, through a one-slot mailbox.

    Parameters
    ----------
    inner:
        The sink that may be slow (a network peer, a disk on a busy machine); not yet open.
    name:
        For the thread's name and messages (``"websocket"``).
    stop_timeout:
        Seconds :meth:`close` waits for the thread to finish the write it is in (and the
        last frame) before it closes ``inner`` anyway and logs a warning.

    Attributes
    ----------
    received:
        Frames given to :meth:`write`.
    written:
        Frames the inner sink's ``write`` returned from.
    replaced:
        Frames replaced in the mailbox by a newer one before the thread took them: the
        frames the inner sink never saw. ``received == written + replaced`` after a clean
        close (plus the frames dropped after the inner sink failed).

    An exception raised by the inner sink's ``write`` stops the thread; it is raised once,
    from the next :meth:`write` or from :meth:`close` (a ``close(error)`` that already has
    an error logs it instead, so that the first failure is the one that propagates). After
    that, :meth:`write` raises ``RuntimeError``. :meth:`write_chunk` writes the chunk's
    frames one by one, so only its last is sure to reach the inner sink.
    """

    def __init__(self, inner: Sink, name: str, *, stop_timeout: float = 5.0) -> None:
        self.inner = inner
        self.name = name
        self.stop_timeout = stop_timeout
        self.received = self.written = self.replaced = 0
        self._condition = threading.Condition()
        self._slot: FusedFrame | None = None
        self._stopping = False
        self._error: BaseException | None = None  # the inner write's failure, not yet raised
        self._failed: BaseException | None = None  # the same, kept once raised
        self._thread: threading.Thread | None = None
        self._open = False

    def open(self, skeleton: SkeletonDefinition, *, rate: float | None = None) -> None:
        if self._thread is not None:
            raise RuntimeError(f"MailboxSink({self.name!r}) was opened before: a sink opens "
                               "once")
        self.inner.open(skeleton, rate=rate)
        self._thread = threading.Thread(target=self._run, name=f"sink-{self.name}",
                                        daemon=True)
        self._open = True
        self._thread.start()

    def write(self, frame: FusedFrame) -> None:
        """Put ``frame`` in the mailbox (replacing one not yet taken) and return."""
        if not self._open:
            raise RuntimeError(f"MailboxSink({self.name!r}) is not open: call open(skeleton) "
                               "first (a closed sink stays closed)")
        with self._condition:
            self._raise_failure()
            self.received += 1
            if self._slot is not None:
                self.replaced += 1
            self._slot = frame
            self._condition.notify()

    def close(self, error: BaseException | None = None) -> None:
        if not self._open:
            return
        self._open = False
        with self._condition:
            self._stopping = True
            self._condition.notify()
        self._thread.join(self.stop_timeout)
        if self._thread.is_alive():
            log.warning("sink %s: its writer thread is still in a write after %.1f s; "
                        "closing it anyway", self.name, self.stop_timeout)
        with self._condition:
            failure, self._error = self._error, None
        # a failed write leaves the inner output incomplete, raised already or not
        self.inner.close(error if error is not None else self._failed)
        if failure is not None:
            if error is None:
                raise failure
            log.error("sink %s failed while writing: %r", self.name, failure)

    # ----- the writer thread ------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._condition:
                while self._slot is None and not self._stopping:
                    self._condition.wait()
                frame, self._slot = self._slot, None
            if frame is None:  # stopping, and the mailbox is empty
                return
            try:
                self.inner.write(frame)
            except Exception as failure:  # kept for the caller, never swallowed
                with self._condition:
                    self._error = self._failed = failure
                    self._slot = None
                    closed = not self._open
                if closed:  # close gave up waiting: nobody is left to raise it
                    log.error("sink %s failed while writing: %r", self.name, failure)
                return
            self.written += 1

    def _raise_failure(self) -> None:
        """Raise the inner sink's failure (once), then a RuntimeError naming it; with the
        condition held."""
        if self._error is not None:
            failure, self._error = self._error, None
            raise failure
        if self._failed is not None:
            raise RuntimeError(f"sink {self.name} failed earlier ({self._failed!r}); it "
                               "takes no more frames") from self._failed
