"""Metrics that judge a fused estimate against ground truth.

Both sides are :class:`~skelfuse.model.recording.PoseSequence` objects: world frame, metres, seconds
on the world clock. :func:`evaluate` first brings the estimate onto the truth
(:func:`align_to_truth`):

- **time**: each truth frame takes the estimate frame nearest in time, within half the truth's
  median frame period (:func:`skelfuse.sync.match_frames`); truth frames without one count as
  not estimated;
- **persons**: estimate persons go to truth persons by the one-to-one assignment with the
  least sum of mean joint distances (person ids need not agree; extra persons on either side
  stay unmatched);
- **joints**: an estimate on another skeleton is carried over by joint name, which works when
  its joints are a subset of the truth's (a fused CSV that left some joints out is read as
  the smallest skeleton naming the rest).

A *joint-frame* is one joint of one truth person in one truth frame. It is *estimated* where
the truth and the aligned estimate are both finite; every figure except coverage is taken
over the estimated joint-frames only.

The total squared error is the thesis's figure of merit (chapter 4.1.1): the sum over joints
and frames of the squared discrepancies in x, y and z, in m². It grows with the length of the
sequence, so compare it only between estimates of the same recording.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..model.recording import PoseSequence
from ..model.skeletons import SkeletonDefinition
from ..sync.match import match_frames, median_period, take_frames

__all__ = [
    "PCK_THRESHOLDS_M",
    "Alignment",
    "Evaluation",
    "align_to_truth",
    "check_pose_sequence",
    "evaluate",
    "mpjpe_mm",
    "rigid_mpjpe_mm",
]

#: Distance thresholds of the two PCK figures, metres.
PCK_THRESHOLDS_M = (0.05, 0.10)

#: The lag search tries estimate shifts of -MAX_LAG_FRAMES..+MAX_LAG_FRAMES truth frames.
MAX_LAG_FRAMES = 15


@dataclass(frozen=True, eq=False)
class Alignment:
    """An estimate brought onto the truth's frames, persons and joints.

    Attributes
    ----------
    positions:
        ``(T, P, J, 3)`` float64 metres, world frame: the estimate at each truth frame ``T``
        for each truth person ``P`` on the truth's joints ``J``; NaN where not estimated.
    frame_index:
        ``(T,)`` intp: the estimate frame standing for each truth frame, -1 for none.
    person_matches:
        ``(truth person id, estimate person id)`` of every matched pair, in truth order.
    """

    positions: np.ndarray
    frame_index: np.ndarray
    person_matches: tuple[tuple[int, int], ...]


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Every figure of one estimate against the truth (see the module docstring for terms).

    Distances are in millimetres, accelerations in m/s², shares in 0..1 (the table shows %).
    A figure that has nothing to be taken over (no estimated joint-frames) is NaN.

    Attributes
    ----------
    joint_names, bone_names:
        The truth skeleton's ``J`` joint names and ``J - 1`` bone names (``"Parent-Child"``).
    mpjpe_mm:
        Mean per-joint position error: mean Euclidean distance over estimated joint-frames.
    mpjpe_per_joint_mm:
        ``(J,)`` the same per joint (over frames and persons).
    mpjpe_per_frame_mm:
        ``(T,)`` the same per truth frame (over persons and joints); NaN where not estimated.
    total_squared_error_m2:
        Sum of squared distances over estimated joint-frames (thesis, chapter 4.1.1).
    pck_5cm, pck_10cm:
        Share of estimated joint-frames within 5 cm / 10 cm of the truth.
    jitter_m_s2, jitter_truth_m_s2:
        Mean magnitude of the acceleration (second difference over the truth's timestamps,
        ``(x[t+1] - 2 x[t] + x[t-1]) / dt²`` for even steps) of the estimate, and of the truth
        on the very same joint-frames: those estimated in three consecutive truth frames.
        Noise shows as the estimate's jitter exceeding the truth's.
    lag_ms:
        The time shift of the estimate that best aligns it with the truth, positive when the
        estimate lags behind (see :func:`evaluate`).
    bone_length_std_mm:
        ``(J - 1,)`` per bone of ``skeleton.bones``: the standard deviation of the estimate's
        bone length over frames, per person, averaged over persons.
    bone_length_std_median_mm, bone_length_std_truth_median_mm:
        Median over bones of that figure, for the estimate and for the truth itself.
    coverage:
        Share of the truth's joint-frames (where the truth is finite) that are estimated.
    left_right_error_rate:
        Share of estimated ``(frame, person, mirror pair)`` where the estimate's left joint is
        nearer the truth's right one *and* its right joint nearer the truth's left one.
    frames, matched_frames:
        Truth frames, and how many of them have an estimate frame.
    joint_frames, truth_joint_frames:
        Estimated joint-frames, and the truth's finite joint-frames.
    person_matches:
        ``(truth person id, estimate person id)`` pairs.
    """

    joint_names: tuple[str, ...]
    bone_names: tuple[str, ...]
    mpjpe_mm: float
    mpjpe_per_joint_mm: np.ndarray
    mpjpe_per_frame_mm: np.ndarray
    total_squared_error_m2: float
    pck_5cm: float
    pck_10cm: float
    jitter_m_s2: float
    jitter_truth_m_s2: float
    lag_ms: float
    bone_length_std_mm: np.ndarray
    bone_length_std_median_mm: float
    bone_length_std_truth_median_mm: float
    coverage: float
    left_right_error_rate: float
    frames: int
    matched_frames: int
    joint_frames: int
    truth_joint_frames: int
    person_matches: tuple[tuple[int, int], ...]

    def to_dict(self) -> dict[str, Any]:
        """Every figure as JSON-ready Python values (NaN becomes ``None``).

        Per-joint and per-bone figures are objects keyed by joint and bone name; the per-frame
        MPJPE is a list in truth frame order.
        """
        def number(value: float) -> float | None:
            return float(value) if np.isfinite(value) else None

        return {
            "mpjpe_mm": number(self.mpjpe_mm),
            "total_squared_error_m2": number(self.total_squared_error_m2),
            "pck_5cm": number(self.pck_5cm),
            "pck_10cm": number(self.pck_10cm),
            "jitter_m_s2": number(self.jitter_m_s2),
            "jitter_truth_m_s2": number(self.jitter_truth_m_s2),
            "lag_ms": number(self.lag_ms),
            "bone_length_std_median_mm": number(self.bone_length_std_median_mm),
            "bone_length_std_truth_median_mm": number(self.bone_length_std_truth_median_mm),
            "coverage": number(self.coverage),
            "left_right_error_rate": number(self.left_right_error_rate),
            "frames": self.frames,
            "matched_frames": self.matched_frames,
            "joint_frames": self.joint_frames,
            "truth_joint_frames": self.truth_joint_frames,
            "person_matches": [{"truth": t, "estimate": e} for t, e in self.person_matches],
            "mpjpe_per_joint_mm": {
                name: number(v)
                for name, v in zip(self.joint_names, self.mpjpe_per_joint_mm, strict=True)
            },
            "bone_length_std_mm": {
                name: number(v)
                for name, v in zip(self.bone_names, self.bone_length_std_mm, strict=True)
            },
            "mpjpe_per_frame_mm": [number(v) for v in self.mpjpe_per_frame_mm],
        }


