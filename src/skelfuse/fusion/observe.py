"""To world, skeleton mapping and the noise model: framesets in, observations out.

The stages between sync and the sequential filter, vectorised over ticks. The sync stage
(:mod:`skelfuse.sync`) groups camera frames into framesets: offline
:func:`~skelfuse.sync.framesets.frames_for_ticks` a chunk of ticks of
:func:`~skelfuse.sync.grid.tick_grid` at a time, live
:func:`~skelfuse.sync.framesets.frames_from_frameset` one frameset of the
:class:`~skelfuse.sync.synchroniser.Synchroniser`; both end in :func:`observations`, so
online and offline observations are the same computation. (The sync names are re-exported
here for the imports that found them in this module.)

Shapes: ``K`` ticks, ``C`` cameras, ``B`` body slots (the most any camera reported), ``J``
joints of the fused skeleton. Positions are metres in the world frame.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.calibration import Calibration
from ..model.frames import CameraFrame
from ..model.recording import STATE_INFERRED, STATE_TRACKED
from ..model.skeletons import SkeletonDefinition, get_skeleton, joint_mapping, map_joints
from ..sync.framesets import (
    RawFrames,
    frames_for_ticks,
    frames_from_frameset,
    frames_from_recording,
)
from ..sync.grid import tick_grid
from .config import FusionConfig, ObservationConfig
from .kernel.glitches import far_joints

__all__ = [
    "CameraFrame",
    "Observations",
    "RawFrames",
    "drop_impossible",
    "frames_for_ticks",
    "frames_from_frameset",
    "frames_from_recording",
    "fused_skeleton",
    "observations",
    "tick_grid",
]


@dataclass
class Observations:
    """What the sequential filter consumes, for ``K`` ticks.

    Attributes
    ----------
    tick_times:
        ``(K,)`` seconds, world clock.
    positions:
        ``(K, C, B, J, 3)`` metres, world frame, fused skeleton; NaN where absent.
    states:
        ``(K, C, B, J)`` uint8.
    body_ids:
        ``(K, C, B)`` int64, -1 for an empty slot.
    scores:
        ``(K, C, B)`` share of the body's joints the camera tracks.
    sigmas:
        ``(K, C, B, J)`` metres: σ across the viewing ray from the noise model, before the
        facing-angle factor (which needs the estimate, so the filter applies it).
    camera_positions:
        ``(C, 3)`` metres, world frame.
    """

    tick_times: np.ndarray
    positions: np.ndarray
    states: np.ndarray
    body_ids: np.ndarray
    scores: np.ndarray
    sigmas: np.ndarray
    camera_positions: np.ndarray

    def tick(self, k: int) -> Observations:
        """Tick ``k`` alone (views, one tick long)."""
        part = slice(k, k + 1)
        return Observations(self.tick_times[part], self.positions[part], self.states[part],
                            self.body_ids[part], self.scores[part], self.sigmas[part],
                            self.camera_positions)


def fused_skeleton(skeletons: Sequence[SkeletonDefinition]) -> SkeletonDefinition:
    """The skeleton a rig fuses into: the cameras' own if they share one, else Kinect v2."""
    names = {s.name for s in skeletons}
    return skeletons[0] if len(names) == 1 else get_skeleton("kinect_v2")


def observations(
    raw: RawFrames,
    calibration: Calibration,
    skeleton: SkeletonDefinition,
    config: FusionConfig,
) -> Observations:
    """To world, onto the fused skeleton, manual mirror flags, and the noise model."""
    cameras = len(raw.cameras)
    ticks = raw.tick_times.shape[0]
    slots = max([p.shape[1] for p in raw.positions] + [1])
    joints = skeleton.n_joints
    positions = np.full((ticks, cameras, slots, joints, 3), np.nan)
    states = np.zeros((ticks, cameras, slots, joints), np.uint8)
    ids = np.full((ticks, cameras, slots), -1, np.int64)
    depth = np.full((ticks, cameras, slots, joints), np.nan)
    camera_positions = np.zeros((cameras, 3))
    mirror = set(config.labels.mirror)
    unknown = mirror - set(raw.cameras)
    if unknown:
        raise InputError(f"--mirror names camera {sorted(unknown)[0]!r}, which is not an input "
                         f"(cameras: {', '.join(raw.cameras)})")
    for c, name in enumerate(raw.cameras):
        pose = calibration.camera(name).world_from_camera
        camera_positions[c] = pose[:3, 3]
        p, s = raw.positions[c], raw.states[c]
        if raw.skeletons[c].name != skeleton.name:
            p, s = map_joints(p, s, joint_mapping(raw.skeletons[c], skeleton))
        if name in mirror:
            p, s = p[..., skeleton.mirror, :], s[..., skeleton.mirror]
        b = p.shape[1]
        # one (N, 3) @ (3, 3) product: as (..., J, 3) @ (3, 3) numpy loops over tiny ones
        world = np.ascontiguousarray(p).reshape(-1, 3) @ pose[:3, :3].T
        positions[:, c, :b] = world.reshape(p.shape) + pose[:3, 3]
        states[:, c, :b] = s
        ids[:, c, :b] = raw.body_ids[c]
        depth[:, c, :b] = p[..., 2]
    absent = ~np.isfinite(positions).all(axis=-1) | (ids[..., None] < 0)
    absent |= _glitches(positions, states > 0, config.observation.body_radius, skeleton)
    np.putmask(states, absent, 0)
    np.copyto(positions, np.nan, where=absent[..., None])
    seen = states > 0
    count = seen.sum(axis=-1)
    scores = np.where(count > 0, (states == STATE_TRACKED).sum(axis=-1) / joints, 0.0)
    sigmas = _sigmas(config.observation, skeleton, states, depth, scores)
    return Observations(raw.tick_times, positions, states, ids, scores, sigmas,
                        camera_positions)


