"""Waiting in tests for something another thread or process does."""

from __future__ import annotations

import time


def wait_for(condition, what: str = "the condition", timeout: float = 10.0,
             every: float = 0.02):
    """Poll ``condition()`` until it is truthy (returned) or ``timeout`` seconds pass (an
    AssertionError naming ``what``)."""
    end = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"{what}: not within {timeout} s")
        time.sleep(every)
