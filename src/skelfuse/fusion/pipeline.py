"""The fusion pipeline: ``Fuser.step(frameset)`` online, ``Fuser.run(recording)`` offline.

Both prepare observations with the same vectorised stages (:mod:`skelfuse.fusion.observe`)
and advance the same compiled sequential core (:func:`skelfuse.fusion.kernel.fuse_ticks`):
online with one tick per call, offline (``Fuser.chunks``) a chunk of ticks per call, the
state carried between calls. Tests hold online, offline and any chunking equal. What the
offline path adds after the tick loop (the fixed lag, a Rauch–Tung–Striebel smoother, the
baselines' smoothing) is :mod:`skelfuse.fusion.offline`.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numba
import numpy as np

from ..calibration import Calibration
from ..errors import InputError
from ..io.source import RecordingSource
from ..recording import PoseSequence, Recording
from ..skeletons import SkeletonDefinition, get_skeleton
from . import kernel, particles
from .bones import BINS
from .config import FusionConfig
from .observe import (
    CameraFrame,
    Observations,
    drop_impossible,
    frames_for_ticks,
    frames_from_frameset,
    fused_skeleton,
    observations,
    tick_grid,
)
from .offline import FusedChunk, PoseCollector, PostProcess

__all__ = ["CHUNK_BYTES", "FusedFrame", "Fuser", "fuse_recording", "warm_up"]

#: Offline, ticks are fused in chunks of about this many bytes of observations and output.
CHUNK_BYTES = 24 * 2**20


@dataclass
class FusedFrame:
    """The fused skeletons of one tick.

    Attributes
    ----------
    time:
        Seconds, world clock.
    positions:
        ``(N, J, 3)`` metres, world frame, for the N people present; NaN joints not estimated.
    person_ids:
        ``(N,)`` stable person ids.
    """

    time: float
    positions: np.ndarray
    person_ids: np.ndarray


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
        self._static = _static_arrays(self.skeleton, self.config)
        self.reset()

    # ----- state ------------------------------------------------------------------------
    def _check_memory(self) -> None:
        """Refuse settings whose state cannot fit in memory, before allocating it."""
        from ..memory import check_memory

        people = self.config.association.max_people
        joints = self.skeleton.n_joints
        dims, count = _particle_shape(self.config)
        per_person = joints * (1200 + 24 * len(self.cameras)) + len(self.skeleton.bones) * (
            BINS * 8 + 64)
        clouds = joints * (dims + 1) * count * 4
        scratch = numba.config.NUMBA_NUM_THREADS * (dims + 4) * count * 4
        needed = people * (per_person + clouds) + scratch
        what = f"--max-people {people}"
        if count:
            what += f" with --particles {count:,} for {joints} joints"
        check_memory(needed, what)

    def reset(self) -> None:
        """Forget everyone: the next tick starts afresh."""
        people = self.config.association.max_people
        joints = self.skeleton.n_joints
        cams = len(self.cameras)
        pairs = len(self.skeleton.mirror_pairs)
        bones = len(self.skeleton.bones)
        self._state = {
            "x": np.zeros((people, joints, 6)),
            "pc": np.zeros((people, joints, 6, 6)),
            "alive": np.zeros(people, np.bool_),
            "init": np.zeros((people, joints), np.bool_),
            "last_obs": np.zeros((people, joints)),
            "last_time": np.zeros(people),
            "reject": np.zeros((people, joints), np.int64),
            "person_ids": np.full(people, -1, np.int64),
            "counters": np.zeros(1, np.int64),  # the next person id
            "assoc": np.full((people, cams), -1, np.int64),
            "last_seen": np.zeros(people),
            "flags": np.zeros((people, cams, pairs), np.bool_),
            "pending": np.zeros((people, cams, pairs), np.int64),
            "against_feet": np.zeros(people, np.int64),
            "walk": np.zeros((people, 5)),
            # last estimated pelvis x, z and its time; the person's frame count
            "seen": np.tile(np.array([0.0, 0.0, -1e300, 0.0]), (people, 1)),
            "hist": np.zeros((people, bones, BINS)),
            "hist_count": np.zeros((people, bones), np.int64),
            "learned": np.zeros((people, bones)),
            # the learned length's histogram bin, and how many samples lie below it
            "median_bin": np.zeros((people, bones), np.int64),
            "below_median": np.zeros((people, bones)),
            "offset": np.zeros((people, cams, joints, 3)),
            "ramp": np.zeros((people, joints), np.int64),
            "untracked": np.zeros((people, joints), np.int64),
            "prev_x": np.zeros((people, joints, 6)),
            "prev_pc": np.zeros((people, joints, 6, 6)),
            "prev_ok": np.zeros((people, joints), np.bool_),
            "prev_id": np.full(people, -1, np.int64),
            **_particle_state(self.config, people, joints),
        }
        self._previous: FusedFrame | None = None

    def learned_bone_lengths(self) -> dict[int, np.ndarray]:
        """Person id -> ``(J-1,)`` learned bone lengths in metres (0 where not yet learned)."""
        s = self._state
        return {int(s["person_ids"][p]): s["learned"][p].copy()
                for p in np.flatnonzero(s["alive"])}

    def rescued_share(self) -> float:
        """Particle filter: the share of measured joint updates since the last reset whose
        cloud was redrawn from the Gaussian posterior (``particles.rescue_ess``); NaN for
        other filters or before any update."""
        tally = self._state["ptally"].sum(axis=(0, 1))
        return float(tally[1] / tally[0]) if tally[0] else float("nan")

    # ----- online -----------------------------------------------------------------------
    def step(self, time: float, frameset: Mapping[str, CameraFrame | None]) -> FusedFrame:
        """Fuse one tick: each camera's frame (or None when it has none) at world time
        ``time`` (seconds; each camera's ``time_offset`` already applied by the caller)."""
        raw = frames_from_frameset(time, frameset, self.cameras, self.camera_skeletons)
        prepared = observations(raw, self.calibration, self.skeleton, self.config)
        out, out_ids, lagged, lagged_ids, _ = self._advance(prepared, store=False)
        present = out_ids[0] >= 0
        current = FusedFrame(float(time), out[0, present], out_ids[0, present])
        if self.config.filter.fixed_lag == 0:
            return current
        # one frame of latency: the previous tick, smoothed with this tick's measurements
        previous, self._previous = self._previous, current
        if previous is None:
            return FusedFrame(float("nan"), np.zeros((0, self.skeleton.n_joints, 3)),
                              np.zeros(0, np.int64))
        keep = np.isin(lagged_ids[0], previous.person_ids) & (lagged_ids[0] >= 0)
        return FusedFrame(previous.time, lagged[0, keep], lagged_ids[0, keep])

    def flush(self) -> FusedFrame | None:
        """With a one-frame fixed lag, the last tick's estimate (unsmoothed: no tick
        follows it); None when there is none pending. Call at the end of a live session."""
        previous, self._previous = self._previous, None
        return previous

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
        the estimates are those of one pass over every tick.
        """
        if isinstance(recording, Recording):
            recording = RecordingSource.from_recording(recording)
        self._check_cameras(recording)
        self.reset()
        streams = recording.streams()
        offsets = [self.calibration.camera(s.name).time_offset for s in streams]
        ticks = tick_grid(streams, offsets, self.config.rate)
        post = PostProcess(self.config, self.skeleton)
        size = self._chunk_ticks(streams)
        for start in range(0, ticks.size, size):
            part = ticks[start:start + size]
            raw = frames_for_ticks(streams, part, offsets)
            prepared = observations(raw, self.calibration, self.skeleton, self.config)
            out, out_ids, lagged, lagged_ids, stored = self._advance(prepared,
                                                                     store=post.smooth)
            yield from post.push(part, out, out_ids, lagged, lagged_ids, stored)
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
        ticks = prepared.tick_times.shape[0]
        people = self.config.association.max_people
        joints = self.skeleton.n_joints
        out = np.full((ticks, people, joints, 3), np.nan)
        out_ids = np.full((ticks, people), -1, np.int64)
        lagged = np.full((ticks, people, joints, 3), np.nan)
        lagged_ids = np.full((ticks, people), -1, np.int64)
        shape = (ticks, people, joints) if store else (0, people, joints)
        stored = {
            "xs_f": np.zeros((*shape, 6)), "ps_f": np.zeros((*shape, 6, 6)),
            "xs_p": np.zeros((*shape, 6)), "ps_p": np.zeros((*shape, 6, 6)),
            "dts": np.zeros(shape[:2]),
        }
        if self.config.filter.kind == "particle":
            threads = self.config.particles.threads or numba.config.NUMBA_NUM_THREADS
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        kernel.fuse_ticks(
            prepared.tick_times, prepared.positions, prepared.states,
            prepared.body_ids, prepared.scores, prepared.sigmas,
            prepared.camera_positions,
            *self._static["arrays"],
            **self._state, **self._static["particles"],
            out=out, out_ids=out_ids, lagged=lagged, lagged_ids=lagged_ids, store=store,
            **stored,
        )
        for estimate in (out, lagged):
            drop_impossible(estimate, self.config.observation.body_radius, self.skeleton)
        return out, out_ids, lagged, lagged_ids, stored


def _static_arrays(skeleton: SkeletonDefinition, config: FusionConfig) -> dict:
    """Skeleton topology and parameters as the arrays the kernel takes."""
    joints = skeleton.n_joints
    sides = np.array([{"centre": 0, "left": 1, "right": 2}[s] for s in skeleton.sides], np.int64)
    pairs = skeleton.mirror_pairs.astype(np.int64).reshape(-1, 2)
    pair_index = np.full(joints, -1, np.int64)
    for i, (left, right) in enumerate(pairs):
        pair_index[left] = pair_index[right] = i
    try:
        pairs4 = np.array([skeleton.index(n) for n in
                           ("HipLeft", "HipRight", "ShoulderLeft", "ShoulderRight",
                            "AnkleLeft", "FootLeft", "AnkleRight", "FootRight", "KneeLeft",
                            "KneeRight")], np.int64)
    except InputError:
        raise InputError(f"the {skeleton.title} skeleton lacks hips, shoulders, knees or feet; "
                         "it cannot be fused") from None
    filt = config.filter
    groups = skeleton.groups
    q_joint = np.array([filt.group_process_noise[g] for g in groups]) * filt.process_noise
    if filt.motion == "zero-velocity":
        q_joint *= filt.zero_velocity_noise
    gate_joint = np.array([config.outliers.group_gate[g] for g in groups]) * config.outliers.gate
    unfiltered = filt.kind in ("none", "holt", "one-euro")
    if unfiltered:
        q_joint = np.full(joints, 1e8)
    fpar = np.zeros(kernel.N_FLOAT)
    fpar[kernel.F_MARGIN] = config.labels.margin
    fpar[kernel.F_GATE_ON] = float(config.outliers.enabled and not unfiltered)
    fpar[kernel.F_MAX_PRED] = 1e-9 if unfiltered else filt.max_prediction
    fpar[kernel.F_ASSOC_GATE] = config.association.gate
    fpar[kernel.F_TIMEOUT] = config.association.timeout
    fpar[kernel.F_ANGLE_GAIN] = config.observation.angle_gain
    fpar[kernel.F_RAY] = config.observation.ray_factor
    fpar[kernel.F_BEST_W] = config.rule.best_weight
    fpar[kernel.F_OTHER_W] = config.rule.other_weight
    fpar[kernel.F_TOL] = config.constraints.tolerance
    fpar[kernel.F_CONSTRAIN] = float(config.constraints.enabled)
    fpar[kernel.F_ZERO_VEL] = float(filt.motion == "zero-velocity")
    fpar[kernel.F_AUTO_LABEL] = float(config.labels.auto)
    fpar[kernel.F_VEL_VAR] = 1.0
    fpar[kernel.F_STIFFNESS] = config.constraints.stiffness
    fpar[kernel.F_MAX_VAR] = 3.0 * filt.max_uncertainty**2
    fpar[kernel.F_SOFT] = float(config.rule.soft_inferred)
    fpar[kernel.F_ROBUST] = config.outliers.soft_gate if config.outliers.enabled else 1e300
    fpar[kernel.F_OFFSET_TIME] = 0.0 if unfiltered else config.observation.offset_time
    fpar[kernel.F_OFFSET_LIMIT] = config.observation.offset_limit
    fpar[kernel.F_RELATIVE] = float(config.outliers.relative)
    fpar[kernel.F_BODY_RADIUS] = config.observation.body_radius
    ipar = np.zeros(kernel.N_INT, np.int64)
    ipar[kernel.I_RULE] = kernel.RULE_CODES[config.rule.rule]
    ipar[kernel.I_HYST] = config.labels.frames
    ipar[kernel.I_FORCE] = config.outliers.force_after
    ipar[kernel.I_MIN_SAMPLES] = config.constraints.min_samples
    ipar[kernel.I_UPDATE_EVERY] = config.constraints.update_every
    ipar[kernel.I_SWEEPS] = config.constraints.sweeps
    ipar[kernel.I_FLIP_AFTER] = config.labels.flip_after
    ipar[kernel.I_RAMP] = config.outliers.reacquire_frames
    ipar[kernel.I_PARTICLE] = int(filt.kind == "particle")
    core = np.array([group == "torso" for group in groups])
    arrays = (sides, pairs, pair_index, skeleton.mirror.astype(np.int64),
              skeleton.bones.astype(np.int64), pairs4, int(skeleton.root), q_joint, gate_joint,
              core, fpar, ipar)
    return {"arrays": arrays, "particles": _particle_scratch(config)}


def _particle_shape(config: FusionConfig) -> tuple[int, int]:
    """(state size, particles per joint) of the particle filter: (1, 0) when it is off."""
    if config.filter.kind != "particle":
        return 1, 0
    return (3 if config.filter.motion == "zero-velocity" else 6), config.particles.count


def _particle_state(config: FusionConfig, people: int, joints: int) -> dict:
    """The particle clouds of every person slot, seeded afresh (empty when the filter is
    not the particle filter). ``np.zeros`` leaves the pages of slots never used untouched."""
    dims, count = _particle_shape(config)
    rng = np.random.default_rng(config.particles.seed)
    return {
        "parts": np.zeros((people, joints, dims, count), np.float32),
        "logw": np.zeros((people, joints, count), np.float32),
        "pstates": particles.seed_states(rng, (people, joints)),
        "pshift": np.zeros((people, joints, 6)),
        "puniform": np.ones((people, joints), np.bool_),
        "ptally": np.zeros((people, joints, 2), np.int64),
    }


def _particle_scratch(config: FusionConfig) -> dict:
    """Per-thread scratch and the parameters of the particle filter."""
    dims, count = _particle_shape(config)
    threads = numba.config.NUMBA_NUM_THREADS if count else 1
    part = config.particles
    ppar_f = np.zeros(particles.N_PFLOAT)
    ppar_f[particles.P_ESS] = part.ess_threshold
    ppar_f[particles.P_GRID] = part.grid
    ppar_f[particles.P_BIN] = part.histogram_bin
    ppar_f[particles.P_GATE] = part.outlier_gate
    ppar_f[particles.P_RESCUE] = part.rescue_ess
    ppar_i = np.zeros(particles.N_PINT, np.int64)
    ppar_i[particles.P_RESAMPLER] = particles.RESAMPLERS.index(part.resampler)
    ppar_i[particles.P_ESTIMATOR] = particles.ESTIMATORS.index(part.estimator)
    return {
        "ppar_f": ppar_f, "ppar_i": ppar_i,
        "noises": np.zeros((threads, dims, count), np.float32),
        "counts": np.zeros((threads, count), np.int32),
        "dead": np.zeros((threads, count), np.int32),
        "wbuf": np.zeros((threads, count), np.float32),
        "phist": np.zeros((threads, particles.HIST_CELLS if count else 0), np.float32),
    }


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


def warm_up(config: FusionConfig) -> tuple[float, bool]:
    """Compile the kernels ``config`` runs, or load them from numba's on-disk cache, by
    fusing one tick of a made-up body; returns (seconds taken, whether anything had to be
    compiled). Later calls in the process cost nothing."""
    import time

    from ..calibration import CameraCalibration

    misses = sum(kernel.fuse_ticks.stats.cache_misses.values())
    begin = time.perf_counter()
    small = config.with_changes(particles={"count": min(config.particles.count, 64)})
    skeleton = get_skeleton("kinect2")
    fuser = Fuser(["warm-up"], [skeleton], Calibration({"warm-up": CameraCalibration(np.eye(4))}),
                  small)
    body = np.zeros((1, skeleton.n_joints, 3))
    body[0, :, 1] = np.linspace(0.0, 1.7, skeleton.n_joints)
    body[0, :, 2] = 2.5
    frame = CameraFrame(body, np.full((1, skeleton.n_joints), 2, np.uint8), np.zeros(1, np.int64))
    fuser.step(0.0, {"warm-up": frame})
    compiled = sum(kernel.fuse_ticks.stats.cache_misses.values()) > misses
    return time.perf_counter() - begin, compiled
