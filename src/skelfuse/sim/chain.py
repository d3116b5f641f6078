"""Long performances from short clips: play clips one after another, turning between them.

Motion-capture clips last a few seconds; calibrating a rig wants half a minute or more of a
person moving around. :func:`chain_motion` strings clips together into one continuous
performance: each clip starts where the previous one ended, after the person turns on the spot
towards the middle of the area (so a chain of walks stays in front of the cameras), and the
first frames of every clip blend from the previous pose so nothing teleports.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from ..errors import InputError
from .retarget import MotionClip, load_motion

__all__ = ["chain_motion"]

#: Turning speed on the spot between clips, degrees per second.
TURN_RATE = 180.0
#: Frames over which a clip's first poses blend from the previous clip's last one.
BLEND_FRAMES = 10
#: A clip is cut once its pelvis has travelled this far (metres), so walks stay in the area.
MAX_WALK = 2.0


def _yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _heading(vector: np.ndarray) -> float:
    return float(np.arctan2(vector[0], vector[2]))


def chain_motion(
    clips: Sequence[str | os.PathLike[str]],
    duration: float,
    *,
    skeleton: str = "kinect_v2",
    rate: float = 30.0,
    seed: int = 0,
    max_walk: float = MAX_WALK,
) -> MotionClip:
    """``clips`` played in turn (and again) until ``duration`` seconds are filled.

    Each clip is rotated about the vertical and moved so it starts where the last ended and
    heads towards the start point (the middle of the area), give or take 40° drawn from
    ``seed``, and is cut once the pelvis has travelled ``max_walk`` metres (a walk across the
    area, not out of it); between clips the person turns on the spot at :data:`TURN_RATE`.
    Positions are metres, y up, floor at y = 0, as :func:`~skelfuse.sim.retarget.load_motion`
    gives.
    """
    if not clips:
        raise InputError("chain_motion needs at least one clip")
    if not duration > 0:
        raise InputError(f"duration must be positive, got {duration!r}")
    loaded = [load_motion(c, skeleton=skeleton, rate=rate) for c in clips]
    root = loaded[0].skeleton.root
    rng = np.random.default_rng(seed)
    needed = round(duration * rate)
    parts: list[np.ndarray] = []
    facings: list[np.ndarray] = []
    total = 0
    index = 0
    end_root = np.zeros(3)
    end_heading = 0.0
    end_height = 0.0
    last_pose = None  # previous clip's last frame, root-relative
    while total < needed:
        clip = loaded[index % len(loaded)]
        index += 1
        positions, facing = clip.positions, clip.facing
        travel = np.linalg.norm((positions[:, root] - positions[:1, root])[:, [0, 2]], axis=1)
        beyond = np.flatnonzero(travel > max_walk)
        if beyond.size:
            positions, facing = positions[:max(beyond[0], 2)], facing[:max(beyond[0], 2)]
        start_heading = _heading(facing[: min(15, len(facing))].mean(axis=0))
        if last_pose is None:
            target = start_heading
        else:
            to_middle = -end_root
            to_middle[1] = 0.0
            toward = _heading(to_middle) if np.linalg.norm(to_middle) > 0.5 else end_heading
            target = toward + np.radians(rng.uniform(-40.0, 40.0))
            # turn on the spot from the old heading to the new one
            turn = (target - end_heading + np.pi) % (2 * np.pi) - np.pi
            steps = max(2, int(np.ceil(abs(np.degrees(turn)) / TURN_RATE * rate)))
            angles = end_heading + turn * np.arange(1, steps + 1) / steps
            spin = np.stack([last_pose @ _yaw(a - end_heading).T for a in angles])
            parts.append(spin + end_root + np.array([0.0, end_height, 0.0]))
            facings.append(np.stack([[np.sin(a), 0.0, np.cos(a)] for a in angles]))
            last_pose = spin[-1]
            end_heading = target
        rotation = _yaw(target - start_heading)
        moved = positions @ rotation.T
        moved_root = moved[0, root].copy()
        moved_root[1] = 0.0
        placed = moved - moved_root + np.array([end_root[0], 0.0, end_root[2]])
        if last_pose is not None:
            blend = min(BLEND_FRAMES, len(placed))
            w = (np.arange(1, blend + 1) / (blend + 1))[:, None, None]
            relative = placed[:blend] - placed[:blend, root:root + 1]
            placed[:blend] = placed[:blend, root:root + 1] + (1 - w) * last_pose + w * relative
        parts.append(placed)
        facings.append(facing @ rotation.T)
        total = sum(len(p) for p in parts)
        end_root = placed[-1, root].copy()
        end_height = float(end_root[1])
        end_root[1] = 0.0
        end_heading = _heading(facings[-1][-1])
        last_pose = placed[-1] - placed[-1, root]
    positions = np.concatenate(parts)[:needed]
    facing = np.concatenate(facings)[:needed]
    names = "+".join(c.name for c in loaded)
    return MotionClip(
        name=f"chain({names})", skeleton=loaded[0].skeleton,
        timestamps=np.arange(len(positions)) / rate, positions=positions, facing=facing,
        source=";".join(str(c.source) for c in loaded),
        metadata={"rate": rate, "chained": [c.name for c in loaded], "seed": seed},
    )
