"""Memory checks before large allocations: a setting that cannot fit is a clear error.

A flag such as ``--particles 10000000`` asks for tens of gigabytes; numpy would fail with a
``MemoryError`` after the work had started (or the kernel's out-of-memory killer would end the
process with no word). :func:`check_memory` compares what a stage is about to allocate with
what the machine has free and refuses, naming the setting, before anything is allocated.
"""

from __future__ import annotations

import os

from ..errors import InputError

__all__ = ["available_bytes", "check_memory"]


def available_bytes() -> int | None:
    """Bytes of memory the machine can give without swapping (``MemAvailable`` on Linux,
    else the physical memory); None where neither is known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def check_memory(needed: int, what: str) -> None:
    """Raise :class:`InputError` when ``needed`` bytes exceed nine tenths of the free
    memory; ``what`` names the settings responsible (``"--particles 10000000 for 6 people
    of 25 joints"``)."""
    free = available_bytes()
    if free is not None and needed > 0.9 * free:
        raise InputError(f"{what} needs {needed / 2**30:.1f} GiB of memory, and this machine "
                         f"has {free / 2**30:.1f} GiB free: use a smaller setting")
