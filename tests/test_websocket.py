"""The WebSocket feed: clients get the hello and correct frames; a slow client gets fewer,
fresh frames and costs the server bounded memory; a client that stops reading or vanishes
never holds up the writer or the other clients; close says going-away. All on 127.0.0.1."""

from __future__ import annotations

import asyncio
import base64
import json
import os
import socket
import struct
import threading
import time

import numpy as np
import pytest

from waiting import wait_for

aiohttp = pytest.importorskip("aiohttp")

from skelfuse.live.websocket import WebSocketSink, frame_message  # noqa: E402
from skelfuse.model.frames import FusedFrame  # noqa: E402
from skelfuse.model.skeletons import get_skeleton  # noqa: E402
from skelfuse.sinks import Sink  # noqa: E402

#: Never fuses: runs while the suite compiles the kernels.
USES_KERNELS = False

SKELETON = get_skeleton("kinect_v2")
J = SKELETON.n_joints


def frame(k: int, people: int = 1) -> FusedFrame:
    """Tick ``k``: ``people`` people, person p's joint j at (k, p, j / 1000) metres."""
    positions = np.zeros((people, J, 3))
    positions[..., 0] = k
    positions[..., 1] = np.arange(people)[:, None]
    positions[..., 2] = np.arange(J) / 1000.0
    return FusedFrame(k / 100.0, positions, np.arange(10, 10 + people))


@pytest.fixture
def sink():
    feed = WebSocketSink(0, stall_timeout=None)
    feed.open(SKELETON, rate=100.0)
    yield feed
    feed.close()


class Writer(threading.Thread):
    """Writes ``frame(k, people)`` to the sink at ``rate`` Hz for ``seconds``, timing the
    write calls (``spent``, seconds in total)."""

    def __init__(self, sink: WebSocketSink, seconds: float, rate: float = 100.0,
                 people: int = 1) -> None:
        super().__init__(daemon=True)
        self.sink, self.seconds, self.rate, self.people = sink, seconds, rate, people
        self.spent = 0.0
        self.written = 0

    def run(self) -> None:
        begin = time.monotonic()
        while time.monotonic() - begin < self.seconds:
            k = self.sink.ticks
            message = frame(k, self.people)
            start = time.monotonic()
            self.sink.write(message)
            self.spent += time.monotonic() - start
            self.written += 1
            time.sleep(1.0 / self.rate)


class RawClient:
    """A WebSocket client on a plain socket with a small receive buffer: what it has not
    read, its kernel cannot hide (an aiohttp client reads ahead into memory of its own)."""

    def __init__(self, port: int, receive_buffer: int = 4096) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
        self.sock.settimeout(10.0)
        self.sock.connect(("127.0.0.1", port))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           "Sec-WebSocket-Version: 13\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        assert head.startswith(b"HTTP/1.1 101")

    def _exactly(self, n: int) -> bytes:
        data = bytearray()
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            if not chunk:
                raise ConnectionError("closed")
            data += chunk
        return bytes(data)

    def receive(self) -> tuple[int, bytes]:
        """One frame: (opcode, payload); the server's frames are unmasked, unfragmented."""
        first, second = self._exactly(2)
        length = second & 0x7F
        if length == 126:
            (length,) = struct.unpack("!H", self._exactly(2))
        elif length == 127:
            (length,) = struct.unpack("!Q", self._exactly(8))
        return first & 0x0F, self._exactly(length)

    def receive_json(self) -> dict:
        opcode, payload = self.receive()
        assert opcode == 1, opcode
        return json.loads(payload)

    def reset(self) -> None:
        """Vanish: close with a TCP reset, no close handshake."""
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        self.sock.close()


async def next_frame(ws) -> dict:
    message = await asyncio.wait_for(ws.receive_json(), 10.0)
    assert message["type"] == "frame"
    return message


