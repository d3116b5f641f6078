"""The project's exceptions.

Every problem with a user's input is raised as :class:`InputError` (a ``ValueError``), whose
message is one line naming the file, where known the line or frame, and what is wrong. The CLI
prints that line and exits with status 2; nothing else in the package prints.
"""

from __future__ import annotations

from os import PathLike, fspath


class SkelfuseError(Exception):
    """Base class of every exception skelfuse raises on purpose."""


class InputError(SkelfuseError, ValueError):
    """Bad input: a file that cannot be read as what it claims to be, or a bad argument.

    Parameters
    ----------
    message:
        What is wrong, in words a user understands (``"expected 25 joints, got 24"``).
    path:
        The file the problem is in, if any.
    line:
        1-based line number in that file, if known.
    frame:
        0-based frame index in that file, if known (used where lines mean little, as in JSON).
    """

    def __init__(
        self,
        message: str,
        path: str | PathLike[str] | None = None,
        *,
        line: int | None = None,
        frame: int | None = None,
    ) -> None:
        self.message = message
        self.path = None if path is None else fspath(path)
        self.line = line
        self.frame = frame
        super().__init__(self._format())

    def _format(self) -> str:
        where = []
        if self.path is not None:
            where.append(self.path)
        if self.line is not None:
            where.append(f"line {self.line}")
        if self.frame is not None:
            where.append(f"frame {self.frame}")
        text = " ".join(self.message.split())  # always one line
        return f"{': '.join(where)}: {text}" if where else text

    def located(
        self,
        path: str | PathLike[str] | None = None,
        *,
        line: int | None = None,
        frame: int | None = None,
    ) -> InputError:
        """Return a copy that also names ``path``/``line``/``frame`` where this one did not."""
        return InputError(
            self.message,
            self.path if self.path is not None else path,
            line=self.line if self.line is not None else line,
            frame=self.frame if self.frame is not None else frame,
        )
