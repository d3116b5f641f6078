"""The hub's fused output as a MoCap stream named ``skelfuse`` (INTERFACES.md, "Fused
stream"): the camera stream's description in the world frame (metres, y up), one slot per
person, the person's stable id in the slot's ``BodyId`` channel, each sample stamped with
the instant it stands for on the hub's clock."""

from __future__ import annotations

import numpy as np

from ..model.frames import CameraFrame, FusedFrame
from ..model.skeletons import SkeletonDefinition
from ..sinks.base import BaseSink
from .layout import describe, encode
from .transport import Transport

__all__ = ["FusedStreamSink"]


class FusedStreamSink(BaseSink):
    """Publishes fused frames on ``transport`` as the stream ``name``, with ``slots``
    person slots. A person keeps the slot first given to them while they are present; a
    slot is freed when its person leaves. Ids on the wire are the person id + 1 (0 is an
    empty slot)."""

    def __init__(self, transport: Transport, slots: int, name: str = "skelfuse",
                 source_id: str = "skelfuse-hub") -> None:
        self.transport, self.slots, self.name, self.source_id = transport, slots, name, source_id
        self._outlet = None
        self._slot_of: dict[int, int] = {}
        self.written = 0

    def open(self, skeleton: SkeletonDefinition, *, rate: float | None = None) -> None:
        description = describe(skeleton, self.slots, manufacturer="skelfuse", model="hub",
                               coordinates="world")
        self.layout = description.layout(self.name)
        self._outlet = self.transport.outlet(self.name, self.source_id, description,
                                             rate or 0.0)
        self._joints = skeleton.n_joints

    def write(self, frame: FusedFrame) -> None:
        present = [int(p) for p in frame.person_ids]
        for person in [p for p in self._slot_of if p not in present]:
            del self._slot_of[person]
        positions = np.full((self.slots, self._joints, 3), np.nan)
        ids = np.full(self.slots, -1, np.int64)
        for row, person in enumerate(present):
            slot = self._slot_of.get(person)
            if slot is None:
                free = sorted(set(range(self.slots)) - set(self._slot_of.values()))
                if not free:
                    continue  # more people than slots: the newest wait for a free slot
                slot = self._slot_of[person] = free[0]
            positions[slot] = frame.positions[row]
            ids[slot] = person + 1
        states = np.where(np.isfinite(positions).all(axis=2), 2, 0).astype(np.uint8)
        self._outlet.push(encode(self.layout, CameraFrame(positions, states, ids)), frame.time)
        self.written += 1

    def close(self, error: BaseException | None = None) -> None:
        if self._outlet is not None:
            self._outlet.close()
            self._outlet = None
