"""Lines for the terminal and for scripts, written by a thread of their own.

The hub reports events and status as it fuses. If whoever reads its stdout or stderr stops
reading (a script that waits for the end, a paused terminal), a plain ``print`` blocks once
the pipe is full, and with it the fusion: measured here, a pipe of status lines filled after
45 s and stalled the hub for ten. :class:`Console` queues lines instead (at most
``limit``), writes them from a daemon thread, and drops and counts the lines a full queue
cannot take. A slow reader of the hub's output never slows the hub.
"""

from __future__ import annotations

import contextlib
import queue
import sys
import threading

__all__ = ["Console"]


class Console:
    """``out(text)`` to stdout, ``err(text)`` to stderr, each a line, never blocking."""

    def __init__(self, limit: int = 10_000) -> None:
        self._lines: queue.Queue = queue.Queue(limit)
        self.dropped = 0
        self._thread = threading.Thread(target=self._write, name="skelfuse-console",
                                        daemon=True)
        self._thread.start()

    def out(self, text: str) -> None:
        self._put(sys.stdout, text)

    def err(self, text: str) -> None:
        self._put(sys.stderr, text)

    def _put(self, stream, text: str) -> None:
        try:
            self._lines.put_nowait((stream, text))
        except queue.Full:
            self.dropped += 1

    def _write(self) -> None:
        while True:
            stream, text = self._lines.get()
            if stream is None:
                return
            with contextlib.suppress(OSError, ValueError):  # a closed pipe: nobody reads
                print(text, file=stream, flush=True)

    def close(self, timeout: float = 5.0) -> None:
        """Write what is queued (waiting at most ``timeout`` seconds), then stop."""
        try:
            self._lines.put((None, ""), timeout=timeout)
        except queue.Full:
            return
        self._thread.join(timeout)
        if self.dropped:
            print(f"skelfuse live: {self.dropped:,} status lines were dropped (their reader "
                  "did not keep up)", file=sys.stderr, flush=True)