# --------------------------------------------------------------------------------------
# Alignment


def check_pose_sequence(sequence: PoseSequence, what: str = "pose sequence") -> None:
    """Raise :class:`~skelfuse.errors.InputError` unless ``sequence``'s timestamps are usable.

    They must be at least one, finite and strictly increasing; ``what`` names the sequence in
    the message (``"truth"``, ``"estimate"``).
    """
    times = sequence.timestamps
    if times.size == 0:
        raise InputError(f"the {what} has no frames")
    if not np.isfinite(times).all():
        raise InputError(f"the {what} has a timestamp that is not a finite number")
    if (np.diff(times) <= 0).any():
        k = int(np.flatnonzero(np.diff(times) <= 0)[0]) + 1
        raise InputError(f"the {what}'s timestamps are not strictly increasing", frame=k)


def _on_skeleton(estimate: PoseSequence, skeleton: SkeletonDefinition) -> np.ndarray:
    """``(T_e, P_e, J, 3)`` the estimate's positions on ``skeleton``'s joints, by joint name."""
    source = estimate.skeleton
    if source.name == skeleton.name:
        return estimate.positions
    has_data = np.isfinite(estimate.positions).all(axis=-1).any(axis=(0, 1))
    names = [source.joint_names[j] for j in np.flatnonzero(has_data)]
    foreign = [n for n in names if not skeleton.has_joint(n)]
    if foreign:
        raise InputError(
            f"skeleton mismatch: the estimate's joints ({source.title}) are not all joints of "
            f"the truth's {skeleton.title} skeleton (no {', '.join(foreign[:4])}"
            f"{', …' if len(foreign) > 4 else ''})"
        )
    out = np.full((*estimate.positions.shape[:2], skeleton.n_joints, 3), np.nan)
    out[..., skeleton.indices(names), :] = estimate.positions[..., has_data, :]
    return out


