"""Calibrate a rig from one person moving around in it: :func:`calibrate`.

1. **Tracks**: each camera's best-tracked person, tracked joints only (:mod:`.tracks`).
2. **Clock offsets**: candidates from the correlation of motion signals (:mod:`.timing`);
   per pair the candidate whose spatial fit explains the joints best wins and is refined to a
   fraction of a frame; pairwise offsets are made consistent by least squares.
3. **Pairs**: RANSAC over frames with per-frame left/right labelling (:mod:`.pairs`), then a
   spanning tree of the best-supported pairs gives every camera an initial pose.
4. **Refinement** of all cameras at once (:mod:`.refine`), and a last sub-frame correction
   of each clock offset against the consensus.
5. **Floor and world frame** (:mod:`.floor`), and the **quality report** (:mod:`.quality`).

Several *takes* of one fixed rig (the same cameras, recorded separately, such as the
Northwestern-UCLA triplets) calibrate together: the poses are shared, each take has its own
clock offsets.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.calibration import Calibration, CameraCalibration
from ..model.geometry import compose, invert
from ..model.recording import Recording
from .floor import fit_floor, world_frame
from .pairs import FRAME_THRESHOLD, PairFit, fit_pair, frame_residuals, pair_residual, row_median
from .quality import assess
from .refine import refine_rig
from .timing import candidate_offsets, consistent_offsets
from .tracks import Track, main_track, on_grid, sample

__all__ = ["calibrate", "retime"]

#: Sub-frame steps tried around a clock offset (in frame periods).
FINE_STEPS = np.array([-1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0])
#: Candidate clock offsets are told apart on at most about this many frames of the pair.
CANDIDATE_FRAMES = 600
#: Passes of the sub-frame clock correction (the second takes random:0 from 0.61 frame to 0.07).
CLOCK_PASSES = 2

#: A take whose residual exceeds this many times the takes' median is left out.
TAKE_OUTLIER = 2.5


@dataclass
class _Take:
    tracks: list[Track]
    offsets: np.ndarray  # (C,) seconds
    used: bool = True
    residual_mm: float = float("nan")


def _pair_points(a: Track, b: Track, offset_a: float, offset_b: float):
    """Both cameras' joints at camera a's frame times (world clock)."""
    times = a.times + offset_a
    return sample(a, times, offset_a), sample(b, times, offset_b)


def _best_candidate(a: Track, b: Track, mirror: np.ndarray, rng) -> tuple[float, float]:
    """(offset_b - offset_a, weight) for one take's pair: the correlation candidate whose
    quick spatial fit explains the most frames best (frames / median residual), refined
    between frames. A wrong offset leaves few frames a rigid pose can explain."""
    best = (0.0, 0.0, None)
    for candidate in candidate_offsets(a, b):
        pa, pb = _pair_points(a, b, 0.0, candidate.offset)
        # a quick fit on at most CANDIDATE_FRAMES frames: enough to tell a right offset from
        # a wrong one
        every = max(1, len(pa) // CANDIDATE_FRAMES)
        fit = fit_pair(pa[::every], pb[::every], mirror, rng, hypotheses=16, scored=120,
                       refinements=2)
        if fit is None:
            continue
        support = every * fit.n_frames / max(fit.median_mm, 1.0)
        if support > best[0]:
            best = (support, candidate.offset, fit)
    support, offset, fit = best
    if fit is None:
        return 0.0, 0.0
    steps = FINE_STEPS * b.period
    scores = []
    for step in steps:
        pa, pb = _pair_points(a, b, 0.0, offset + step)
        scores.append(pair_residual(fit.a_from_b, pa, pb, mirror))
    scores = np.array(scores)
    i = int(np.argmin(scores))
    refined = offset + steps[i]
    if 0 < i < len(steps) - 1 and np.isfinite(scores[i - 1:i + 2]).all():
        x = steps[i - 1:i + 2]
        coeffs = np.polyfit(x, scores[i - 1:i + 2], 2)
        if coeffs[0] > 0:
            refined = offset + float(np.clip(-coeffs[1] / (2 * coeffs[0]), x[0], x[2]))
    return refined, support


def _takes(recordings: Sequence[Recording]) -> tuple[list[str], list[list[Track]]]:
    names = recordings[0].camera_names
    takes = []
    for recording in recordings:
        if sorted(recording.camera_names) != sorted(names):
            raise InputError(f"every take must have the same cameras: {', '.join(names)} "
                             f"against {', '.join(recording.camera_names)}")
        takes.append([main_track(recording.cameras[n]) for n in names])
    skeleton = takes[0][0].skeleton
    for track in takes[0]:
        if track.skeleton.name != skeleton.name:
            raise InputError(f"camera {track.name!r} reports {track.skeleton.title} joints and "
                             f"{takes[0][0].name!r} {skeleton.title} joints: calibrate cameras "
                             "of one kind together")
    return names, takes


def _has_data(track: Track) -> bool:
    return bool(np.isfinite(track.positions).any())


def _drop_duplicates(takes: list[list[Track]], names: list[str]
                     ) -> tuple[list[str], list[tuple[str, str]]]:
    """Leave out two cameras whose data in a take is the same, whole or shifted in time (a
    slip in a dataset: which file is the real one cannot be told, and a copy says nothing
    about where a camera is); returns warnings and the pairs of names found copied."""
    warnings, copies = [], []
    for t, tracks in enumerate(takes):
        rows = [{frame.tobytes() for frame in track.positions
                 if np.isfinite(frame).any()} for track in tracks]
        for j in range(len(tracks)):
            for i in range(j):
                if rows[i] and rows[j] and len(rows[i] & rows[j]) > 0.5 * min(
                        len(rows[i]), len(rows[j])):
                    for c in (i, j):
                        tracks[c].positions = np.full_like(tracks[c].positions, np.nan)
                    copies.append((names[i], names[j]))
                    warnings.append(f"take {t + 1}: cameras {names[i]} and {names[j]} hold "
                                    "the same data; both are left out of this take")
    return warnings, copies


def _pooled_fits(states: list[_Take], mirror: np.ndarray, rng) -> dict[tuple[int, int], PairFit]:
    """Every pair's fit over the frames of every take, each take on its own clocks."""
    n = len(states[0].tracks)
    fits: dict[tuple[int, int], PairFit] = {}
    for i in range(n):
        for j in range(i + 1, n):
            parts = [_pair_points(t.tracks[i], t.tracks[j], t.offsets[i], t.offsets[j])
                     for t in states]
            fit = fit_pair(np.concatenate([p[0] for p in parts]),
                           np.concatenate([p[1] for p in parts]), mirror, rng)
            if fit is not None:
                fits[(i, j)] = fit
    return fits


