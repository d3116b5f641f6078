"""MailboxSink: a slow sink never slows the writer, receives the newest frame at the end,
and its failures reach the caller, once."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from skelfuse.model.frames import FusedFrame
from skelfuse.model.skeletons import get_skeleton
from skelfuse.sinks import BaseSink, MailboxSink, MemorySink, Sink
from waiting import wait_for

#: Never fuses: runs while the suite compiles the kernels.
USES_KERNELS = False

SKELETON = get_skeleton("kinect_v2")


def frame(k: int) -> FusedFrame:
    """Tick ``k``: one person whose every joint sits at x = k metres."""
    positions = np.zeros((1, SKELETON.n_joints, 3))
    positions[..., 0] = k
    return FusedFrame(k / 100.0, positions, np.array([7]))


class SlowSink(BaseSink):
    """Records the ticks it is written; sleeps ``delay`` seconds per frame; raises
    ``fail`` from the ``fail_at``-th write."""

    def __init__(self, delay: float = 0.05, fail_at: int | None = None,
                 fail: BaseException | None = None) -> None:
        self.delay, self.fail_at, self.fail = delay, fail_at, fail
        self.ticks: list[int] = []
        self.opened = False
        self.closed_with: list[BaseException | None] = []
        self.threads: set[str] = set()

    def open(self, skeleton, *, rate=None) -> None:
        self.opened = True

    def write(self, frame: FusedFrame) -> None:
        self.threads.add(threading.current_thread().name)
        if self.fail_at is not None and len(self.ticks) == self.fail_at:
            raise self.fail
        time.sleep(self.delay)
        self.ticks.append(int(frame.positions[0, 0, 0]))

    def close(self, error=None) -> None:
        self.closed_with.append(error)


def test_is_a_sink_and_opens_the_inner_one():
    inner = SlowSink()
    sink = MailboxSink(inner, "slow")
    assert isinstance(sink, Sink)
    with sink:
        sink.open(SKELETON, rate=30.0)
        assert inner.opened
    assert inner.closed_with == [None]
    sink.close()  # a second close does nothing
    assert inner.closed_with == [None]


def test_writes_never_wait_for_a_slow_sink_and_the_newest_frame_arrives_last():
    inner = SlowSink(delay=0.05)
    sink = MailboxSink(inner, "slow")
    sink.open(SKELETON)
    begin = time.monotonic()
    for k in range(1000):
        sink.write(frame(k))
    spent = time.monotonic() - begin
    sink.close()
    # writing in step with the sink would take 50 s; the mailbox returns at once
    assert spent < 1.0
    assert sink.received == 1000
    assert inner.ticks[-1] == 999
    assert inner.ticks == sorted(inner.ticks)
    assert sink.written == len(inner.ticks) < 100
    assert sink.written + sink.replaced == 1000
    assert inner.threads == {"sink-slow"}


def test_a_frame_the_thread_keeps_up_with_is_never_replaced():
    inner = SlowSink(delay=0.0)
    sink = MailboxSink(inner, "fast")
    sink.open(SKELETON)
    for k in range(20):
        sink.write(frame(k))
        wait_for(lambda k=k: sink.written == k + 1)
    sink.close()
    assert inner.ticks == list(range(20))
    assert sink.replaced == 0


def test_a_wrapped_memory_sink_gathers_what_it_was_given():
    inner = MemorySink()
    with MailboxSink(inner, "memory") as sink:
        sink.open(SKELETON)
        for k in range(5):
            sink.write(frame(k))
            wait_for(lambda k=k: sink.written == k + 1)
    assert inner.sequence().positions[:, 0, 0, 0].tolist() == [0, 1, 2, 3, 4]


def test_a_failing_write_is_raised_once_from_the_next_write():
    inner = SlowSink(delay=0.0, fail_at=2, fail=OSError("peer went away"))
    sink = MailboxSink(inner, "flaky")
    sink.open(SKELETON)
    for k in range(2):
        sink.write(frame(k))
        wait_for(lambda k=k: sink.written == k + 1)
    sink.write(frame(2))
    wait_for(lambda: sink._failed is not None)
    with pytest.raises(OSError, match="peer went away"):
        sink.write(frame(3))
    with pytest.raises(RuntimeError, match="failed earlier.*peer went away"):
        sink.write(frame(4))
    sink.close()  # already raised: not again
    assert len(inner.closed_with) == 1
    assert isinstance(inner.closed_with[0], OSError)


def test_a_failing_write_is_raised_from_close_when_no_write_follows():
    inner = SlowSink(delay=0.0, fail_at=0, fail=ValueError("bad frame"))
    sink = MailboxSink(inner, "flaky")
    sink.open(SKELETON)
    sink.write(frame(0))
    wait_for(lambda: sink._failed is not None)
    with pytest.raises(ValueError, match="bad frame"):
        sink.close()
    # the inner sink is told the writing failed, so a file sink leaves no partial output
    assert isinstance(inner.closed_with[0], ValueError)


def test_close_with_an_error_passes_it_on_and_keeps_the_first_failure_first(caplog):
    inner = SlowSink(delay=0.0, fail_at=0, fail=ValueError("bad frame"))
    sink = MailboxSink(inner, "flaky")
    sink.open(SKELETON)
    sink.write(frame(0))
    wait_for(lambda: sink._failed is not None)
    interrupt = KeyboardInterrupt()
    sink.close(interrupt)
    assert inner.closed_with == [interrupt]
    assert "bad frame" in caplog.text


def test_close_waits_a_bounded_time_for_a_stuck_write():
    inner = SlowSink(delay=3.0)
    sink = MailboxSink(inner, "stuck", stop_timeout=0.2)
    sink.open(SKELETON)
    sink.write(frame(0))
    wait_for(lambda: inner.threads)
    begin = time.monotonic()
    sink.close()
    assert time.monotonic() - begin < 2.5
    assert inner.closed_with == [None]


def test_write_before_open_or_after_close_says_so():
    sink = MailboxSink(SlowSink(), "slow")
    with pytest.raises(RuntimeError, match="not open"):
        sink.write(frame(0))
    sink.open(SKELETON)
    sink.close()
    with pytest.raises(RuntimeError, match="not open"):
        sink.write(frame(0))
    with pytest.raises(RuntimeError, match="opens once"):
        sink.open(SKELETON)
