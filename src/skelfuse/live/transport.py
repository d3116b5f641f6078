"""The small interface between the live parts and their network: publish a camera, find
cameras, read one, tell the time.

:mod:`skelfuse.live.lsl` implements it over Lab Streaming Layer; a test or another network
can stand in with anything that has these methods. Every call the hub makes in its tick
loop (``pull``, ``clock``) returns at once; only :meth:`Transport.open` may wait (the hub's
discovery thread calls it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .layout import Description

__all__ = ["Found", "Inlet", "Outlet", "Transport"]


@dataclass(frozen=True)
class Found:
    """A stream discovery saw.

    Attributes
    ----------
    name, source_id, uid:
        The stream's name (the camera's name), its device's stable id ("" when it gives
        none) and the id of this one outlet (a restarted node has a new one).
    channels:
        Channels per sample.
    rate:
        Nominal samples per second (0: irregular).
    host:
        The machine it runs on.
    handle:
        The transport's own object for :meth:`Transport.open`.
    """

    name: str
    source_id: str
    uid: str
    channels: int
    rate: float
    host: str
    handle: object = None

    @property
    def key(self) -> str:
        """What identifies the device: its source id, else its name."""
        return self.source_id or self.name


class Outlet(Protocol):
    """One published stream."""

    def push(self, sample: np.ndarray, timestamp: float) -> None:
        """Send one ``(C,)`` float32 sample stamped ``timestamp`` (seconds, this machine's
        :meth:`Transport.clock`)."""

    def close(self) -> None:
        """Stop publishing."""


class Inlet(Protocol):
    """One stream being read."""

    #: The stream's full description (XML, as :func:`~skelfuse.live.layout.parse_layout`
    #: reads it).
    xml: str

    def pull(self) -> tuple[np.ndarray, np.ndarray]:
        """Every sample received since the last call, at once: ``(n, C)`` values and
        ``(n,)`` timestamps, seconds on the sender's clock."""

    def clock_offset(self) -> float | None:
        """Seconds to add to the sender's timestamps to put them on this machine's clock
        (the transport's latest estimate), or None while there is none."""

    def close(self) -> None:
        """Stop reading."""


class Transport(Protocol):
    """A network of camera streams."""

    def clock(self) -> float:
        """This machine's clock, seconds (monotonic)."""

    def outlet(self, name: str, source_id: str, description: Description, rate: float
               ) -> Outlet:
        """Publish a camera stream named ``name``."""

    def discover(self) -> list[Found]:
        """The camera streams visible now (returns at once)."""

    def open(self, found: Found) -> Inlet:
        """Start reading ``found``; may wait up to a second or two for its description and
        first clock estimate. Raises :class:`OSError` when the stream has gone."""
