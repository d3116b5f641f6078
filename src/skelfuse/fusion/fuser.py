"""The fusion pipeline: ``Fuser.step(frameset)`` online, ``Fuser.run(recording)`` offline.

Both prepare observations with the same vectorised stages (:mod:`skelfuse.fusion.observe`)
and advance the same compiled tick loop (:func:`skelfuse.fusion.kernel.ticks.fuse_ticks`):
online with one tick per call, offline (``Fuser.chunks``) a chunk of ticks per call, the
state carried between calls. Tests hold online, offline and any chunking equal. What the
offline path adds after the tick loop (the fixed lag, a Rauch–Tung–Striebel smoother, the
baselines' smoothing) is :mod:`skelfuse.fusion.offline`.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..io.source import RecordingSource
from ..model.calibration import Calibration
from ..model.frames import CameraFrame, FusedFrame
from ..model.recording import PoseSequence, Recording
from ..model.skeletons import SkeletonDefinition, get_skeleton
from ..sync.synchroniser import Synchroniser
from . import state
from .config import FusionConfig
from .flips import mirror_before_flips, reaches_back, young_flips
from .lengths import recording_lengths_pass
from .observe import (
    Observations,
    frames_for_ticks,
    frames_from_frameset,
    fused_skeleton,
    observations,
    tick_grid,
)
from .offline import FusedChunk, PoseCollector, PostProcess

__all__ = ["CHUNK_BYTES", "Checkpoint", "FusedFrame", "Fuser", "fuse_recording"]

#: Offline, ticks are fused in chunks of about this many bytes of observations and output.
CHUNK_BYTES = 24 * 2**20


@dataclass(frozen=True)
class Checkpoint:
    """A fuser's whole running state at one moment (:meth:`Fuser.checkpoint`): the filter
    state, the tick held for the fixed lag and the configuration."""

    state: object
    online: PostProcess
    config: FusionConfig


class Fuser:
    """Fuses the cameras of one rig into one skeleton per person.

    Parameters
    ----------
    cameras:
        Camera names, in a fixed order.
    skeletons:
        Each camera's skeleton definition (or name).
    calibration:
        Extrinsics (and clock offsets) of every camera; a camera missing from it is an error.
    config:
        All parameters (:class:`~skelfuse.fusion.config.FusionConfig`).
    skeleton:
        The fused skeleton; default: the cameras' own if they share one, else Kinect v2.
    """

    def __init__(
        self,
        cameras: Sequence[str],
        skeletons: Sequence[SkeletonDefinition | str],
        calibration: Calibration,
        config: FusionConfig | None = None,
        skeleton: SkeletonDefinition | str | None = None,
    ) -> None:
        self.config = FusionConfig() if config is None else config
        self.cameras = list(cameras)
        self.camera_skeletons = [get_skeleton(s) for s in skeletons]
        for name in self.cameras:
            calibration.camera(name)  # a clear error for a camera the calibration lacks
        self.calibration = calibration
        self.skeleton = (fused_skeleton(self.camera_skeletons) if skeleton is None
                         else get_skeleton(skeleton))
        self._check_memory()
        self._topology, self._params = state.kernel_inputs(self.skeleton, self.config)
        self.reset()

    # ----- state ------------------------------------------------------------------------
    def _check_memory(self) -> None:
        """Refuse settings whose state cannot fit in memory, before allocating it."""
        from .memory import check_memory

        check_memory(*state.needed_bytes(self.config, self.skeleton, len(self.cameras)))

    def reset(self) -> None:
        """Forget everyone: the next tick starts afresh."""
        self._state = state.allocate(self.config, self.skeleton, len(self.cameras))
        self._online = PostProcess(self.config, self.skeleton, smooth=False)
        self._flushed: list[FusedFrame] = []  # held ticks flush() has yet to hand over
        self._sync: Synchroniser | None = None

    def set_config(self, config: FusionConfig) -> None:
        """Retune the running fuser: the next tick uses ``config``, and every person, id,
        label and filter state is kept wherever the change allows (noise, gates, rule,
        constraints on or off, labels and mirror flags, particle count: all of them; a new
        motion model starts only the velocities afresh; see :func:`state.retune`). A change
        of the filter kind or of the fixed lag drops the one tick held for the lag."""
        old = self.config
        if config == old:
            return
        from .memory import check_memory

        check_memory(*state.needed_bytes(config, self.skeleton, len(self.cameras)))
        self._state = state.retune(self._state, old, config, self.skeleton, len(self.cameras))
        self.config = config
        self._topology, self._params = state.kernel_inputs(self.skeleton, config)
        if (config.filter.kind, config.filter.fixed_lag) != (old.filter.kind,
                                                             old.filter.fixed_lag):
            self._online = PostProcess(config, self.skeleton, smooth=False)
        else:
            self._online.config = config

    def checkpoint(self) -> Checkpoint:
        """A copy of everything the next tick depends on; :meth:`restore` goes back to it
        (a viewer re-fusing a recording from the frame being looked at)."""
        return Checkpoint(state.copy_state(self._state), self._online.copy(), self.config)

    def restore(self, checkpoint: Checkpoint) -> None:
        """Go back to ``checkpoint`` (taken from this fuser): the next tick is fused as it
        was after the checkpoint's tick, with its configuration. The checkpoint stays
        usable."""
        if checkpoint.config != self.config:
            self.config = checkpoint.config
            self._topology, self._params = state.kernel_inputs(self.skeleton, self.config)
        self._state = state.copy_state(checkpoint.state)
        self._online = checkpoint.online.copy()

    def learned_bone_lengths(self) -> dict[int, np.ndarray]:
        """Person id -> ``(J-1,)`` learned bone lengths in metres (0 where not yet learned)."""
        return state.learned_bone_lengths(self._state)

    def people_seen(self, since: float) -> int:
        """How many people a camera has reported at or after world time ``since`` (seconds);
        a person the filter only predicts (gone from every camera's view, for up to
        ``filter.max_prediction``) is not counted."""
        return state.people_seen(self._state, since)

    def mirrored_shares(self) -> dict[str, float | None]:
        """Camera -> the share of the people it reports now whose left and right it has
        swapped (a camera behind them); None where it reports nobody."""
        return dict(zip(self.cameras, state.mirrored_shares(self._state, len(self.cameras)),
                        strict=True))

    def rescued_share(self) -> float:
        """Particle filter: the share of measured joint updates since the last reset whose
        cloud was redrawn from the Gaussian posterior (``particles.rescue_ess``); NaN for
        other filters or before any update."""
        return state.rescued_share(self._state)

    # ----- online -----------------------------------------------------------------------
    def step(self, time: float, frameset: Mapping[str, CameraFrame | None]
             ) -> FusedFrame | None:
        """Fuse one tick: each camera's frame (or None when it has none) at world time
        ``time`` (seconds). Returns the fused frame that is final now, or None: with the
        one-frame fixed lag (the default) each step returns the tick before it, smoothed with
        this tick's measurements, so the first step returns None; :meth:`flush` returns the
        last. The same post-processing as :meth:`run` (the lag, the Holt and One Euro
        baselines), so a session of steps gives exactly what ``run`` gives with bone lengths
        learned as they come (``constraints.lengths = "running"``: online there is no whole
        recording to learn them from first)."""
        raw = frames_from_frameset(time, frameset, self.cameras, self.camera_skeletons)
        ready = list(self._fuse_block(raw, self._online))
        return _frame(ready[0]) if ready else None

    def advance(self, streams: Sequence, ticks: np.ndarray, offsets: Sequence[float],
                tolerances: Sequence[float] | None = None) -> list[FusedChunk]:
        """Fuse the ticks ``ticks`` (``(K,)`` seconds, world clock, a run of a recording's
        :func:`~skelfuse.sync.grid.tick_grid`) of ``streams`` (camera streams in the fuser's
        camera order; ``offsets`` their clock offsets) and go on from there: the online
        path (what :meth:`step` does a tick at a time, the fixed lag included), a chunk of
        ticks per call. Returns the chunks now final: with the lag, the tick before the
        first and all but the last."""
        raw = frames_for_ticks(streams, ticks, offsets, tolerances)
        return list(self._fuse_block(raw, self._online))

    def _fuse_block(self, raw, post: PostProcess, flips: list | None = None
                    ) -> Iterator[FusedChunk]:
        """The stages after sync for a block of framesets, through ``post`` (one tick per
        call of the tick loop where ``post`` needs the bone lengths of every tick);
        ``flips``, if given, gets each swap of a settling person's estimate as a whole
        that the tick loop made, as ``(tick time, person id, age)``."""
        prepared = observations(raw, self.calibration, self.skeleton, self.config)
        parts = [prepared] if not post.tick_by_tick else [
            prepared.tick(k) for k in range(prepared.tick_times.shape[0])]
        for part in parts:
            out = self._advance(part, store=post.needs_states)
            if flips is not None:
                for k, slot in zip(*np.nonzero(reaches_back(out.flipped, self.config)),
                                   strict=True):
                    flips.append((float(part.tick_times[k]), int(out.person_ids[k, slot]),
                                  int(out.flipped[k, slot])))
            learned = self._state.bones.learned if post.tick_by_tick else None
            yield from post.push(part.tick_times, out.positions, out.person_ids, out.lagged,
                                 out.lagged_ids, _stored(out), out.spreads,
                                 out.lagged_spreads, learned, out.flipped)

    def listen(self, **options) -> Synchroniser:
        """Start taking camera frames one at a time (:meth:`push`, :meth:`poll`): a
        :class:`~skelfuse.sync.synchroniser.Synchroniser` with this fuser's cameras and the
        calibration's clock offsets, ticking at ``config.rate`` (30 Hz when that is 0, the
        cameras' own, which live has no recording to read from) unless ``options`` (the
        synchroniser's keywords: ``period``, ``deadline``, ``tolerances`` ...) say otherwise.
        Returns it, for its counters."""
        if "period" not in options and "rate" not in options:
            options["rate"] = self.config.rate or 30.0
        self._sync = Synchroniser.from_calibration(self.cameras, self.calibration, **options)
        return self._sync

    def push(self, camera: str, frame: CameraFrame) -> None:
        """One camera's frame as it arrives, stamped (``frame.time``) on the camera's own
        clock: the fuser applies the calibration's clock offset and groups frames into
        ticks (late, out of order or from a dead camera: see :meth:`listen`)."""
        if self._sync is None:
            self.listen()
        self._sync.push(camera, frame)

    def poll(self, now: float) -> list[FusedFrame]:
        """Fuse every tick that is due by world time ``now`` (seconds): the fused frames
        that are final, in order (see :meth:`step`)."""
        if self._sync is None:
            return []
        return self._fuse_due(self._sync.due(now))

    def finish(self) -> list[FusedFrame]:
        """End of a live session: fuse every tick still waiting, then flush the lag."""
        frames = []
        if self._sync is not None:
            frames = self._fuse_due(self._sync.flush())
            self._sync = None
        return frames + self.flush_all()

    def _fuse_due(self, ticks) -> list[FusedFrame]:
        """Step through the synchroniser's ``(time, frameset)`` ticks; the final frames."""
        return [frame for time, frameset in ticks
                if (frame := self.step(time, frameset)) is not None]

    def flush(self) -> FusedFrame | None:
        """A tick still held for the fixed lag (smoothed with the ticks after it, if any),
        or None when none is left: call it until it returns None at the end of a live
        session (one tick with the one-frame lag, up to ``fixed_lag`` with a longer one)."""
        if not self._flushed:
            self._flushed = [_frame(chunk) for chunk in self._online.flush()]
            self._online = PostProcess(self.config, self.skeleton, smooth=False)
        return self._flushed.pop(0) if self._flushed else None

    def flush_all(self) -> list[FusedFrame]:
        """Every tick still held for the fixed lag, in order (:meth:`flush` until None)."""
        frames = []
        while (frame := self.flush()) is not None:
            frames.append(frame)
        return frames

    # ----- offline ----------------------------------------------------------------------
    def run(self, recording: Recording | RecordingSource, *, progress=None) -> PoseSequence:
        """Fuse a whole recording; returns the people as a :class:`PoseSequence` (world).

        ``progress``, if given, is called with ``(done, total)`` ticks as work proceeds.
        The same computation as :meth:`chunks`, gathered into one sequence.
        """
        collector = PoseCollector(self.skeleton)
        for chunk in self.chunks(recording, progress=progress):
            collector.add(chunk)
        return collector.sequence()

    def chunks(self, recording: Recording | RecordingSource, *, progress=None
               ) -> Iterator[FusedChunk]:
        """Fuse a recording a chunk of ticks at a time, yielding final estimates in tick
        order (:class:`~skelfuse.fusion.offline.FusedChunk`, person slots).

        Only the frames each chunk needs are read from ``recording`` (a
        :class:`~skelfuse.io.source.RecordingSource` reads them from disk), and the filter's
        state goes on from chunk to chunk, so memory does not grow with the recording and
        the estimates are those of one pass over every tick. With bone constraints and
        ``constraints.lengths = "recording"`` (the default), the estimates are then held to
        each person's lengths learned over the whole recording (:mod:`.lengths`; nothing is
        yielded before the first pass ends), and a person whose estimate was swapped as a
        whole while settling is swapped back to their first tick (:mod:`.flips`); with
        ``"running"`` they are exactly what :meth:`step` gives, tick by tick.
        """
        if isinstance(recording, Recording):
            recording = RecordingSource.from_recording(recording)
        self._check_cameras(recording)
        streams = recording.streams()
        offsets = [self.calibration.camera(s.name).time_offset for s in streams]
        ticks = tick_grid(streams, offsets, self.config.rate)
        constraints = self.config.constraints
        if not constraints.enabled or constraints.lengths != "recording":
            yield from self._pass(streams, offsets, ticks, progress)
            return
        flips: list[tuple[float, int, int]] = []  # the first pass's, which the correction uses
        yield from recording_lengths_pass(
            lambda report: self._pass(streams, offsets, ticks, report, flips),
            lambda: self._state, ticks.size, self.skeleton, constraints, progress,
            lambda: mirror_before_flips(young_flips(flips, ticks, self.config),
                                        self.skeleton))

    def _pass(self, streams, offsets, ticks: np.ndarray, progress,
              flips: list | None = None) -> Iterator[FusedChunk]:
        """One pass of the tick loop over ``ticks``, from a fresh state (``flips``, if
        given, emptied first, then filled as :meth:`_fuse_block` says)."""
        self.reset()
        if flips is not None:
            flips.clear()
        post = PostProcess(self.config, self.skeleton)
        size = self._chunk_ticks(streams)
        for start in range(0, ticks.size, size):
            part = ticks[start:start + size]
            raw = frames_for_ticks(streams, part, offsets)
            yield from self._fuse_block(raw, post, flips)
            if progress is not None:
                progress(start + part.size, ticks.size)
        yield from post.flush()

    def _chunk_ticks(self, streams) -> int:
        """Ticks per chunk: a few tens of megabytes of observations and filter output, and
        (for the particle filter) a fraction of a second of work, so Ctrl-C is heard."""
        slots = max([s.body_ids.shape[1] for s in streams] + [1])
        per_tick = (len(streams) * slots * self.skeleton.n_joints * 80
                    + self.config.association.max_people * self.skeleton.n_joints * 60)
        if self.config.filter.smooth and self.config.filter.kind == "kalman":
            per_tick += self.config.association.max_people * self.skeleton.n_joints * 700
        size = int(np.clip(CHUNK_BYTES // per_tick, 16, 3000))
        if self.config.filter.kind == "particle":
            work = self.config.particles.count * self.skeleton.n_joints
            size = min(size, max(1, 20_000_000 // work))
        return size

    def _check_cameras(self, recording) -> None:
        if recording.camera_names != self.cameras:
            raise InputError(f"the recording's cameras {recording.camera_names} are not the "
                             f"fuser's {self.cameras}")

    def _advance(self, prepared: Observations, store: bool):
        return state.advance(self._topology, self._params, self._state, prepared, self.config,
                             self.skeleton, store)


def _stored(out) -> dict:
    """What the offline smoother keeps of the tick loop's output."""
    return {"xs_f": out.filtered_x, "ps_f": out.filtered_pc, "xs_p": out.predicted_x,
            "ps_p": out.predicted_pc, "dts": out.dts}


def _frame(chunk: FusedChunk) -> FusedFrame:
    """A one-tick chunk as the fused frame of the people present."""
    present = chunk.ids[0] >= 0
    spreads = None if chunk.spreads is None else chunk.spreads[0, present]
    return FusedFrame(float(chunk.times[0]), chunk.positions[0, present], chunk.ids[0, present],
                      spreads)


def fuse_recording(
    recording: Recording,
    calibration: Calibration | None = None,
    config: FusionConfig | None = None,
    *,
    progress=None,
) -> PoseSequence:
    """Fuse every camera of ``recording`` (its own calibration unless one is given)."""
    calibration = recording.calibration if calibration is None else calibration
    if calibration is None:
        raise InputError("the recording has no calibration; give one (skelfuse calibrate)")
    fuser = Fuser(recording.camera_names, [s.skeleton for s in recording.streams()],
                  calibration, config)
    return fuser.run(recording, progress=progress)
