"""Saying, once, that the fusion kernels compile, with the seconds it has taken so far.

numba has no progress hook, so a thread shows the elapsed time while the compiler works: on
a terminal one line that updates every second, otherwise (a log, a CI run) a line every ten
seconds, as :func:`~skelfuse.commands.common.progress` does. Commands hand a
:class:`CompileNote` to :func:`~skelfuse.fusion.warmup.warm_up`, which enters it only when
the kernels compile: loading them from numba's cache says nothing.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import TextIO

__all__ = ["COMPILING", "COMPILING_ANIMATION", "CompileNote", "warm_animation"]

#: What a command says when it compiles.
COMPILING = "compiling the fusion kernel, first run only"
COMPILING_ANIMATION = "compiling the animation kernel, first run only"


class CompileNote:
    """A context manager: ``with CompileNote("fuse"): ...`` says on ``stream`` (default
    stderr) "skelfuse fuse: compiling the fusion kernel, first run only" at once and shows
    the elapsed seconds until the block ends.

    ``interval`` is the seconds between progress lines where ``stream`` is not a terminal,
    ``refresh`` those between rewrites of the line on a terminal."""

    def __init__(self, command: str, stream: TextIO | None = None, interval: float = 10.0,
                 refresh: float = 1.0, what: str = COMPILING) -> None:
        self.command, self.stream, self.what = command, stream, what
        self.interval, self.refresh = interval, refresh
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._begin = 0.0

    def _out(self) -> TextIO:
        return self.stream if self.stream is not None else sys.stderr

    def _terminal(self) -> bool:
        isatty = getattr(self._out(), "isatty", None)
        return bool(isatty and isatty())

    def _show(self) -> None:
        terminal = self._terminal()
        while not self._stop.wait(self.refresh if terminal else self.interval):
            elapsed = time.monotonic() - self._begin
            if terminal:
                print(f"\rskelfuse {self.command}: {self.what} ... {elapsed:.0f} s", end="",
                      file=self._out(), flush=True)
            else:
                print(f"skelfuse {self.command}: compiling, {elapsed:.0f} s so far",
                      file=self._out(), flush=True)

    def __enter__(self) -> CompileNote:
        self._begin = time.monotonic()
        self._stop.clear()
        end = "" if self._terminal() else "\n"
        print(f"skelfuse {self.command}: {self.what}", end=end, file=self._out(), flush=True)
        self._thread = threading.Thread(target=self._show, name="compile-note", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self._terminal():  # end the updating line with the time it took
            print(f"\rskelfuse {self.command}: {self.what} ... "
                  f"{time.monotonic() - self._begin:.0f} s", file=self._out(), flush=True)


def warm_animation(command: str) -> None:
    """Compile the bone-rotation kernels (or load them from numba's cache) before the first
    frame needs them, saying so (:data:`COMPILING_ANIMATION`) when they compile."""
    from ..animation.kernel import KERNELS
    from ..animation.rotations import compile_kernels
    from ..fusion.warmup import cached

    if all(cached(kernel) for kernel in KERNELS):
        compile_kernels()
        return
    with CompileNote(command, what=COMPILING_ANIMATION):
        compile_kernels()
