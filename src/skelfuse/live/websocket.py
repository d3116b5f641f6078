"""The live hub's WebSocket JSON feed of the fused people (``skelfuse live --websocket PORT``).

:class:`WebSocketSink` serves ``ws://HOST:PORT/`` with aiohttp on an asyncio loop in a
daemon thread of its own. The schema is in ``docs/websocket.md``: a ``hello`` on connect
(the skeleton's joints and parents, the rate, the units and frame), then one ``frame``
message per tick (``tick``, ``time``, ``people`` with ``joints`` in the skeleton's order,
``null`` where not estimated).

**Newest wins, nothing queues.** ``write`` serialises the frame once and offers it to every
client; each client holds at most one unsent message (a newer one replaces it, counted as
skipped) and has a sender task that sends it, waits until the connection has taken it, and
then takes whatever is newest. What the server holds per client is bounded: one pending
message, at most one message in the transport (its write buffer's high-water mark is 0,
so every send waits for the kernel to take it), and ``unsent_limit`` bytes not yet sent in
the kernel (``TCP_NOTSENT_LOWAT`` where the system has it). A client whose send has not
completed for ``stall_timeout`` seconds (it stopped reading) is dropped.

What a client's own socket and library have already accepted is theirs to buffer: a client
that reads slower than the feed gets only fresh frames by asking for them, sending
``{"type": "ack"}`` after each frame it has handled (pull mode: the server then sends it
the newest frame only once the previous one is acknowledged).

Needs aiohttp (the ``live`` extra); only this module imports it.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import socket
import threading
from dataclasses import asdict, dataclass

import numpy as np
from aiohttp import WSCloseCode, WSMsgType, web

from ..model.frames import FusedFrame
from ..model.skeletons import SkeletonDefinition
from ..sinks.base import BaseSink

__all__ = ["ClientStats", "WebSocketSink", "frame_message", "hello_message"]

log = logging.getLogger(__name__)

#: Positions are rounded to this many decimals of a metre (0.1 mm) on the wire.
DECIMALS = 4
#: Incoming messages are acks; anything larger than this closes the connection.
MAX_INCOMING = 4096
#: Compact JSON, and NaN refused (it is not JSON): every NaN must have become null.
_DUMPS = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode


def hello_message(skeleton: SkeletonDefinition, rate: float | None) -> str:
    """The first message on every connection: what the frames will hold."""
    return _DUMPS({
        "type": "hello",
        "skeleton": skeleton.name,
        "joints": list(skeleton.joint_names),
        "parents": [int(p) for p in skeleton.parents],
        "rate": None if rate is None or not math.isfinite(rate) else float(rate),
        "units": "meters",
        "frame": "world, right-handed, y up",
    })


def frame_message(tick: int, frame: FusedFrame) -> str:
    """One tick as JSON: ``frame.positions`` ``(N, J, 3)`` metres, world frame, rounded to
    0.1 mm; a joint with any NaN coordinate is ``null``."""
    positions = np.round(np.asarray(frame.positions, np.float64), DECIMALS)
    estimated = np.isfinite(positions).all(axis=-1)
    people = []
    for person, joints, known in zip(np.asarray(frame.person_ids).tolist(), positions.tolist(),
                                     estimated.tolist(), strict=True):
        people.append({"id": int(person),
                       "joints": [xyz if ok else None for xyz, ok in zip(joints, known,
                                                                          strict=True)]})
    moment = float(frame.time)
    return _DUMPS({"type": "frame", "tick": tick,
                   "time": round(moment, 6) if math.isfinite(moment) else None,
                   "people": people})


@dataclass(frozen=True)
class ClientStats:
    """One client's counts, at the moment asked.

    Attributes
    ----------
    peer:
        ``"host:port"`` of the client.
    sent:
        Frame messages sent (the hello not counted).
    skipped:
        Frame messages replaced by a newer one before they could be sent.
    last_tick:
        The tick of the last frame sent, -1 before the first.
    pull:
        Whether the client acknowledges frames (pull mode).
    buffered:
        Bytes the server holds for it now: the pending message, the transport's write
        buffer and the kernel's send queue (where the system tells).
    state:
        ``"open"``, ``"closed"`` (it or the server closed), ``"stalled"`` (dropped: a send
        did not complete within the stall timeout) or ``"broken"`` (the connection failed).
    """

    peer: str
    sent: int
    skipped: int
    last_tick: int
    pull: bool
    buffered: int
    state: str


class _Client:
    """One connection's mailbox and counters; touched only on the server's loop."""

    def __init__(self, ws: web.WebSocketResponse, transport: asyncio.Transport | None,
                 peer: str) -> None:
        self.ws, self.transport, self.peer = ws, transport, peer
        self.pending: tuple[int, str] | None = None
        self.wake = asyncio.Event()
        self.sent = self.skipped = 0
        self.last_tick = -1
        self.pull = self.awaiting_ack = False
        self.state = "open"

    def offer(self, tick: int, message: str) -> None:
        if self.pending is not None:
            self.skipped += 1
        self.pending = (tick, message)
        self.wake.set()

    def stats(self) -> ClientStats:
        buffered = 0 if self.pending is None else len(self.pending[1])
        transport = self.transport
        if transport is not None and not transport.is_closing():
            buffered += transport.get_write_buffer_size() + _kernel_queued(transport)
        return ClientStats(self.peer, self.sent, self.skipped, self.last_tick, self.pull,
                           buffered, self.state)


def _kernel_queued(transport: asyncio.BaseTransport) -> int:
    """Bytes in the kernel's send queue of ``transport``'s socket (0 where unknown)."""
    try:
        import fcntl
        import termios

        sock = transport.get_extra_info("socket")
        out = bytearray(4)
        fcntl.ioctl(sock.fileno(), termios.TIOCOUTQ, out)
        return int.from_bytes(out, "little", signed=True)
    except (ImportError, OSError, AttributeError):
        return 0


class WebSocketSink(BaseSink):
    """The fused people as a WebSocket JSON feed at ``ws://host:port/``.

    Parameters
    ----------
    port:
        TCP port (``"8765"`` as a registry target gives it); 0 picks a free one, read
        :attr:`port` after :meth:`open`.
    host:
        Address to bind: the loopback by default. ``"0.0.0.0"`` exposes the feed to the
        network, on purpose only (the feed has no authentication).
    stall_timeout:
        Seconds a send may wait for a client to take data before that client is dropped
        (None: never drop; it is then only skipped).
    unsent_limit:
        Bytes of a client's data the kernel may hold not yet sent (``TCP_NOTSENT_LOWAT``):
        with a client on a slow link, how stale its frames may get.
    close_timeout:
        Seconds :meth:`close` waits for each client's close handshake before it cuts the
        connection.

    Attributes
    ----------
    port:
        The bound port, once open.
    ticks:
        Frames written (the next frame's ``tick``).
    coalesced:
        Frames replaced before the server loop could offer them to the clients (the loop
        was busy); each client's own skips are in :meth:`clients`.
    """

    def __init__(self, port: int | str, host: str = "127.0.0.1", *,
                 stall_timeout: float | None = 10.0, unsent_limit: int = 4096,
                 close_timeout: float = 2.0) -> None:
        try:
            self.port = int(port)
        except ValueError:
            raise ValueError(f"WebSocket port must be a number, got {port!r}") from None
        if not 0 <= self.port <= 65535:
            raise ValueError(f"WebSocket port must be 0 to 65535, got {self.port}")
        self.host = host
        self.stall_timeout, self.unsent_limit = stall_timeout, unsent_limit
        self.close_timeout = close_timeout
        self.ticks = self.coalesced = 0
        self._hello = ""
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._runner: web.AppRunner | None = None
        self._clients: dict[int, _Client] = {}
        self._departed: list[ClientStats] = []
        self._handoff = threading.Lock()
        self._latest: tuple[int, FusedFrame] | None = None
        self._socket: socket.socket | None = None
        self._open = False

    @property
    def url(self) -> str:
        """``ws://host:port/`` (the bound port once open)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}/"

    # ----- the caller's side ------------------------------------------------------------
    def bind(self) -> None:
        """Take the port now (an ``OSError`` if it cannot be had), to serve it once
        :meth:`open` knows the skeleton: a caller that opens its sinks late (the live hub,
        once fusion starts) learns at once that the port is taken. :meth:`open` binds if
        this was not called; :meth:`close` lets the port go."""
        if self._socket is None:
            family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
            self._socket = socket.create_server((self.host, self.port), family=family)
            self.port = self._socket.getsockname()[1]

    def open(self, skeleton: SkeletonDefinition, *, rate: float | None = None) -> None:
        """Start serving; returns once the port is bound (an ``OSError`` if it cannot be)."""
        if self._thread is not None:
            raise RuntimeError(f"WebSocketSink({self.port}) was opened before: a sink opens "
                               "once")
        self.bind()
        self._hello = hello_message(skeleton, rate)
        self._loop = asyncio.new_event_loop()
        started, failure = threading.Event(), []
        self._thread = threading.Thread(target=self._serve, args=(started, failure),
                                        name=f"websocket-{self.port}", daemon=True)
        self._thread.start()
        if not started.wait(10.0):
            raise TimeoutError(f"the WebSocket server on {self.host}:{self.port} did not start "
                               "within 10 s")
        if failure:
            self._thread.join(5.0)
            raise failure[0]
        self._open = True
        log.info("websocket feed: %s", self.url)

    def write(self, frame: FusedFrame) -> None:
        """Offer ``frame`` to every client; returns at once (the send is the loop's)."""
        if not self._open:
            raise RuntimeError(f"WebSocketSink({self.port}) is not open: call open(skeleton) "
                               "first (a closed sink stays closed)")
        tick, self.ticks = self.ticks, self.ticks + 1
        if not self._clients:  # nobody to serialise for
            return
        with self._handoff:  # serialised by the loop, once, if it is still the newest then
            waiting = self._latest is not None
            if waiting:
                self.coalesced += 1
            self._latest = (tick, frame)
        if not waiting:  # one callback in the loop's queue at most, however busy it is
            self._loop.call_soon_threadsafe(self._distribute)

    def close(self, error: BaseException | None = None) -> None:
        """Close every connection (1001, going away) and stop the server's loop."""
        if not self._open:
            if self._socket is not None and self._thread is None:  # bound, never served
                self._socket.close()
                self._socket = None
            return
        self._open = False
        stopping = asyncio.run_coroutine_threadsafe(self._shutdown(), self._loop)
        try:
            stopping.result(self.close_timeout + 5.0)
        except TimeoutError:
            log.warning("websocket feed: the server did not stop in time")
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5.0)

    def clients(self) -> list[ClientStats]:
        """Each connected client's counts, then those of the last 100 that left."""
        if self._loop is None or not self._thread.is_alive():
            return list(self._departed)

        async def gather() -> list[ClientStats]:
            return [client.stats() for client in self._clients.values()] + self._departed

        return asyncio.run_coroutine_threadsafe(gather(), self._loop).result(5.0)

    # ----- the server's loop ------------------------------------------------------------
    def _serve(self, started: threading.Event, failure: list[BaseException]) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._start())
        except BaseException as error:  # handed to open, which raises it
            failure.append(error)
            self._loop.close()
            return
        finally:
            started.set()
        try:
            self._loop.run_forever()
        finally:
            self._loop.close()

    async def _start(self) -> None:
        app = web.Application()
        app.router.add_get("/", self._handle)
        app.router.add_get("/status", self._status)
        self._runner = web.AppRunner(app, handle_signals=False, access_log=None,
                                     shutdown_timeout=1.0)
        await self._runner.setup()
        site = web.SockSite(self._runner, self._socket)
        try:
            await site.start()
        except BaseException:
            await self._runner.cleanup()
            raise

    def _distribute(self) -> None:
        with self._handoff:
            latest, self._latest = self._latest, None
        if latest is not None:
            tick, frame = latest
            message = frame_message(tick, frame)
            for client in self._clients.values():
                client.offer(tick, message)

    async def _status(self, request: web.Request) -> web.Response:
        stats = [asdict(client.stats()) for client in self._clients.values()]
        return web.json_response({"url": self.url, "ticks": self.ticks,
                                  "coalesced": self.coalesced, "clients": stats,
                                  "departed": [asdict(s) for s in self._departed]})

    async def _handle(self, request: web.Request) -> web.StreamResponse:
        if request.headers.get("Upgrade", "").lower() != "websocket":
            return await self._status(request)
        ws = web.WebSocketResponse(compress=False, max_msg_size=MAX_INCOMING,
                                   writer_limit=0, timeout=self.close_timeout)
        _limit_buffers(request.transport, self.unsent_limit)
        await ws.prepare(request)
        host, port = (request.transport.get_extra_info("peername") or ("?", "?"))[:2]
        peer = f"{host}:{port}"
        client = _Client(ws, request.transport, peer)
        sender = asyncio.get_running_loop().create_task(self._send(client, self._hello))
        self._clients[id(client)] = client
        log.info("websocket feed: %s connected", peer)
        try:
            async for message in ws:
                if message.type == WSMsgType.TEXT:
                    _take_ack(client, message.data)
                elif message.type == WSMsgType.ERROR:
                    client.state = "broken"
        finally:
            del self._clients[id(client)]
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await sender
            if client.state == "open":
                client.state = "closed"
            self._departed = [*self._departed[-99:], client.stats()]
            log.info("websocket feed: %s left (%s; %d sent, %d skipped)", peer,
                     client.state, client.sent, client.skipped)
        return ws

    async def _send(self, client: _Client, hello: str) -> None:
        """The client's sender: the hello, then always the newest frame, one at a time."""
        ws = client.ws
        try:
            await asyncio.wait_for(ws.send_str(hello), self.stall_timeout)
            while not ws.closed:
                await client.wake.wait()
                client.wake.clear()
                if client.pending is None or (client.pull and client.awaiting_ack):
                    continue
                (tick, message), client.pending = client.pending, None
                client.awaiting_ack = client.pull
                # writer_limit 0 and a zero high-water mark: this waits until the kernel
                # has taken the message, so a slow client holds up only its own sender
                await asyncio.wait_for(ws.send_str(message), self.stall_timeout)
                client.sent += 1
                client.last_tick = tick
        except TimeoutError:
            client.state = "stalled"
            log.warning("websocket feed: %s took nothing for %.1f s; dropped", client.peer,
                        self.stall_timeout)
            if client.transport is not None:
                client.transport.abort()
        except (ConnectionError, RuntimeError):  # it went away mid-send: the reader sees it
            if client.state == "open":
                client.state = "broken"

    async def _shutdown(self) -> None:
        async def close(client: _Client) -> None:
            try:
                await asyncio.wait_for(
                    client.ws.close(code=WSCloseCode.GOING_AWAY, message=b"server closing"),
                    self.close_timeout)
            except (TimeoutError, ConnectionError):
                if client.transport is not None:
                    client.transport.abort()

        await asyncio.gather(*(close(c) for c in list(self._clients.values())))
        if self._runner is not None:
            await self._runner.cleanup()


def _limit_buffers(transport: asyncio.Transport | None, unsent_limit: int) -> None:
    """Make every send wait until the kernel has taken it (a zero high-water mark), and
    let the kernel hold at most ``unsent_limit`` bytes not yet sent, where it can."""
    if transport is None:
        return
    transport.set_write_buffer_limits(high=0)
    lowat = getattr(socket, "TCP_NOTSENT_LOWAT", None)
    sock = transport.get_extra_info("socket")
    if lowat is not None and sock is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, lowat, unsent_limit)


def _take_ack(client: _Client, text: str) -> None:
    """An ``{"type": "ack"}`` from the client: pull mode, and the next frame may go."""
    try:
        kind = json.loads(text).get("type")
    except (ValueError, AttributeError):
        kind = None
    if kind != "ack":
        log.debug("websocket feed: %s sent something other than an ack", client.peer)
        return
    client.pull, client.awaiting_ack = True, False
    client.wake.set()

