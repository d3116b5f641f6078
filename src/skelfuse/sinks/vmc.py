"""Fused people to avatars over VMC (OSC over UDP): Unity (EVMC4U), Unreal, VSeeFace,
VirtualMotionCapture, whatever reads the Virtual Motion Capture protocol
(:mod:`skelfuse.animation.vmc` for what a frame holds).

One avatar per UDP port: the first person goes to ``PORT``, the next to ``PORT + 1``, up
to ``people`` of them. A person keeps their port while seen and for
:data:`RELEASE_SECONDS` after; a newcomer takes the lowest free port (ids in order when
several come at once).

**The same bytes from a live run and from its CSV.** Each frame is taken as the fused CSV
writes it (positions to the micrometre, times to the microsecond, people without an
estimate left out), so ``skelfuse stream FUSED.csv --vmc`` of a ``live --csv`` recording
sends exactly what ``live --vmc`` sent.
"""

from __future__ import annotations

import logging
import socket

import numpy as np

from ..errors import InputError
from ..io.fused_csv import TIME_FORMAT, as_written
from ..model.frames import FusedFrame
from ..model.skeletons import SkeletonDefinition
from .base import BaseSink

__all__ = ["DEFAULT_VMC", "RELEASE_SECONDS", "VmcSink", "parse_target"]

logger = logging.getLogger(__name__)

#: Where VMC goes unless told: VirtualMotionCapture's and VSeeFace's receiver port, here.
DEFAULT_VMC = "127.0.0.1:39539"
#: Seconds a person who is not seen keeps their port (a short loss of tracking does not
#: swap avatars).
RELEASE_SECONDS = 1.0


def parse_target(target: str) -> tuple[str, int]:
    """``HOST:PORT`` as ``(host, port)``; an :class:`InputError` says what is wrong."""
    host, colon, port = target.rpartition(":")
    if not colon or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise InputError(f"--vmc {target}: expected HOST:PORT, a port from 1 to 65535 "
                         f"(default {DEFAULT_VMC})")
    return host.strip("[]"), int(port)


class VmcSink(BaseSink):
    """Sends each tick's people as VMC frames to ``HOST:PORT`` (and the ports after it).

    Parameters
    ----------
    target:
        ``HOST:PORT`` (:data:`DEFAULT_VMC`).
    people:
        Avatars, one port each from ``PORT`` (default 1).

    Attributes
    ----------
    frames, bundles, sent_bytes, failed:
        VMC frames and datagrams sent, their bytes, and sends the network refused.
    """

    def __init__(self, target: str = DEFAULT_VMC, people: int = 1) -> None:
        self.host, self.port = parse_target(target)
        if not 1 <= people <= 65536 - self.port:
            raise InputError(f"--vmc-people {people}: from 1 to {65536 - self.port} from "
                             f"port {self.port}")
        self.people = people
        self.frames = self.bundles = self.sent_bytes = self.failed = 0
        self._socket: socket.socket | None = None
        self._encoder = None
        self._slots: dict[int, int] = {}
        self._last_seen: dict[int, float] = {}
        self._previous: dict[int, np.ndarray] = {}
        self._address: tuple | None = None

    def describe(self) -> str:
        """``udp://HOST:PORT`` (``…-LAST`` with several avatars)."""
        last = f"-{self.port + self.people - 1}" if self.people > 1 else ""
        return f"udp://{self.host}:{self.port}{last}"

    def open(self, skeleton: SkeletonDefinition, *, rate: float | None = None) -> None:
        from ..animation.rig import rig_for
        from ..animation.vmc import VmcEncoder

        try:
            family, kind, proto, _, address = socket.getaddrinfo(
                self.host, self.port, type=socket.SOCK_DGRAM)[0]
        except socket.gaierror as error:
            raise InputError(f"--vmc {self.host}:{self.port}: unknown host "
                             f"({error.strerror})") from None
        self._socket = socket.socket(family, kind, proto)
        self._address = address
        self._encoder = VmcEncoder(rig_for(skeleton))

    def _assign(self, time: float, ids: list[int]) -> None:
        for person in ids:
            self._last_seen[person] = time
        for person in [p for p, seen in self._last_seen.items()
                       if time - seen > RELEASE_SECONDS]:
            self._slots.pop(person, None)
            self._previous.pop(person, None)
            del self._last_seen[person]
        taken = set(self._slots.values())
        free = [s for s in range(self.people) if s not in taken]
        for person in ids:
            if person not in self._slots and free:
                self._slots[person] = free.pop(0)

    def write(self, frame: FusedFrame) -> None:
        from ..animation.vmc import continue_pose

        positions = np.asarray(frame.positions, np.float64)
        estimated = np.isfinite(positions).all(axis=-1).any(axis=-1)
        if not estimated.any():
            return
        time = float(as_written(np.array(frame.time), TIME_FORMAT))
        ids = np.asarray(frame.person_ids)[estimated].tolist()
        order = np.argsort(ids, kind="stable")
        positions = as_written(positions[estimated][order])
        ids = [ids[i] for i in order]
        self._assign(time, ids)
        for person, joints in zip(ids, positions, strict=True):
            slot = self._slots.get(person)
            if slot is None:
                continue
            pose = continue_pose(self._encoder.poses(joints), self._previous.get(person))
            self._previous[person] = pose
            self._send(self._encoder.encode(pose, time), slot)
            self.frames += 1

    def _send(self, datagrams: list[bytes], slot: int) -> None:
        address = (self._address[0], self.port + slot, *self._address[2:])
        for datagram in datagrams:
            try:
                self._socket.sendto(datagram, address)
            except OSError as error:  # nobody listening (ICMP), a full buffer: go on
                if not self.failed:
                    logger.warning("VMC to %s:%d: %s", self.host, self.port + slot, error)
                self.failed += 1
                continue
            self.bundles += 1
            self.sent_bytes += len(datagram)

    def close(self, error: BaseException | None = None) -> None:
        if self._socket is not None:
            self._socket.close()
            self._socket = None
