"""Baselines a fused estimate must beat: each camera alone, the best camera, the naive average.

All are built from a :class:`~skelfuse.model.recording.Recording` with a calibration and ground
truth, on the truth's skeleton and persons:

- **each camera alone**: the camera's joints in the world frame through its calibration
  (``world_from_camera``, ``time_offset``), inferred and tracked joints counted, not-tracked
  ones left out;
- **best camera**: the single camera of least MPJPE against the truth (the thesis compares
  every filter with it, chapter 4.1.1);
- **naive average**: per tick and joint, the mean of the world positions of the cameras that
  track it (state 2), or of those that infer it (state 1) where none tracks it;
- **confidence-weighted average**: the mean of every report weighted 1 when tracked and 0.25
  when inferred (what averaging scripts in game-engine assets do);
- **winner-takes-all**: per joint, the report of the camera that tracks it and tracks most of
  the body (inferred only where no camera tracks it).

Which body of a camera is which person is decided by an *oracle*: the body whose root joint
(pelvis) is nearest the person's true root. Fusion has to solve that association itself; the
baselines are spared it so that they measure the cameras, not an associator.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..model.calibration import CameraCalibration
from ..model.recording import STATE_INFERRED, STATE_TRACKED, CameraStream, PoseSequence, Recording
from ..model.skeletons import SkeletonDefinition, joint_mapping, map_joints
from ..sync.match import match_frames, median_period, take_frames
from .metrics import mpjpe_mm

__all__ = [
    "NAIVE_AVERAGE",
    "WEIGHTED_AVERAGE",
    "WINNER_TAKES_ALL",
    "baselines",
    "camera_in_world",
    "confidence_weighted_average",
    "naive_average",
    "nearest_bodies",
    "winner_takes_all",
]

#: Keys of the combined baselines in :func:`baselines`' result.
NAIVE_AVERAGE = "naive average"
WEIGHTED_AVERAGE = "confidence-weighted average"
WINNER_TAKES_ALL = "winner-takes-all"

#: Weights of the confidence-weighted average: tracked 1, inferred 0.25.
CONFIDENCE_WEIGHTS = {STATE_TRACKED: 1.0, STATE_INFERRED: 0.25}

#: A camera body further than this from a person's true root (m) is not that person.
ORACLE_MAX_DISTANCE_M = 1.0


def camera_in_world(
    stream: CameraStream, calibration: CameraCalibration, skeleton: SkeletonDefinition
) -> tuple[np.ndarray, np.ndarray]:
    """A camera's joints on ``skeleton`` in the world frame.

    Returns
    -------
    positions:
        ``(T_c, B, J, 3)`` float64 metres, world frame, per camera frame and body slot; NaN
        where the joint is not tracked (state 0), absent, or has no counterpart in the
        camera's skeleton.
    states:
        ``(T_c, B, J)`` uint8 tracking states on ``skeleton``'s joints.
    """
    positions, states = map_joints(stream.positions, stream.states,
                                   joint_mapping(stream.skeleton, skeleton))
    world = calibration.to_world(positions)
    world[states < STATE_INFERRED] = np.nan
    return world, states


def nearest_bodies(
    bodies: np.ndarray, anchors: np.ndarray, root: int,
    max_distance: float = ORACLE_MAX_DISTANCE_M,
) -> np.ndarray:
    """Oracle association: per tick, the body slot whose root is nearest each person's.

    Greedy per tick, nearest pair first, one body per person.

    Parameters
    ----------
    bodies:
        ``(K, B, J, 3)`` metres, world frame, a camera's bodies at each tick (NaN absent).
        A body without its root joint is placed at the mean of its joints.
    anchors:
        ``(K, P, 3)`` metres, world frame, each person's true root joint.
    root:
        Index of the root joint.
    max_distance:
        Metres; a body further than this from a person is never given to it.

    Returns
    -------
    ``(K, P)`` intp body slot of each person, -1 for none.
    """
    n_ticks, n_bodies = bodies.shape[:2]
    n_persons = anchors.shape[1]
    out = np.full((n_ticks, n_persons), -1, dtype=np.intp)
    if n_bodies == 0 or n_persons == 0:
        return out
    finite = np.isfinite(bodies).all(axis=-1, keepdims=True)  # (K, B, J, 1)
    count = finite.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = np.where(finite, bodies, 0.0).sum(axis=2) / count  # NaN for empty bodies
    place = bodies[:, :, root]
    place = np.where(np.isfinite(place).all(axis=-1, keepdims=True), place, centroid)
    distance = np.linalg.norm(place[:, :, None] - anchors[:, None], axis=-1)  # (K, B, P)
    distance = np.where(np.isfinite(distance) & (distance <= max_distance), distance, np.inf)
    ticks = np.arange(n_ticks)
    for _ in range(min(n_bodies, n_persons)):  # one round per person; ticks are vectorised
        flat = distance.reshape(n_ticks, -1).argmin(axis=1)
        body, person = np.divmod(flat, n_persons)
        found = np.isfinite(distance[ticks, body, person])
        out[ticks[found], person[found]] = body[found]
        distance[ticks[found], body[found], :] = np.inf
        distance[ticks[found], :, person[found]] = np.inf
    return out


def naive_average(positions: np.ndarray, states: np.ndarray) -> np.ndarray:
    """The mean over cameras of tracked joints, else of inferred ones.

    Parameters
    ----------
    positions:
        ``(C, ...,  J, 3)`` metres, world frame, camera axis first.
    states:
        ``(C, ..., J)`` uint8 tracking states.

    Returns
    -------
    ``(..., J, 3)`` metres; NaN where no camera tracks or infers the joint.
    """
    finite = np.isfinite(positions).all(axis=-1)
    out = np.full(positions.shape[1:], np.nan)
    # tracked first, so inferred only fills what no camera tracks
    for state in (STATE_INFERRED, STATE_TRACKED):
        use = (states == state) & finite
        count = use.sum(axis=0)
        total = np.where(use[..., None], positions, 0.0).sum(axis=0)
        have = count > 0
        out[have] = total[have] / count[have][:, None]
    return out


def confidence_weighted_average(positions: np.ndarray, states: np.ndarray) -> np.ndarray:
    """Mean over cameras weighted 1 for tracked and 0.25 for inferred reports.

    Shapes as :func:`naive_average`: ``(C, ..., J, 3)`` and ``(C, ..., J)`` in, ``(..., J, 3)``
    out, NaN where no camera reports the joint.
    """
    finite = np.isfinite(positions).all(axis=-1)
    weights = np.zeros(states.shape)
    for state, weight in CONFIDENCE_WEIGHTS.items():
        weights[(states == state) & finite] = weight
    total = weights.sum(axis=0)
    summed = np.where(weights[..., None] > 0, positions * weights[..., None], 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total[..., None] > 0, summed / total[..., None], np.nan)


def winner_takes_all(positions: np.ndarray, states: np.ndarray) -> np.ndarray:
    """Per joint, the report of the best camera: tracked beats inferred, then the camera
    tracking the larger share of that body. Shapes as :func:`naive_average`."""
    finite = np.isfinite(positions).all(axis=-1)
    valid = finite & (states > 0)
    share = (states == STATE_TRACKED).mean(axis=-1, keepdims=True)  # (C, ..., 1)
    rank = np.where(valid, states.astype(np.float64) + share, -1.0)
    winner = np.argmax(rank, axis=0)
    chosen = np.take_along_axis(positions, winner[None, ..., None], axis=0)[0]
    any_valid = valid.any(axis=0)
    chosen[~any_valid] = np.nan
    return chosen


def baselines(
    recording: Recording,
    ticks: np.ndarray | None = None,
    *,
    max_distance: float = ORACLE_MAX_DISTANCE_M,
) -> dict[str, PoseSequence]:
    """Every camera alone, the best camera and the naive average, as pose sequences.

    Parameters
    ----------
    recording:
        Cameras, a calibration naming every one of them, and ground truth.
    ticks:
        ``(K,)`` seconds on the world clock, strictly increasing; default the truth's
        timestamps. Each camera contributes at a tick the frame nearest in time (within half
        its frame period, :func:`skelfuse.sync.match_frames`) after its ``time_offset``.
    max_distance:
        Metres; the oracle association gives no camera body further than this from a
        person's true root to that person.

    Returns
    -------
    dict of PoseSequence
        On the ticks, with the truth's person ids and skeleton, world frame, metres. Keys:
        each camera's name (recording order), ``"best camera (NAME)"`` (when any camera
        estimates anything), ``"naive average"``, ``"confidence-weighted average"`` and
        ``"winner-takes-all"``; empty for a recording without cameras.

    Raises
    ------
    InputError
        No ground truth, no calibration, a camera missing from the calibration, or bad ticks.
    """
    truth = recording.truth
    path = (recording.metadata.get("sources") or [None])[0]
    if truth is None:
        raise InputError("no ground truth in the recording: the baselines are judged by it", path)
    if not recording.cameras:
        return {}
    if recording.calibration is None:
        raise InputError("no calibration: the baselines need each camera's world_from_camera",
                         path)
    ticks = truth.timestamps if ticks is None else np.asarray(ticks, dtype=np.float64)
    if ticks.ndim != 1 or not np.isfinite(ticks).all() or (np.diff(ticks) <= 0).any():
        raise InputError(f"ticks must be (K,) finite and strictly increasing, got shape "
                         f"{ticks.shape}")
    skeleton = truth.skeleton
    truth_index = match_frames(truth.timestamps, ticks,
                               tolerance=0.5 * median_period(truth.timestamps))
    anchors = take_frames(truth.positions, truth_index)[:, :, skeleton.root]  # (K, P, 3)

    per_camera: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, stream in recording.cameras.items():
        calibration = recording.calibration.camera(name)
        world, states = camera_in_world(stream, calibration, skeleton)
        index = match_frames(stream.timestamps, ticks, calibration.time_offset)
        world = take_frames(world, index)  # (K, B, J, 3)
        states = take_frames(states, index, 0)
        slot = nearest_bodies(world, anchors, skeleton.root, max_distance)  # (K, P)
        # a padding slot B stands for "no body": NaN positions, state 0
        world = np.concatenate([world, np.full((ticks.size, 1, *world.shape[2:]), np.nan)], 1)
        states = np.concatenate([states, np.zeros((ticks.size, 1, states.shape[2]), np.uint8)],
                                1)
        slot = np.where(slot < 0, world.shape[1] - 1, slot)
        rows = np.arange(ticks.size)[:, None]
        per_camera[name] = (world[rows, slot], states[rows, slot])  # (K, P, J, 3), (K, P, J)

    def sequence(positions: np.ndarray) -> PoseSequence:
        return PoseSequence(ticks, positions, truth.person_ids, skeleton)

    out = {name: sequence(positions) for name, (positions, _) in per_camera.items()}
    errors = {name: mpjpe_mm(seq, truth) for name, seq in out.items()}
    finite = {name: e for name, e in errors.items() if np.isfinite(e)}
    if finite:
        best = min(finite, key=finite.__getitem__)
        out[f"best camera ({best})"] = out[best]
    stacked_positions = np.stack([p for p, _ in per_camera.values()])
    stacked_states = np.stack([s for _, s in per_camera.values()])
    out[NAIVE_AVERAGE] = sequence(naive_average(stacked_positions, stacked_states))
    out[WEIGHTED_AVERAGE] = sequence(confidence_weighted_average(stacked_positions,
                                                                 stacked_states))
    out[WINNER_TAKES_ALL] = sequence(winner_takes_all(stacked_positions, stacked_states))
    return out
