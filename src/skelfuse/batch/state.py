"""What a batch's output folder holds between runs: which takes are done, ``summary.csv``,
the lock that keeps two batches out of one folder, and the clean-up of temporary files a
killed worker left behind."""

from __future__ import annotations

import csv
import io
import os
import re
from typing import Any

from ..errors import InputError
from .naming import Plan, Take
from .tasks import fingerprint, read_result, take_outputs, take_row

__all__ = ["SUMMARY_COLUMNS", "BatchLock", "done_rows", "failed_row", "remove_temporary",
           "write_summary"]

#: summary.csv's columns, in order (a take per row, in rig and take order).
SUMMARY_COLUMNS = ("rig", "take", "status", "cameras", "frames", "people", "residual_mm",
                   "worst_residual_mm", "verdict", "calibration", "seconds", "output", "error")

#: The temporary files skelfuse's atomic writers make beside their targets.
_TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")


class BatchLock:
    """An exclusive lock on ``OUT_DIR/.skelfuse-batch.lock`` while a batch runs (the
    operating system drops it if the process dies): a second batch into the same folder is
    an :class:`InputError` instead of two writers racing."""

    def __init__(self, out_dir: str) -> None:
        self.path = os.path.join(out_dir, ".skelfuse-batch.lock")
        self._file = None

    def __enter__(self) -> BatchLock:
        import fcntl

        self._file = open(self.path, "a+")
        try:
            fcntl.flock(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._file.close()
            raise InputError("another skelfuse batch is writing into this folder (wait for "
                             "it, or give another -o)", os.path.dirname(self.path)) from None
        return self

    def __exit__(self, *exc) -> None:
        self._file.close()


def done_rows(plan: Plan, out_dir: str, settings: dict) -> dict[str, dict[str, Any]]:
    """The rows of takes done before: a result file saying ``ok``, for inputs of the same
    size and time and the same settings, and its fused output present. Failed takes are
    not done (they are tried again: their input may have been fixed)."""
    rows = {}
    for take in plan.takes:
        paths = take_outputs(out_dir, take.key, settings["format"])
        result = read_result(paths["result"])
        if (result is not None and result.get("row", {}).get("status") == "ok"
                and result.get("settings") == settings["key"]
                and result.get("inputs") == fingerprint(take.cameras)
                and os.path.exists(paths["fused"])):
            rows[take.key] = result["row"]
    return rows


def write_summary(path: str, rows: dict[str, dict[str, Any]]) -> None:
    """``summary.csv``, atomically: one row per take, in rig and take order."""
    from ..io.atomic import atomic_write_text

    text = io.StringIO()
    writer = csv.DictWriter(text, SUMMARY_COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for key in sorted(rows):
        writer.writerow({k: ("" if v is None else v) for k, v in rows[key].items()})
    atomic_write_text(path, text.getvalue())


def remove_temporary(out_dir: str, rigs: list[str]) -> int:
    """Remove the temporary files of writes that never finished (a worker killed while it
    wrote) from ``out_dir`` and its rig folders; returns how many. Only while the batch's
    lock is held and no task runs."""
    removed = 0
    for folder in (out_dir, *(os.path.join(out_dir, rig) for rig in rigs)):
        try:
            names = os.listdir(folder)
        except OSError:
            continue
        for name in names:
            if _TEMPORARY.match(name):
                try:
                    os.remove(os.path.join(folder, name))
                    removed += 1
                except OSError:
                    pass
    return removed


def failed_row(take: Take, error: str) -> dict[str, Any]:
    """The row of a take that never ran to its end (its worker died, it was named twice)."""
    return take_row({"rig": take.rig, "name": take.name, "cameras": take.cameras},
                    error=error)
