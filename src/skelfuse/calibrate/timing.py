"""Clock offsets between cameras from the person's own motion.

Before the cameras are calibrated their coordinates cannot be compared, but some things about a
moving person read the same in every camera whatever its pose and whichever side it calls
left: how fast the joints move (median speed over all joints, over the arms and over the
legs) and how far apart the hands and the feet are. Each camera's signals are sampled on a
uniform grid of its own clock, and the shifts that best correlate two cameras' signals (mean
Pearson correlation over the signals) are the candidate offsets between them. Gait repeats
every step, so the spatial fit picks among the best few candidates and refines the winner
between frames. Pairwise offsets are then made consistent by weighted least squares,
the reference camera's clock being the world clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tracks import Track

__all__ = ["OffsetEstimate", "candidate_offsets", "consistent_offsets", "motion_signals"]

#: Shifts are searched while the two signals still overlap by this share of the shorter one.
MIN_OVERLAP = 0.6


def motion_signals(track: Track) -> tuple[float, np.ndarray]:
    """``(start, (S, N) signals)`` of ``track`` on a grid of its own clock at its frame period.

    Signals (NaN where unknown): median joint speed (m/s) over all joints, the arms, the legs;
    mean left-right distance (m) of the hand and of the foot joints. All are unchanged by
    the camera's pose and by mirrored labels.
    """
    sk = track.skeleton
    groups = np.array(sk.groups)
    period = track.period
    times = track.times
    if times.size < 3:
        return float(times[0]) if times.size else 0.0, np.full((5, 0), np.nan)
    velocity = np.diff(track.positions, axis=0) / np.diff(times)[:, None, None]
    speed = np.linalg.norm(velocity, axis=-1)  # (T-1, J)
    mid = (times[1:] + times[:-1]) / 2
    frame_signals = []
    for chosen in (np.ones(sk.n_joints, bool), np.isin(groups, ("arm", "hand")),
                   np.isin(groups, ("leg", "foot"))):
        frame_signals.append((mid, _nanmedian_rows(speed[:, chosen])))
    pairs = sk.mirror_pairs.reshape(-1, 2)
    for group in ("hand", "foot"):
        chosen = pairs[groups[pairs[:, 0]] == group]
        if not len(chosen):
            chosen = pairs[np.isin(groups[pairs[:, 0]], ("arm", "leg")[group == "foot"])]
        d = np.linalg.norm(track.positions[:, chosen[:, 0]] - track.positions[:, chosen[:, 1]],
                           axis=-1)
        frame_signals.append((times, _nanmean_rows(d)))
    start = float(times[0])
    count = int(np.floor((times[-1] - start) / period)) + 1
    grid = start + period * np.arange(count)
    out = np.full((len(frame_signals), count), np.nan)
    for i, (t, v) in enumerate(frame_signals):
        ok = np.isfinite(v)
        if ok.sum() < 2:
            continue
        value = np.interp(grid, t[ok], v[ok])
        # a grid point far from any frame with the signal stays unknown
        nearest = np.abs(t[ok][np.clip(np.searchsorted(t[ok], grid), 0, ok.sum() - 1)] - grid)
        previous = np.abs(t[ok][np.clip(np.searchsorted(t[ok], grid) - 1, 0, ok.sum() - 1)]
                          - grid)
        value[np.minimum(nearest, previous) > 1.5 * period] = np.nan
        out[i] = value
    return start, out


def _nanmedian_rows(values: np.ndarray) -> np.ndarray:
    out = np.full(values.shape[0], np.nan)
    ok = np.isfinite(values).sum(axis=1) >= max(1, values.shape[1] // 3)
    if ok.any():
        out[ok] = np.nanmedian(values[ok], axis=1)
    return out


def _nanmean_rows(values: np.ndarray) -> np.ndarray:
    out = np.full(values.shape[0], np.nan)
    ok = np.isfinite(values).any(axis=1)
    if ok.any():
        out[ok] = np.nanmean(values[ok], axis=1)
    return out


def _correlation(a: np.ndarray, b: np.ndarray, lag: int) -> tuple[float, int]:
    """Mean Pearson correlation over signals of ``b[m]`` with ``a[m + lag]``, and the
    number of grid points they share."""
    n_a, n_b = a.shape[1], b.shape[1]
    lo, hi = max(0, -lag), min(n_b, n_a - lag)
    if hi - lo < 3:
        return -1.0, 0
    sa, sb = a[:, lo + lag:hi + lag], b[:, lo:hi]
    total, used, shared = 0.0, 0, 0
    for x, y in zip(sa, sb, strict=True):
        ok = np.isfinite(x) & np.isfinite(y)
        n = int(ok.sum())
        if n < 10:
            continue
        x, y = x[ok] - x[ok].mean(), y[ok] - y[ok].mean()
        denominator = np.sqrt((x * x).sum() * (y * y).sum())
        if denominator <= 0:
            continue
        total += float((x * y).sum() / denominator)
        used += 1
        shared = max(shared, n)
    return (total / used if used else -1.0), shared


@dataclass
class OffsetEstimate:
    """``offset`` (s) to add to camera b's clock minus camera a's, and how sure it is."""

    offset: float
    correlation: float
    shared: int


def candidate_offsets(a: Track, b: Track, max_offset: float = 2.0, count: int = 5
                      ) -> list[OffsetEstimate]:
    """The ``count`` best clock offsets of ``b`` relative to ``a`` (``offset_b - offset_a``,
    seconds; a camera's offset is what its timestamps need added to reach the world clock),
    best first: local maxima of the signals' correlation within ``max_offset`` s of the
    timestamps' own alignment. Gait is periodic, so the best peak may be a step away from
    the truth; the spatial fit decides among the candidates."""
    start_a, sig_a = motion_signals(a)
    start_b, sig_b = motion_signals(b)
    step = a.period
    if sig_b.shape[1] and abs(b.period - step) > 0.05 * step:
        # put b's signals on a's step
        times_b = start_b + b.period * np.arange(sig_b.shape[1])
        grid = start_b + step * np.arange(int((times_b[-1] - start_b) / step) + 1)
        sig_b = np.stack([np.interp(grid, times_b, s, left=np.nan, right=np.nan) for s in sig_b])
    shorter = min(sig_a.shape[1], sig_b.shape[1])
    if shorter < 10:
        return [OffsetEstimate(0.0, -1.0, 0)]
    reach = int(min(max_offset / step, (1 - MIN_OVERLAP) * shorter + abs(
        sig_a.shape[1] - sig_b.shape[1])))
    # b's grid point m is b-time start_b + m step; with offset_b - offset_a = start_a - start_b
    # + lag step it is a's grid point m + lag
    base = round((start_b - start_a) / step)
    lags = np.arange(base - reach, base + reach + 1)
    scores = np.array([_correlation(sig_a, sig_b, int(lag))[0] for lag in lags])
    peaks = [i for i in range(len(lags))
             if (i == 0 or scores[i] >= scores[i - 1])
             and (i == len(lags) - 1 or scores[i] >= scores[i + 1])]
    peaks.sort(key=lambda i: -scores[i])
    out = []
    for i in peaks[:count]:
        shared = _correlation(sig_a, sig_b, int(lags[i]))[1]
        out.append(OffsetEstimate(float(start_a - start_b + lags[i] * step), float(scores[i]),
                                  int(shared)))
    return out


def consistent_offsets(n: int, reference: int, pairs: dict[tuple[int, int], tuple[float, float]]
                       ) -> np.ndarray:
    """``(n,)`` clock offsets (s, reference 0) best agreeing with pairwise ``offset_j -
    offset_i`` estimates ``{(i, j): (offset, weight)}`` (weighted least squares)."""
    rows, values, weights = [], [], []
    for (i, j), (value, weight) in pairs.items():
        if weight <= 0:
            continue
        row = np.zeros(n)
        row[i], row[j] = -1.0, 1.0
        rows.append(row)
        values.append(value)
        weights.append(weight)
    fix = np.zeros(n)
    fix[reference] = 1.0
    w = np.sqrt(np.array(weights + [1e6 * max(weights + [1.0])]))
    matrix = np.vstack(rows + [fix]) * w[:, None]
    offsets = np.linalg.lstsq(matrix, np.array(values + [0.0]) * w, rcond=None)[0]
    return offsets - offsets[reference]