def _shift_fit(base: Track, track: Track, offset_base: float, offset: float,
               pose: np.ndarray, mirror: np.ndarray) -> tuple[float, float]:
    """``(score, median residual m)`` of camera ``track`` at clock ``offset`` against
    ``base``, its pose known: the frames it explains (residual under
    :data:`FRAME_THRESHOLD`) over how well; ``(0, inf)`` with fewer than 5 such frames."""
    pa, pb = _pair_points(base, track, offset_base, offset)
    straight, crossed = frame_residuals(pose, pa, pb, mirror)
    residual = np.minimum(straight, crossed)
    good = residual[residual < FRAME_THRESHOLD]
    if good.size < 5:
        return 0.0, float("inf")
    median = float(np.median(good))
    return good.size / max(median, 1e-3), median


def _retime(take: _Take, poses: np.ndarray, ref: int, mirror: np.ndarray,
            reach: float = 2.0, stride: int = 1, subframe: bool = False) -> None:
    """Re-estimate a take's clock offsets against the reference camera, the rig's poses
    known: whole-frame shifts within ``reach`` s, scored by how many frames the pose
    explains and how well (short takes correlate too weakly to trust alone). ``stride``
    tries every so many frames first, then the frames around the best; ``subframe`` then
    places a timestamped camera's clock between frames (the vertex of a parabola through
    the median residuals at the best shift and its neighbours)."""
    base = take.tracks[ref]
    for c, track in enumerate(take.tracks):
        if c == ref or not _has_data(track):
            continue
        frames = round(reach / track.period)

        def fit(step, c=c, track=track):
            return _shift_fit(base, track, take.offsets[ref],
                              take.offsets[c] + step * track.period, poses[c], mirror)

        scores = {int(step): fit(step) for step in range(-frames, frames + 1, stride)}
        if stride > 1:
            top = max(scores, key=lambda step: scores[step][0])
            for step in range(top - stride + 1, top + stride):
                if -frames <= step <= frames and step not in scores:
                    scores[step] = fit(step)
        best = max(scores, key=lambda step: scores[step][0])
        if scores[best][0] <= 0:
            continue
        shift = best * track.period
        if subframe and not track.nominal:
            near = [scores.get(step) or fit(step) for step in (best - 1, best, best + 1)]
            medians = np.array([m for _, m in near])
            if np.isfinite(medians).all():
                curve = np.polyfit([-1.0, 0.0, 1.0], medians, 2)
                if curve[0] > 0:
                    shift += float(np.clip(-curve[1] / (2 * curve[0]), -1, 1)) * track.period
        take.offsets[c] += shift


