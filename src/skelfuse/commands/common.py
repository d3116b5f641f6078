"""What several commands share: where reports go, output checks, progress and notes.

Light at import (heavy modules load inside the functions), as every command module is.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_INPUT = 2
EXIT_TERMINATED = 143


def report_stream(output: str | None):
    """Where a command's report goes: stdout, unless its output is streamed there."""
    from ..io.atomic import is_stream

    return sys.stderr if output is not None and is_stream(output) else sys.stdout


def check_output(output: str, inputs: Sequence[str | None], extension: str | tuple[str, ...],
                 what: str) -> None:
    """``output`` is not an input and, unless it is a stream, ends in ``extension`` (or in
    one of several)."""
    import os

    from ..errors import InputError
    from ..io.atomic import is_stream, refuse_inputs

    refuse_inputs(output, inputs)
    allowed = (extension,) if isinstance(extension, str) else extension
    if not is_stream(output) and os.path.splitext(output)[1].lower() not in allowed:
        raise InputError(f"{what}: name the output {' or '.join(allowed)} (or use - for "
                         "standard output)", output)


def read_options(args: argparse.Namespace) -> dict:
    return {"max_range": args.max_range, "out_of_range": args.out_of_range}



def progress(what: str):
    """A progress display for ``what`` on stderr: a bar on a terminal, else a line every
    ten seconds (so a log or a CI run still shows that work goes on)."""
    import time

    start: list[float] = []
    last: list[float] = []

    def show(done: int, total: int) -> None:
        now = time.monotonic()
        if not start:  # the clock starts with the work, not with the reading before it
            start.append(now)
            last.append(now)
        if sys.stderr.isatty():
            width = 30
            filled = int(width * done / max(total, 1))
            end = "\n" if done >= total else ""
            print(f"\r{what} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}",
                  end=end, file=sys.stderr, flush=True)
        elif now - last[0] >= 10.0 and done < total:
            last[0] = now
            left = (now - start[0]) / max(done, 1) * (total - done)
            print(f"skelfuse: {what}: {done:,} of {total:,} ({100 * done / total:.0f} %), "
                  f"{now - start[0]:.0f} s so far, about {left:.0f} s to go", file=sys.stderr,
                  flush=True)

    return show


class Note:
    """Says on stderr what is under way, once it has taken a few seconds (so a quick
    failure is still one line): ``note(text)`` starts a stage, ``note(None)`` ends it."""

    def __init__(self, command: str, delay: float = 2.0) -> None:
        self.command, self.delay, self.timer = command, delay, None

    def __call__(self, text: str | None) -> None:
        import threading

        if self.timer is not None:
            self.timer.cancel()
            self.timer = None
        if text is not None:
            self.timer = threading.Timer(self.delay, print, [f"skelfuse {self.command}: {text}"],
                                         {"file": sys.stderr, "flush": True})
            self.timer.daemon = True
            self.timer.start()



def on_stop_signals(stop) -> None:
    """Call ``stop()`` on SIGINT or SIGTERM instead of unwinding: the long-running commands
    (``node``, ``live``) then end their loop cleanly, outputs complete, exit status 0. (Not
    from a thread other than the main one, as in a test calling ``main()``: ignored.)"""
    import contextlib
    import signal

    for name in ("SIGINT", "SIGTERM"):
        with contextlib.suppress(ValueError):
            signal.signal(getattr(signal, name), lambda *_: stop())