def _person_costs(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``(P_e, P_t)`` mean joint distance (m) of each pair over shared joint-frames; inf if none.

    ``estimate`` ``(T, P_e, J, 3)`` and ``truth`` ``(T, P_t, J, 3)`` on the same frames.
    """
    costs = np.full((estimate.shape[1], truth.shape[1]), np.inf)
    for a in range(estimate.shape[1]):  # persons are few; frames and joints are vectorised
        distance = np.linalg.norm(estimate[:, a, None] - truth, axis=-1)  # (T, P_t, J)
        ok = np.isfinite(distance)
        count = ok.sum(axis=(0, 2))
        total = np.where(ok, distance, 0.0).sum(axis=(0, 2))
        costs[a] = np.where(count > 0, total / np.maximum(count, 1), np.inf)
    return costs


def _assign(costs: np.ndarray) -> list[tuple[int, int]]:
    """Index pairs ``(estimate, truth)`` of the least-cost one-to-one assignment, finite only."""
    from scipy.optimize import linear_sum_assignment

    if costs.size == 0 or not np.isfinite(costs).any():
        return []
    # pairs that share no joint-frame must never be chosen over real ones
    big = 1.0 + 2.0 * costs[np.isfinite(costs)].max() * max(costs.shape)
    rows, cols = linear_sum_assignment(np.where(np.isfinite(costs), costs, big))
    return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True)
            if np.isfinite(costs[r, c])]


def align_to_truth(estimate: PoseSequence, truth: PoseSequence) -> Alignment:
    """Bring ``estimate`` onto ``truth``'s frames, persons and joints (module docstring).

    Raises :class:`~skelfuse.errors.InputError` for timestamps that are not strictly
    increasing and for an estimate whose joints are not all joints of the truth's skeleton.
    """
    check_pose_sequence(truth, "truth")
    check_pose_sequence(estimate, "estimate")
    positions = _on_skeleton(estimate, truth.skeleton)
    tolerance = 0.5 * median_period(truth.timestamps)
    frame_index = match_frames(estimate.timestamps, truth.timestamps, tolerance=tolerance)
    on_truth_frames = take_frames(positions, frame_index)  # (T, P_e, J, 3)
    pairs = _assign(_person_costs(on_truth_frames, truth.positions))
    aligned = np.full(truth.positions.shape, np.nan)
    matches = []
    for e, t in sorted(pairs, key=lambda pair: pair[1]):
        aligned[:, t] = on_truth_frames[:, e]
        matches.append((int(truth.person_ids[t]), int(estimate.person_ids[e])))
    return Alignment(aligned, frame_index, tuple(matches))


def mpjpe_mm(estimate: PoseSequence, truth: PoseSequence) -> float:
    """Mean per-joint position error (mm) of ``estimate`` against ``truth``, nothing else.

    The same figure as :attr:`Evaluation.mpjpe_mm`, without the rest of :func:`evaluate`;
    NaN when nothing is estimated.
    """
    aligned = align_to_truth(estimate, truth).positions
    distance = np.linalg.norm(aligned - truth.positions, axis=-1)
    return float(_mean(distance, np.isfinite(distance))) * 1000.0


def rigid_mpjpe_mm(estimate: PoseSequence, truth: PoseSequence) -> float:
    """MPJPE (mm) after the one rigid motion that best maps the whole ``estimate`` onto the
    ``truth`` (least squares over every joint-frame both hold): for an estimate in a world
    frame of its own, such as one fused with a calibration made from the skeletons (its
    floor and heading are not the truth's). NaN when fewer than three joint-frames match."""
    from ..model.geometry import apply, kabsch

    est = align_to_truth(estimate, truth).positions.reshape(-1, 3)
    ref = truth.positions.reshape(-1, 3)
    ok = np.isfinite(est).all(axis=1) & np.isfinite(ref).all(axis=1)
    if ok.sum() < 3:
        return float("nan")
    aligned = apply(kabsch(est[ok], ref[ok]), est[ok])
    return 1000.0 * float(np.linalg.norm(aligned - ref[ok], axis=1).mean())


# --------------------------------------------------------------------------------------
# Figures on aligned arrays


def _mean(values: np.ndarray, mask: np.ndarray, axis: int | tuple[int, ...] | None = None):
    """Mean of ``values`` where ``mask`` holds, over ``axis``; NaN where nothing is left."""
    count = mask.sum(axis=axis)
    total = np.where(mask, values, 0.0).sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _acceleration(positions: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``(T-2, ...)`` second derivative (m/s²) of ``(T, ...)`` positions at frames 1..T-2.

    Three-point formula for uneven steps; ``(x[t+1] - 2 x[t] + x[t-1]) / dt²`` for even ones.
    """
    shape = (-1,) + (1,) * (positions.ndim - 1)
    before = (times[1:-1] - times[:-2]).reshape(shape)
    after = (times[2:] - times[1:-1]).reshape(shape)
    velocity_before = (positions[1:-1] - positions[:-2]) / before
    velocity_after = (positions[2:] - positions[1:-1]) / after
    return 2.0 * (velocity_after - velocity_before) / (before + after)


def _lag_frames(estimate: np.ndarray, truth: np.ndarray, max_shift: int) -> float:
    """Shift (truth frames, positive = the estimate lags) that best aligns the two.

    Every shift ``s`` compares ``estimate[t + s]`` with ``truth[t]`` over the same truth frames
    ``t`` (the middle of the sequence), so the errors of different shifts are comparable.
    The integer shift of least MPJPE is refined by the vertex of the parabola through the
    mean *squared* errors at it and its two neighbours: for smooth motion the squared error
    is quadratic in a sub-frame shift, while the MPJPE is V-shaped and would pull the vertex
    toward the integer.
    """
    n = truth.shape[0]
    reach = min(max_shift, (n - 1) // 3)
    if reach < 1:
        return np.nan
    target = truth[reach:n - reach]
    shifts = np.arange(-reach, reach + 1)
    mpjpe = np.full(shifts.size, np.inf)
    mse = np.full(shifts.size, np.inf)
    for k, shift in enumerate(shifts):  # 31 shifts at most; frames and joints are vectorised
        squared = ((estimate[reach + shift:n - reach + shift] - target) ** 2).sum(axis=-1)
        ok = np.isfinite(squared)
        if ok.any():
            mpjpe[k] = np.sqrt(squared[ok]).mean()
            mse[k] = squared[ok].mean()
    best = int(np.argmin(mpjpe))
    if not np.isfinite(mpjpe[best]):
        return np.nan
    if mpjpe[best] == 0.0 or best in (0, shifts.size - 1):
        return float(shifts[best])  # an exact match needs no refinement; an edge has no side
    left, centre, right = mse[best - 1:best + 2]
    curvature = left - 2.0 * centre + right
    if not np.isfinite(curvature) or curvature <= 0:
        return float(shifts[best])
    offset = 0.5 * (left - right) / curvature
    return float(shifts[best] + np.clip(offset, -0.5, 0.5))


def _bone_std(positions: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """``(n_bones,)`` std (m) of each bone's length over frames, per person, mean over persons.

    ``positions`` ``(T, P, J, 3)``; a person needs two frames with the bone to count.
    """
    lengths = np.linalg.norm(positions[..., bones[:, 1], :] - positions[..., bones[:, 0], :],
                             axis=-1)  # (T, P, n_bones)
    ok = np.isfinite(lengths)
    mean = _mean(lengths, ok, axis=0)
    variance = _mean((lengths - mean) ** 2, ok, axis=0)
    std = np.where(ok.sum(axis=0) >= 2, np.sqrt(variance), np.nan)  # (P, n_bones)
    return _mean(std, np.isfinite(std), axis=0)


def _median(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.median(finite)) if finite.size else float("nan")


def evaluate(
    estimate: PoseSequence, truth: PoseSequence, *, max_lag_frames: int = MAX_LAG_FRAMES
) -> Evaluation:
    """Judge ``estimate`` against ``truth``: MPJPE, total squared error, PCK, jitter, lag, ….

    Parameters
    ----------
    estimate:
        Fused (or single-camera) skeletons, world frame, metres, on the world clock; any frame
        rate, any person ids, the truth's skeleton or a subset of its joints by name.
    truth:
        Ground truth, world frame, metres.
    max_lag_frames:
        The lag search tries integer shifts of the estimate from ``-max_lag_frames`` to
        ``+max_lag_frames`` truth frames (fewer on sequences shorter than three times that),
        takes the one of least MPJPE and refines it to a fraction of a frame with the vertex
        of the parabola through the mean squared errors at it and its two neighbours (the
        squared error is quadratic in a small shift, the MPJPE V-shaped). Every shift is
        compared over the same truth frames. A lag beyond the range shows as its edge.

    Returns
    -------
    Evaluation
        See its attributes for every figure's definition and unit.
    """
    alignment = align_to_truth(estimate, truth)
    est = alignment.positions  # (T, P, J, 3) metres
    ref = truth.positions
    skeleton = truth.skeleton
    truth_ok = np.isfinite(ref).all(axis=-1)  # (T, P, J)
    ok = truth_ok & np.isfinite(est).all(axis=-1)
    squared = ((est - ref) ** 2).sum(axis=-1)
    distance = np.sqrt(squared)  # (T, P, J) metres; NaN where not estimated

    times = truth.timestamps
    ok3 = ok[:-2] & ok[1:-1] & ok[2:]
    if times.size >= 3:
        jitter = _mean(np.linalg.norm(_acceleration(est, times), axis=-1), ok3)
        jitter_truth = _mean(np.linalg.norm(_acceleration(ref, times), axis=-1), ok3)
    else:
        jitter = jitter_truth = np.nan

    pairs = skeleton.mirror_pairs
    left_est, right_est = est[..., pairs[:, 0], :], est[..., pairs[:, 1], :]
    left_ref, right_ref = ref[..., pairs[:, 0], :], ref[..., pairs[:, 1], :]
    pair_ok = ok[..., pairs[:, 0]] & ok[..., pairs[:, 1]]
    swapped = (
        (np.linalg.norm(left_est - right_ref, axis=-1) < np.linalg.norm(left_est - left_ref,
                                                                        axis=-1))
        & (np.linalg.norm(right_est - left_ref, axis=-1) < np.linalg.norm(right_est - right_ref,
                                                                          axis=-1))
    )

    period = median_period(times)
    bone_std = _bone_std(est, skeleton.bones)
    names = skeleton.joint_names
    joint_frames = int(ok.sum())
    truth_joint_frames = int(truth_ok.sum())
    return Evaluation(
        joint_names=names,
        bone_names=tuple(f"{names[p]}-{names[c]}" for p, c in skeleton.bones),
        mpjpe_mm=float(_mean(distance, ok)) * 1000.0,
        mpjpe_per_joint_mm=_mean(distance, ok, axis=(0, 1)) * 1000.0,
        mpjpe_per_frame_mm=_mean(distance, ok, axis=(1, 2)) * 1000.0,
        total_squared_error_m2=float(np.where(ok, squared, 0.0).sum()),
        pck_5cm=float(_mean(distance <= PCK_THRESHOLDS_M[0], ok)),
        pck_10cm=float(_mean(distance <= PCK_THRESHOLDS_M[1], ok)),
        jitter_m_s2=float(jitter),
        jitter_truth_m_s2=float(jitter_truth),
        lag_ms=_lag_frames(est, ref, max_lag_frames) * period * 1000.0,
        bone_length_std_mm=bone_std * 1000.0,
        bone_length_std_median_mm=_median(bone_std) * 1000.0,
        bone_length_std_truth_median_mm=_median(_bone_std(ref, skeleton.bones)) * 1000.0,
        coverage=joint_frames / truth_joint_frames if truth_joint_frames else float("nan"),
        left_right_error_rate=float(_mean(swapped, pair_ok)),
        frames=int(times.size),
        matched_frames=int((alignment.frame_index >= 0).sum()),
        joint_frames=joint_frames,
        truth_joint_frames=truth_joint_frames,
        person_matches=alignment.person_matches,
    )