def _tree(n: int, reference: int, fits: dict[tuple[int, int], PairFit], names: list[str]
          ) -> np.ndarray:
    """Initial poses (reference frame from each camera's) from the best-supported pairs
    (a maximum spanning tree grown from the reference, Prim's algorithm)."""
    poses = np.full((n, 4, 4), np.nan)
    poses[reference] = np.eye(4)
    placed = {reference}
    while len(placed) < n:
        best = None
        for (i, j), fit in fits.items():
            if (i in placed) == (j in placed):
                continue
            weight = fit.n_frames / max(fit.median_mm, 1.0)
            if best is None or weight > best[0]:
                best = (weight, i, j, fit)
        if best is None:
            missing = [names[c] for c in range(n) if c not in placed]
            raise InputError(f"camera {missing[0]!r} shares too few well-tracked frames with "
                             "the other cameras to calibrate (walk where it and another "
                             "camera both see you)")
        _, i, j, fit = best
        if i in placed:  # fit maps j's frame to i's
            poses[j] = compose(poses[i], fit.a_from_b)
            placed.add(j)
        else:
            poses[i] = compose(poses[j], invert(fit.a_from_b))
            placed.add(i)
    return poses


def calibrate(
    recordings: Recording | Sequence[Recording],
    reference: str | None = None,
    *,
    time_offsets: bool = True,
    seed: int = 0,
) -> Calibration:
    """Calibrate every camera of ``recordings`` (one, or several takes of one rig).

    Parameters
    ----------
    recordings:
        One recording, or several takes with the same cameras (the poses are shared, each
        take gets its own clock offsets).
    reference:
        The camera whose clock is the world clock and whose heading sets the world's z
        (default: the first).
    time_offsets:
        Estimate clock offsets (default); False trusts the timestamps as they are.
    seed:
        Seeds the RANSAC draws, so a calibration is repeatable.

    Returns
    -------
    Calibration
        World frame y up, floor at y = 0, origin under the centre of the walked area; the
        quality report under ``extra["quality"]``, and per-take offsets under
        ``extra["takes"]`` when there are several takes.
    """
    started = time.perf_counter()
    if isinstance(recordings, Recording):
        recordings = [recordings]
    if not recordings:
        raise InputError("no recording to calibrate")
    names, takes = _takes(recordings)
    warnings, copies = _drop_duplicates(takes, names)
    n = len(names)
    if n < 2:
        raise InputError("calibration needs at least two cameras")
    if max(sum(map(_has_data, tracks)) for tracks in takes) < 2:
        # every take lost its views to copies: nothing is left to calibrate
        if copies:
            a, b = copies[0]
            raise InputError(f"cameras {a} and {b} hold the same data: nothing to calibrate")
        raise InputError("no two cameras have data to calibrate from")
    reference = names[0] if reference is None else reference
    if reference not in names:
        raise InputError(f"reference camera {reference!r} is not an input "
                         f"(cameras: {', '.join(names)})")
    ref = names.index(reference)
    skeleton = takes[0][0].skeleton
    mirror = skeleton.mirror.astype(np.intp)
    rng = np.random.default_rng(seed)

    # clock offsets per take
    states = []
    for tracks in takes:
        offsets = np.zeros(n)
        if time_offsets:
            estimates = {}
            for i in range(n):
                for j in range(i + 1, n):
                    estimates[(i, j)] = _best_candidate(tracks[i], tracks[j], mirror, rng)
            offsets = consistent_offsets(n, ref, estimates)
            for c, track in enumerate(tracks):
                if track.nominal:
                    offsets[c] = round(offsets[c] / track.period) * track.period
        states.append(_Take(tracks, offsets))

    # pairwise fits over every take, then a tree of initial poses; several takes then
    # re-time each take against those poses, and fit again
    poses = _tree(n, ref, _pooled_fits(states, mirror, rng), names)
    if time_offsets and len(states) > 1:
        for take in states:
            _retime(take, poses, ref, mirror)
        poses = _tree(n, ref, _pooled_fits(states, mirror, rng), names)

    def grid_all():
        used = [t for t in states if t.used]
        grids = [on_grid(t.tracks, list(t.offsets)) for t in used]
        return used, grids, np.concatenate([g.positions for g in grids], axis=1)

    used, grids, positions = grid_all()
    refined = refine_rig(positions, poses, mirror, ref)
    if time_offsets:
        # the last sub-frame corrections of each clock against the others' consensus: twice,
        # since each camera is measured against the others' clocks as they stood
        for _ in range(CLOCK_PASSES):
            for take, ticks, grid in _spans(used, grids):
                _refine_clocks(take, grid.times, refined, ticks, mirror, ref)
            used, grids, positions = grid_all()
            refined = refine_rig(positions, refined.poses, mirror, ref, offsets=refined.offsets)
    if len(states) > 2:
        # a take that does not fit the rig (a camera knocked, a bad cut) is left out
        _take_residuals(refined, used, grids)
        typical = float(np.nanmedian([t.residual_mm for t in used]))
        for t, take in enumerate(states):
            if take.used and take.residual_mm > max(TAKE_OUTLIER * typical, 60.0):
                take.used = False
                warnings.append(f"take {t + 1} does not fit the rig (residual median "
                                f"{take.residual_mm:.0f} mm, {typical:.0f} mm typical): "
                                "left out")
        if len(used) != sum(t.used for t in states):
            used, grids, positions = grid_all()
            refined = refine_rig(positions, refined.poses, mirror, ref, offsets=refined.offsets)
        _take_residuals(refined, used, grids)

    consensus = refined.consensus()
    times = np.concatenate([g.times for g in grids])
    floor = fit_floor(consensus, times, skeleton, rng)
    world_from_ref = world_frame(floor, consensus, skeleton.root)
    period = takes[0][ref].period
    quality = assess(refined, names, skeleton, period)
    quality["advice"] = warnings + quality["advice"]
    cameras = {}
    for c, name in enumerate(names):
        entry = quality["cameras"][name]
        cameras[name] = CameraCalibration(
            compose(world_from_ref, refined.poses[c]), float(states[0].offsets[c]),
            {"residual_median_mm": entry["median_mm"], "residual_p95_mm": entry["p95_mm"],
             "frames_used": entry["frames_used"], "mirrored_share": entry["mirrored_share"],
             **({"reference": True} if c == ref else {})})
    extra = {
        "method": "skeleton RANSAC + joint refinement (skelfuse calibrate)",
        "reference": reference,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "floor_method": floor.method,
        "quality": quality,
        "seconds": round(time.perf_counter() - started, 2),
    }
    if len(states) > 1:
        extra["takes"] = [
            {"cameras": {name: recording.cameras[name].metadata.get("path")
                         for name in names},
             "time_offsets": {name: float(t.offsets[c]) for c, name in enumerate(names)},
             "used": t.used, "residual_median_mm": round(t.residual_mm, 1)}
            for recording, t in zip(recordings, states, strict=True)]
    return Calibration(cameras, floor_normal=np.array([0.0, 1.0, 0.0]), floor_d=0.0,
                       extra=extra)