def test_a_client_gets_the_hello_then_the_frames_with_null_where_not_estimated(sink):
    assert isinstance(sink, Sink)
    assert sink.url == f"ws://127.0.0.1:{sink.port}/" and sink.port > 0

    async def client():
        async with aiohttp.ClientSession() as session, session.ws_connect(sink.url) as ws:
            hello = await asyncio.wait_for(ws.receive_json(), 10.0)
            assert hello == {"type": "hello", "skeleton": "kinect_v2",
                             "joints": list(SKELETON.joint_names),
                             "parents": SKELETON.parents.tolist(), "rate": 100.0,
                             "units": "meters", "frame": "world, right-handed, y up"}
            wait_for(lambda: sink.clients())
            sent = frame(5, people=2)
            sent.positions[1, 3] = [0.123456789, np.nan, 1.0]
            sent.positions[0, 0] = np.nan
            sink.write(sent)
            got = await next_frame(ws)
            assert got["tick"] == 0 and got["time"] == pytest.approx(0.05)
            assert [p["id"] for p in got["people"]] == [10, 11]
            joints = np.array([[np.nan] * 3 if xyz is None else xyz
                               for person in got["people"] for xyz in person["joints"]])
            assert got["people"][0]["joints"][0] is None
            assert got["people"][1]["joints"][3] is None  # any NaN coordinate: null
            expected = sent.positions.reshape(-1, 3).copy()
            expected[J + 3] = np.nan
            np.testing.assert_allclose(joints, expected, atol=5e-5)
            sink.write(frame(6, people=0))
            assert (await next_frame(ws)) == {"type": "frame", "tick": 1, "time": 0.06,
                                              "people": []}

    asyncio.run(client())


def test_frames_are_compact_and_rounded_to_a_tenth_of_a_millimetre():
    sent = frame(1)
    sent.positions[0, 0] = [1.23456789, -0.00004, 2.0]
    message = frame_message(7, sent)
    assert " " not in message
    assert json.loads(message)["people"][0]["joints"][0] == [1.2346, -0.0, 2.0]


def test_two_clients_both_receive_every_frame_they_keep_up_with(sink):
    async def client():
        async with aiohttp.ClientSession() as session, \
                session.ws_connect(sink.url) as first, session.ws_connect(sink.url) as second:
            for ws in (first, second):
                assert (await asyncio.wait_for(ws.receive_json(), 10.0))["type"] == "hello"
            wait_for(lambda: len(sink.clients()) == 2)
            for k in range(5):
                sink.write(frame(k))
                for ws in (first, second):
                    got = await next_frame(ws)
                    assert got["tick"] == k
                    assert got["people"][0]["joints"][0][0] == k
            wait_for(lambda: [s.sent for s in sink.clients()] == [5, 5])

    asyncio.run(client())


def test_a_slow_client_that_acknowledges_gets_fresh_frames_and_never_slows_the_writer(sink):
    seconds, lags = 3.0, []
    writer = Writer(sink, seconds, people=4)

    async def client():
        async with aiohttp.ClientSession() as session, session.ws_connect(sink.url) as ws:
            await ws.receive_json()
            await ws.send_json({"type": "ack"})  # pull mode from the start
            wait_for(lambda: sink.clients())
            writer.start()
            while writer.is_alive():
                message = await asyncio.wait_for(ws.receive_json(), 10.0)
                lags.append(sink.ticks - 1 - message["tick"])
                await asyncio.sleep(0.2)  # one message per 200 ms
                await ws.send_json({"type": "ack", "tick": message["tick"]})

    asyncio.run(client())
    writer.join()
    stats = sink.clients()[0]
    # about 15 of the ~300 frames, each the newest one (within a few ticks) when received
    assert 5 <= len(lags) <= 30, lags
    assert np.median(lags) <= 3 and max(lags) <= 20, lags
    assert stats.pull and stats.skipped > 10 * stats.sent
    assert writer.written > 100
    assert writer.spent < 0.25 * seconds, writer.spent


