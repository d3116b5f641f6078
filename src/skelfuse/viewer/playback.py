"""A recording fused as it is watched: the frames a viewer shows, and re-fusing after a change.

:class:`Player` holds a recording (its camera streams, calibration and ground truth where it
has one) and a :class:`~skelfuse.fusion.fuser.Fuser`. It fuses ticks only as far as the
frame asked for (:meth:`Player.frame`), a block at a time through
:meth:`~skelfuse.fusion.fuser.Fuser.advance` (the online code path, the fixed lag
included), keeps every fused tick it has made, and keeps a
:class:`~skelfuse.fusion.fuser.Checkpoint` every few ticks. A new configuration set at frame
``k`` (:meth:`Player.retune`) holds from tick ``k`` on: the fuser goes back to the last
checkpoint at or before ``k``, fuses up to ``k`` as before, changes its configuration
(``Fuser.set_config``: tracks kept) and fuses on from there; the frames before ``k`` stay as
they were.

Everything here is numpy: positions in metres, world frame; no viewer library is imported.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from ..fusion.config import FusionConfig
from ..fusion.fuser import Checkpoint, Fuser
from ..fusion.state import needed_bytes
from ..model.calibration import Calibration
from ..model.recording import PoseSequence
from ..model.skeletons import SkeletonDefinition, joint_mapping
from ..sinks.base import frames_of
from ..sync.framesets import frames_for_ticks
from ..sync.grid import tick_grid
from ..sync.match import default_tolerance, match_frames

__all__ = ["CameraView", "FrameView", "Player", "camera_view", "frame_error_mm"]

#: Ticks fused per call of the fuser while catching up (a fraction of a second of work).
BLOCK = 256
#: Memory the checkpoints of one recording may take, bytes.
CHECKPOINT_BYTES = 256 * 2**20
#: Fewest ticks between checkpoints: a change re-fuses at most this many ticks (or more,
#: where the filter state is large) before it takes effect.
CHECKPOINT_EVERY = 64


@dataclass
class CameraView:
    """One camera's skeletons at one tick, in the world frame.

    ``positions`` ``(B, J_c, 3)`` metres (NaN where absent), ``states`` ``(B, J_c)`` uint8
    (0 not tracked, 1 inferred, 2 tracked), ``skeleton`` the camera's own.
    """

    positions: np.ndarray
    states: np.ndarray
    skeleton: SkeletonDefinition


@dataclass
class FrameView:
    """What a viewer draws for one tick.

    Attributes
    ----------
    index:
        The tick's index (-1 live).
    time:
        Seconds, world clock.
    cameras:
        Camera name -> :class:`CameraView` (cameras with no frame at the tick absent).
    fused:
        ``(N, J, 3)`` metres, world frame, the fused people present (NaN joints not
        estimated); ``fused_ids`` ``(N,)`` their ids.
    truth:
        ``(P, J_t, 3)`` metres, world frame, the ground truth's people at the tick, or None.
    """

    index: int
    time: float
    cameras: dict[str, CameraView]
    fused: np.ndarray
    fused_ids: np.ndarray
    truth: np.ndarray | None = None


def camera_view(calibration: Calibration, name: str, positions: np.ndarray,
                states: np.ndarray, body_ids: np.ndarray,
                skeleton: SkeletonDefinition) -> CameraView | None:
    """Camera ``name``'s frame (``(B, J_c, 3)`` metres in its own frame, states, body ids)
    as a :class:`CameraView` of the bodies it reports, in the world; None when it reports
    none."""
    present = np.asarray(body_ids) >= 0
    if not present.any():
        return None
    world = calibration.camera(name).to_world(np.asarray(positions, np.float64)[present])
    return CameraView(world, np.asarray(states)[present], skeleton)


def frame_error_mm(fused: np.ndarray, truth: np.ndarray, source_index: np.ndarray) -> float:
    """Mean per-joint position error, mm, of one tick: each true person ``(P, J_t, 3)``
    against the fused person ``(N, J, 3)`` nearest it, over the joints both skeletons name
    (``source_index``: the fused joint of each truth joint, -1 none, a
    :class:`~skelfuse.model.skeletons.JointMapping`'s) and both hold. NaN when there is
    nothing to compare."""
    if fused.shape[0] == 0 or truth.shape[0] == 0:
        return float("nan")
    have = source_index >= 0
    estimate = np.full((fused.shape[0], truth.shape[1], 3), np.nan)
    estimate[:, have] = fused[:, source_index[have]]
    errors = []
    for person in truth:
        distance = np.linalg.norm(estimate - person[np.newaxis], axis=-1)  # (N, J_t)
        counted = np.isfinite(distance)
        if not counted.any():
            continue
        mean = np.where(counted.any(axis=1),
                        np.nansum(distance, axis=1) / np.maximum(counted.sum(axis=1), 1),
                        np.inf)
        errors.append(float(mean.min()))
    return 1e3 * float(np.mean(errors)) if errors else float("nan")


class Player:
    """A recording fused on demand (see the module).

    Parameters
    ----------
    source:
        The cameras (a :class:`~skelfuse.io.source.RecordingSource`).
    calibration:
        Every camera's extrinsic and clock offset.
    config:
        The fusion parameters to start with.
    truth:
        Ground truth, world frame, or None.
    fused:
        A fused result to show instead of fusing (``skelfuse view --fused``), or None:
        :meth:`retune` is then refused.
    """

    def __init__(self, source, calibration: Calibration, config: FusionConfig, *,
                 truth: PoseSequence | None = None, fused: PoseSequence | None = None) -> None:
        self.streams = source.streams()
        self.cameras = [s.name for s in self.streams]
        self.calibration = calibration
        self.fuser = Fuser(self.cameras, [s.skeleton for s in self.streams], calibration,
                           config)
        self.skeleton = self.fuser.skeleton if fused is None else fused.skeleton
        self.offsets = [calibration.camera(name).time_offset for name in self.cameras]
        self.tolerances = [default_tolerance(s.timestamps) for s in self.streams]
        self.times = tick_grid(self.streams, self.offsets, config.rate)
        self.truth = truth
        self.given = fused
        # the truth's and a given result's sample for each tick (-1: none), within half
        # their own period
        self._truth_index = None if truth is None else match_frames(truth.timestamps,
                                                                     self.times)
        self._given_index = None if fused is None else match_frames(fused.timestamps,
                                                                     self.times)
        self._truth_joints = None if truth is None else joint_mapping(
            self.skeleton, truth.skeleton).source_index
        self.config = config  # the newest configuration set (what a viewer's panel shows)
        self._lock = threading.RLock()
        self._frames: list[tuple[np.ndarray, np.ndarray] | None] = [None] * self.times.size
        self._done = 0  # ticks [0, done) are final
        self._next = 0  # the next tick the fuser takes
        self._changes: dict[int, FusionConfig] = {}  # tick -> the configuration from it on
        self._checkpoints: dict[int, tuple[Checkpoint, int]] = {}
        self._every = CHECKPOINT_EVERY
        self._errors = np.full(self.times.size, np.nan)  # mm per tick, where known
        self._mirrored: dict[int, dict[str, float | None]] = {}  # tick -> shares then
        # each camera's frame at each tick (-1: none), and the ticks it had none for so
        # far, for its status
        self._matched = [match_frames(s.timestamps, self.times, o, t) for s, o, t in
                         zip(self.streams, self.offsets, self.tolerances, strict=True)]
        self._missing = [np.cumsum(matched < 0) for matched in self._matched]
        if fused is None:
            self._plan_checkpoints(config)
            self._checkpoints[0] = (self.fuser.checkpoint(), 0)
        elif truth is not None:  # a given result is judged against the truth at once
            for index in range(len(self)):
                self._judge(index, *self._fused_at(index))

    # ----- what there is ----------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.times.size)

    @property
    def fused_ticks(self) -> int:
        """Ticks fused so far (their frames are final)."""
        return len(self) if self.given is not None else self._done

    def running_error_mm(self, upto: int) -> float:
        """Mean of the per-tick errors against the ground truth over ticks ``[0, upto]``
        fused so far, mm (NaN without a truth)."""
        errors = self._errors[:upto + 1]
        errors = errors[np.isfinite(errors)]
        return float(errors.mean()) if errors.size else float("nan")

    def camera_status(self, index: int, view: FrameView | None = None) -> list[dict]:
        """Each camera's status at tick ``index`` (the keys of the live hub's status):
        whether it has a frame there, its frame rate, the ticks so far it had no frame
        for, the share of its reported joints tracked, the share of the people it sees
        mirrored (as of the last tick fused by then) and its clock offset (ms)."""
        mirrored = {}
        before = [k for k in self._mirrored if k <= index + 1]
        if before:
            mirrored = self._mirrored[max(before)]
        rows = []
        for stream, matched, missing, offset in zip(self.streams, self._matched, self._missing,
                                                    self.offsets, strict=True):
            camera = None if view is None else view.cameras.get(stream.name)
            tracked = None
            if camera is not None and camera.states.size:
                tracked = float((camera.states >= 2).mean())
            rows.append({"camera": stream.name,
                         "state": "frame" if matched[index] >= 0 else "none",
                         "rate": (stream.n_frames - 1) / stream.duration()
                         if stream.n_frames > 1 and stream.duration() > 0 else None,
                         "latency_ms": None, "dropped": int(missing[index]),
                         "tracked": tracked, "mirrored": mirrored.get(stream.name),
                         "offset_ms": 1e3 * offset})
        return rows

    def frame_error_mm(self, index: int) -> float:
        """Tick ``index``'s error against the ground truth, mm (NaN: unknown)."""
        return float(self._errors[index])

    # ----- frames -----------------------------------------------------------------------
    def frame(self, index: int, *, budget: int | None = None) -> FrameView | None:
        """Tick ``index`` as a viewer draws it, fusing up to it first; with ``budget``
        (ticks), fuse at most that many now and return None if tick ``index`` is not fused
        yet (call again: the work goes on from where it stopped)."""
        index = int(np.clip(index, 0, len(self) - 1))
        if self.given is None and not self._fuse_to(index, budget):
            return None
        positions, ids = self._fused_at(index)
        return FrameView(index, float(self.times[index]), self._cameras_at(index), positions,
                         ids, self._truth_at(index))

    def _fused_at(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        if self.given is not None:
            k = self._given_index[index]
            if k < 0:
                return np.zeros((0, self.skeleton.n_joints, 3)), np.zeros(0, np.int64)
            positions = self.given.positions[k]
            present = np.isfinite(positions).any(axis=(1, 2))
            return positions[present], self.given.person_ids[present]
        return self._frames[index]

    def _cameras_at(self, index: int) -> dict[str, CameraView]:
        raw = frames_for_ticks(self.streams, self.times[index:index + 1], self.offsets,
                               self.tolerances)
        views = {}
        for c, name in enumerate(self.cameras):
            view = camera_view(self.calibration, name, raw.positions[c][0], raw.states[c][0],
                               raw.body_ids[c][0], raw.skeletons[c])
            if view is not None:
                views[name] = view
        return views

    def _truth_at(self, index: int) -> np.ndarray | None:
        """The true people at tick ``index`` (None: no truth there)."""
        k = -1 if self.truth is None else self._truth_index[index]
        if k < 0:
            return None
        positions = self.truth.positions[k]
        return positions[np.isfinite(positions).any(axis=(1, 2))]

    # ----- fusing -----------------------------------------------------------------------
    def _fuse_to(self, index: int, budget: int | None) -> bool:
        """Fuse until tick ``index`` is final (or ``budget`` ticks are spent); whether it
        is."""
        with self._lock:
            spent = 0
            while self._done <= index:
                if budget is not None and spent >= budget:
                    return False
                spent += self._fuse_block()
            return True

    def _fuse_block(self) -> int:
        """Fuse the next block of ticks (up to a checkpoint or a change); ticks taken."""
        start = self._next
        if start >= len(self):  # every tick is in: the one held for the lag comes out
            self._store(self.fuser.flush_all())
            self._done = len(self)
            return 1
        if start in self._changes:
            self.fuser.set_config(self._changes[start])
        stops = [len(self), start + BLOCK, (start // self._every + 1) * self._every]
        stops += [k for k in self._changes if k > start]
        stop = min(stops)
        chunks = self.fuser.advance(self.streams, self.times[start:stop], self.offsets,
                                    self.tolerances)
        self._next = stop
        self._store(frame for chunk in chunks for frame in frames_of(chunk))
        self._mirrored[stop - 1] = self.fuser.mirrored_shares()
        if stop % self._every == 0:
            self._checkpoints[stop] = (self.fuser.checkpoint(), self._done)
        return stop - start

    def _store(self, frames) -> None:
        """Keep each final tick (``FusedFrame``s, in tick order)."""
        for frame in frames:
            self._keep(np.asarray(frame.positions), np.asarray(frame.person_ids))

    def _keep(self, positions: np.ndarray, ids: np.ndarray) -> None:
        index = self._done
        estimated = np.isfinite(positions).any(axis=(1, 2))
        positions, ids = positions[estimated].copy(), ids[estimated].copy()
        self._frames[index] = (positions, ids)
        self._judge(index, positions, ids)
        self._done += 1

    def _judge(self, index: int, positions: np.ndarray, ids: np.ndarray) -> None:
        """Tick ``index``'s error against the truth, where there is one."""
        truth = self._truth_at(index)
        if truth is not None:
            self._errors[index] = frame_error_mm(positions, truth, self._truth_joints)

    # ----- retuning ---------------------------------------------------------------------
    def retune(self, index: int, config: FusionConfig) -> None:
        """Fuse with ``config`` from tick ``index`` on (every later change is dropped); the
        ticks before stay as they were. Takes effect at the next :meth:`frame`."""
        from ..fusion.memory import check_memory

        if self.given is not None:
            raise ValueError("this player shows a given fused result; it does not fuse")
        check_memory(*needed_bytes(config, self.fuser.skeleton, len(self.cameras)))
        index = int(np.clip(index, 0, len(self) - 1))
        with self._lock:
            self.config = config
            self._changes = {k: c for k, c in self._changes.items() if k < index}
            self._changes[index] = config
            self._plan_checkpoints(config)
            if self._next > index:
                start = max(k for k in self._checkpoints if k <= index)
                checkpoint, done = self._checkpoints[start]
                self.fuser.restore(checkpoint)
                self._checkpoints = {k: v for k, v in self._checkpoints.items() if k <= start}
                self._next, self._done = start, done
                self._errors[done:] = np.nan
                self._mirrored = {k: v for k, v in self._mirrored.items() if k < start}

    def _plan_checkpoints(self, config: FusionConfig) -> None:
        """Ticks between checkpoints: all of them within :data:`CHECKPOINT_BYTES`."""
        size = needed_bytes(config, self.fuser.skeleton, len(self.cameras))[0]
        count = max(1, CHECKPOINT_BYTES // max(size, 1))
        # (checkpoints already taken off the new spacing stay usable where they are)
        self._every = max(CHECKPOINT_EVERY, -(-len(self) // count))

