"""The hub's side of one camera stream: its inlet, layout and clock, what it delivered, and
whether it is alive.

A camera is keyed by its device (source id, else name). It is *waiting* until its first
sample, *live* while samples keep coming, and *lost* once none came for the stall timeout
(the hub's own timer: LSL never reports a node that froze or died). A lost camera's
stream may come back (a restarted node: a new outlet of the same device), and is then
re-admitted.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..model.frames import CameraFrame
from ..model.skeletons import JointMapping, map_joints
from .layout import StreamLayout, decode
from .transport import Found, Inlet

__all__ = ["CLOCK_LIMIT", "STALL", "HubCamera"]

#: Seconds of silence after which a camera counts as lost.
STALL = 0.2
#: A sample stamped further than this (seconds) from the hub's clock is dropped and counted.
CLOCK_LIMIT = 1.0
#: Seconds over which rates, latencies and shares are averaged for the status.
WINDOW = 1.0


@dataclass
class Counts:
    """What one camera delivered so far (counts of samples)."""

    received: int = 0
    off_clock: int = 0
    bad_values: int = 0
    lost: int = 0
    readmitted: int = 0


@dataclass
class HubCamera:
    """One camera stream the hub reads.

    Attributes
    ----------
    name:
        The camera (the stream's name, the calibration's key).
    found:
        The stream as discovery saw it.
    inlet, layout:
        How it is read.
    mapping:
        Carries the stream's joints onto the skeleton the fuser expects of this camera
        (None when they are the same).
    """

    name: str
    found: Found
    inlet: Inlet
    layout: StreamLayout
    mapping: JointMapping | None = None
    state: str = "waiting"
    counts: Counts = field(default_factory=Counts)
    offset: float | None = None
    last_sample: float = -math.inf
    _recent: deque = field(default_factory=lambda: deque(maxlen=4096))

    def read(self, now: float) -> list[CameraFrame]:
        """Every frame received since the last call, stamped on the hub's clock (seconds),
        those more than :data:`CLOCK_LIMIT` off ``now`` dropped and counted."""
        values, stamps = self.inlet.pull()
        offset = self.inlet.clock_offset()
        if offset is not None:
            self.offset = offset
        if not len(stamps):
            return []
        self.counts.received += len(stamps)
        if self.offset is None:  # no clock estimate yet: these cannot be placed
            self.counts.off_clock += len(stamps)
            return []
        self.last_sample = now
        hub_times = stamps + self.offset
        near = np.abs(hub_times - now) <= CLOCK_LIMIT
        self.counts.off_clock += int((~near).sum())
        if not near.any():
            return []
        positions, states, ids, bad = decode(self.layout, values[near])
        hub_times = hub_times[near]
        self.counts.bad_values += int((bad > 0).sum())
        if self.mapping is not None:  # the whole block at once
            positions, states = map_joints(positions, states, self.mapping)
        bodies = np.count_nonzero(ids >= 0, axis=1)
        tracked = np.count_nonzero(states == 2, axis=(1, 2))  # empty slots hold 0s
        joints = bodies * states.shape[2]
        with np.errstate(invalid="ignore", divide="ignore"):
            shares = np.where(joints > 0, tracked / joints, np.nan)
        self._recent.extend(zip([now] * len(ids), hub_times.tolist(), bodies.tolist(),
                                shares.tolist(), strict=True))
        return [CameraFrame(positions[i], states[i], ids[i], float(hub_times[i]))
                for i in range(len(ids))]

    def check(self, now: float, stall: float = STALL) -> str | None:
        """Update the state by ``now``; returns ``"lost"`` or ``"live"`` when it changes."""
        silent = now - self.last_sample > stall
        if self.state == "live" and silent:
            self.state = "lost"
            self.counts.lost += 1
            return "lost"
        if self.state in ("waiting", "lost") and not silent:
            if self.state == "lost":
                self.counts.readmitted += 1
            self.state = "live"
            return "live"
        return None

    def summary(self, now: float) -> dict:
        """The status of this camera over the last second: rate (frames/s), latency
        (ms from capture to arrival, median), bodies, tracked share, clock offset (ms)."""
        while self._recent and self._recent[0][0] < now - WINDOW:
            self._recent.popleft()
        recent = list(self._recent)
        latency = [1e3 * (arrived - captured) for arrived, captured, _, _ in recent]
        shares = [share for *_, share in recent if math.isfinite(share)]
        return {
            "camera": self.name, "state": self.state,
            "rate": len(recent) / WINDOW,
            "latency_ms": float(np.median(latency)) if latency else None,
            "bodies": recent[-1][2] if recent else 0,
            "tracked": float(np.mean(shares)) if shares else None,
            "offset_ms": None if self.offset is None else 1e3 * self.offset,
            **vars(self.counts),
        }