def retime(recording: Recording, calibration: Calibration, *, reach: float = 2.0
           ) -> dict[str, float]:
    """Each camera's clock offset (s) in ``recording``, a take of a rig ``calibration``
    already knows: the cameras' poses are fixed, so only their clocks are found, as
    :func:`calibrate` re-times its takes (whole frames within ``reach`` s of the timestamps,
    scored by how many frames the poses explain, every third frame first, then around the
    best; between frames for timestamped cameras). Against the calibration's reference
    camera when the take has it, else its first camera with data; a camera the calibration
    lacks is an :class:`InputError`."""
    names = recording.camera_names
    for name in names:
        calibration.camera(name)
    tracks = [main_track(recording.cameras[name]) for name in names]
    with_data = [c for c, track in enumerate(tracks) if _has_data(track)]
    if len(with_data) < 2:
        return {name: 0.0 for name in names}
    reference = calibration.extra.get("reference")
    ref = names.index(reference) if reference in names and names.index(reference) in with_data \
        else with_data[0]
    world_from_ref = calibration.cameras[names[ref]].world_from_camera
    poses = np.stack([compose(invert(world_from_ref), calibration.cameras[n].world_from_camera)
                      for n in names])
    take = _Take(tracks, np.zeros(len(names)))
    _retime(take, poses, ref, tracks[0].skeleton.mirror.astype(np.intp), reach, stride=3,
            subframe=True)
    return {name: float(take.offsets[c]) for c, name in enumerate(names)}