def test_a_slow_client_that_does_not_acknowledge_costs_bounded_memory_and_lag():
    sink = WebSocketSink(0, stall_timeout=None)
    sink.open(SKELETON)
    try:
        seconds = 4.0
        client = RawClient(sink.port)
        assert client.receive_json()["type"] == "hello"
        wait_for(lambda: sink.clients())
        writer = Writer(sink, seconds, people=8)  # ~5 kB a message, 0.5 MB/s
        writer.start()
        lags, buffered = [], []
        while writer.is_alive():
            message = client.receive_json()
            lags.append(sink.ticks - 1 - message["tick"])
            buffered.append(sink.clients()[0].buffered)
            time.sleep(0.2)
        writer.join()
        # a plain broadcast would queue all 400 frames: 2 MB, and frames seconds old; here
        # the server holds at most a few messages and the lag stops growing
        message_size = len(frame_message(0, frame(0, people=8)))
        assert max(buffered) < 64 * 1024, buffered
        assert max(buffered) < 12 * message_size
        assert max(lags[len(lags) // 2:]) <= 120, lags
        stats = sink.clients()[0]
        assert stats.skipped > 2 * stats.sent
        assert writer.spent < 0.25 * seconds
        client.reset()
    finally:
        sink.close()


@pytest.mark.parametrize("stall_timeout", [None, 1.0])
def test_a_client_that_stops_reading_neither_grows_nor_holds_up_the_others(stall_timeout):
    sink = WebSocketSink(0, stall_timeout=stall_timeout)
    sink.open(SKELETON)
    seconds = 3.0
    writer = Writer(sink, seconds, people=8)
    stalled = RawClient(sink.port)
    assert stalled.receive_json()["type"] == "hello"  # then it reads nothing more
    wait_for(lambda: len(sink.clients()) == 1)
    ticks, buffered = [], []

    async def reader():
        async with aiohttp.ClientSession() as session, session.ws_connect(sink.url) as ws:
            await ws.receive_json()
            wait_for(lambda: len(sink.clients()) == 2)
            writer.start()
            while writer.is_alive():
                try:
                    message = await asyncio.wait_for(ws.receive_json(), 0.5)
                except TimeoutError:  # the writer may have just ended
                    continue
                ticks.append((message["tick"], sink.ticks - 1))
                buffered.append(max(s.buffered for s in sink.clients()))

    try:
        asyncio.run(reader())
        writer.join()
        stats = {s.peer: s for s in sink.clients()}
        stalled_stats = next(s for s in stats.values() if s.sent < 50)
        assert max(buffered) < 64 * 1024, buffered
        # the reading client kept up to the end
        assert len(ticks) > 0.8 * writer.written
        assert ticks[-1][1] - ticks[-1][0] <= 5
        if stall_timeout is None:
            assert stalled_stats.state == "open" and stalled_stats.skipped > 100
        else:
            assert stalled_stats.state == "stalled"
        assert writer.spent < 0.25 * seconds
    finally:
        stalled.reset()
        sink.close()


def test_a_client_that_vanishes_does_not_trouble_the_writer(sink):
    gone = RawClient(sink.port)
    assert gone.receive_json()["type"] == "hello"
    wait_for(lambda: sink.clients())
    for k in range(5):
        sink.write(frame(k, people=8))
    gone.reset()
    wait_for(lambda: sink.clients() and sink.clients()[0].state != "open")
    for k in range(5, 50):
        sink.write(frame(k))
        time.sleep(0.002)
    assert sink.clients()[0].state in ("closed", "broken")

    async def client():
        async with aiohttp.ClientSession() as session, session.ws_connect(sink.url) as ws:
            await ws.receive_json()
            wait_for(lambda: any(s.state == "open" for s in sink.clients()))
            sink.write(frame(50))
            assert (await next_frame(ws))["tick"] == 50

    asyncio.run(client())


def test_close_says_going_away_and_ends_within_seconds():
    sink = WebSocketSink(0)
    sink.open(SKELETON)
    stalled = RawClient(sink.port)  # never answers the close handshake

    async def client():
        async with aiohttp.ClientSession() as session, session.ws_connect(sink.url) as ws:
            await ws.receive_json()
            wait_for(lambda: len(sink.clients()) == 2)
            receiving = asyncio.ensure_future(ws.receive())  # a client reads as it goes
            begin = time.monotonic()
            await asyncio.get_running_loop().run_in_executor(None, sink.close)
            assert time.monotonic() - begin < 8.0
            message = await asyncio.wait_for(receiving, 10.0)
            assert message.type == aiohttp.WSMsgType.CLOSE
            assert message.data == 1001 and ws.close_code == 1001

    asyncio.run(client())
    assert stalled.receive_json()["type"] == "hello"
    opcode, payload = stalled.receive()
    assert opcode == 8 and payload[:2] == struct.pack("!H", 1001)  # its close frame too
    stalled.reset()
    with pytest.raises(RuntimeError, match="not open"):
        sink.write(frame(0))
    sink.close()  # a second close does nothing


def test_the_status_page_lists_the_clients(sink):
    async def client():
        async with aiohttp.ClientSession() as session, session.ws_connect(sink.url) as ws:
            await ws.receive_json()
            wait_for(lambda: sink.clients())
            sink.write(frame(0))
            await next_frame(ws)
            wait_for(lambda: sink.clients()[0].sent == 1)
            async with session.get(f"http://127.0.0.1:{sink.port}/status") as response:
                status = await response.json()
        assert status["ticks"] == 1
        assert [c["sent"] for c in status["clients"]] == [1]

    asyncio.run(client())


def test_ports_are_checked_and_a_taken_port_says_so(sink):
    with pytest.raises(ValueError, match="must be a number, got 'http'"):
        WebSocketSink("http")
    with pytest.raises(ValueError, match="0 to 65535, got 70000"):
        WebSocketSink(70000)
    assert WebSocketSink("8765").port == 8765
    with pytest.raises(OSError):
        WebSocketSink(sink.port).open(SKELETON)