def _glitches(positions: np.ndarray, seen: np.ndarray, radius: float,
              skeleton: SkeletonDefinition) -> np.ndarray:
    """``(..., J)`` bool: seen joints further than ``radius`` metres from the middle of their
    body (the median of its torso joints, :func:`~skelfuse.fusion.glitches.far_joints`), in
    positions ``(..., J, 3)`` of ``skeleton``.

    No joint of a person lies that far from the middle of their body, so such a report is
    a tracker's glitch; left in, a single one would start a track where nobody is, or drag
    a person's association and estimate metres away."""
    joints = seen.shape[-1]
    out = np.zeros(seen.shape, np.bool_)
    core = _torso(skeleton)
    far_joints(np.ascontiguousarray(positions).reshape(-1, joints, 3),
               np.ascontiguousarray(seen).reshape(-1, joints), core, float(radius),
               out.reshape(-1, joints))
    return out


def drop_impossible(positions: np.ndarray, radius: float, skeleton: SkeletonDefinition
                    ) -> None:
    """Set to NaN, in place, the joints of fused skeletons ``(..., J, 3)`` (metres) that lie
    further than ``radius`` from the middle of their skeleton: no person has such a joint,
    so it is a filter that lost its way (under extreme settings), never an estimate to
    report. Normal output never has one."""
    finite = ~np.isnan(positions[..., 0])
    if finite.size > 4096:  # a chunk of ticks: only the slots that hold someone
        rows = finite.any(axis=-1)
        far = np.zeros(finite.shape, np.bool_)
        far[rows] = _glitches(positions[rows], finite[rows], radius, skeleton)
    else:
        far = _glitches(positions, finite, radius, skeleton)
    positions[far] = np.nan


#: No depth camera reports a joint to better than this (σ per axis, metres). Below it the
#: filter takes each report's noise for motion, its velocities grow to metres per second,
#: the gate then refuses the reports and the estimate runs away: whatever the noise model's
#: settings multiply to, σ is never smaller.
MIN_SIGMA = 0.005
#: ... nor, before the facing angle's factor, worse than this: a report half a metre
#: uncertain says little about where a person is, and with more the filter coasts on its
#: velocity, ignoring the cameras, out of the room.
MAX_SIGMA = 0.5


@functools.lru_cache(maxsize=64)
def _torso(skeleton: SkeletonDefinition) -> np.ndarray:
    """``(J,)`` bool: the skeleton's torso joints (shared: not to be written)."""
    return np.array([group == "torso" for group in skeleton.groups])


@functools.lru_cache(maxsize=64)
def _group_scales(skeleton: SkeletonDefinition, scales: tuple) -> np.ndarray:
    """``(J,)`` each joint's noise scale from its group's (shared: not to be written)."""
    table = dict(scales)
    return np.array([table[g] for g in skeleton.groups])


def _sigmas(model: ObservationConfig, skeleton: SkeletonDefinition, states: np.ndarray,
            depth: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """``(K, C, B, J)`` σ across the ray (metres), all factors but the facing angle."""
    group = _group_scales(skeleton, tuple(sorted(model.group_scale.items())))
    z = np.clip(np.where(np.isnan(depth), model.reference_depth, depth), 0.3, None)
    sigma = model.tracked_sigma * group * (z / model.reference_depth) ** model.depth_exponent
    sigma = sigma * np.where(states == STATE_INFERRED, model.inferred_factor, 1.0)
    sigma = sigma * (1.0 + model.score_gain * (1.0 - scores))[..., None]
    return np.clip(sigma, MIN_SIGMA, MAX_SIGMA)