def _spans(used: list[_Take], grids: list) -> list:
    """``(take, tick slice, grid)`` of each used take within the pooled ticks."""
    out, start = [], 0
    for take, grid in zip(used, grids, strict=True):
        out.append((take, slice(start, start + len(grid.times)), grid))
        start += len(grid.times)
    return out


def _take_residuals(refined, used: list[_Take], grids: list) -> None:
    """Each used take's median distance (mm) of the cameras from each other's consensus."""
    distances = np.stack([np.linalg.norm(refined.world[c] - refined.consensus(leave_out=c),
                                         axis=-1) for c in range(refined.world.shape[0])])
    for take, ticks, _ in _spans(used, grids):
        d = distances[:, ticks]
        d = d[np.isfinite(d)]
        take.residual_mm = 1000 * float(np.median(d)) if d.size else float("nan")


def _refine_clocks(take: _Take, times: np.ndarray, refined, ticks: slice,
                   mirror: np.ndarray, ref: int) -> None:
    """Sub-frame clock corrections of one take, every camera against the others' consensus.

    The reference camera is measured too: with many cameras, the others' consensus is mostly
    the others, so they could agree among themselves and drift from the reference together.
    A camera whose clock is off by e against the mean error of the k cameras measures a shift
    of about (k e_c - sum e) / (k - 1); so the corrections are (shift_c - shift_ref)(k - 1)/k.
    Frame-indexed takes (no timestamps) move by whole frames against the reference only."""
    cams = [c for c, track in enumerate(take.tracks) if _has_data(track)]
    shifts = {c: _fine_offset(take.tracks[c], take.offsets[c], times, refined, c, ticks, mirror)
              for c in cams if c != ref or not take.tracks[c].nominal}
    if ref not in shifts or len(cams) < 2:
        for c, shift in shifts.items():
            if c != ref:
                take.offsets[c] += shift
        return
    scale = (len(cams) - 1) / len(cams)
    for c, shift in shifts.items():
        if c != ref:
            take.offsets[c] += (shift - shifts[ref]) * scale


def _fine_offset(track: Track, offset: float, times: np.ndarray, refined, c: int,
                 ticks: slice, mirror: np.ndarray) -> float:
    """Shift (s) of camera ``c``'s clock that best fits the others' consensus."""
    others = refined.consensus(leave_out=c)[ticks]
    pose = refined.poses[c]
    steps = FINE_STEPS * track.period
    if track.nominal:
        steps = np.array([-1.0, 0.0, 1.0]) * track.period
    scores = []
    for step in steps:
        points = sample(track, times, offset + step)
        world = points @ pose[:3, :3].T + pose[:3, 3]
        d = np.linalg.norm(world - others, axis=-1)
        d_mirror = np.linalg.norm(world[:, mirror] - others, axis=-1)
        best = np.fmin(row_median(d), row_median(d_mirror))
        best = best[np.isfinite(best)]
        scores.append(float(np.mean(best[best < 0.1])) if (best < 0.1).sum() >= 10 else np.inf)
    scores = np.array(scores)
    i = int(np.argmin(scores))
    if not np.isfinite(scores[i]):
        return 0.0
    shift = steps[i]
    if not track.nominal and 0 < i < len(steps) - 1:
        x = steps[i - 1:i + 2]
        coeffs = np.polyfit(x, scores[i - 1:i + 2], 2)
        if coeffs[0] > 0:
            shift = float(np.clip(-coeffs[1] / (2 * coeffs[0]), x[0], x[2]))
    return float(shift)
