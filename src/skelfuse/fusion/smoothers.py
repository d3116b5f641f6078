"""Baseline smoothers: Kinect SDK Holt double-exponential smoothing and the One Euro filter.

These are the two filters a user would otherwise reach for; the fusion pipeline compares its
estimators against them. Both work on one camera's (or one fused) joint stream, batched over
any leading axes (people, joints), online one frame at a time (:meth:`HoltSmoother.step`,
:meth:`OneEuroSmoother.step`) or offline over a whole sequence (:func:`smooth_sequence`,
:func:`smooth_pose_sequence`). Offline is the online step run over every frame, so both give
the same numbers by construction.

Array conventions: positions ``(..., 3)`` float64 metres in whatever frame the caller uses
(the filters are translation- and rotation-invariant); NaN marks a missing joint; optional
tracking states ``(...)`` uint8 (0 not tracked, 1 inferred, 2 tracked); times in seconds.

A lost joint (NaN position or state 0) gives NaN and restarts that joint's history: its next
valid frame is treated as a first frame. Other joints are not affected.

The math lives in pure functions (:func:`holt_step`, :func:`one_euro_step`) that take a state
and return the next one; the classes only hold that state.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from ..model.recording import STATE_INFERRED, STATE_NOT_TRACKED, PoseSequence

__all__ = [
    "HOLT_PRESETS",
    "SMOOTHERS",
    "HoltParameters",
    "HoltSmoother",
    "HoltState",
    "OneEuroParameters",
    "OneEuroSmoother",
    "OneEuroState",
    "Smoother",
    "holt_initial_state",
    "holt_step",
    "one_euro_alpha",
    "one_euro_initial_state",
    "one_euro_step",
    "smooth_pose_sequence",
    "smooth_sequence",
]

#: The Kinect SDK guards its jitter division with this floor (a tenth of a millimetre).
_MIN_JITTER_RADIUS_M = 1e-4


def _check_finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")


def _valid(positions: np.ndarray, states: np.ndarray | None) -> np.ndarray:
    """``(...)`` bool: the joint has a finite position and is not marked not-tracked."""
    valid = np.isfinite(positions).all(axis=-1)
    if states is not None:
        valid &= states != STATE_NOT_TRACKED
    return valid


# --------------------------------------------------------------------------------------
# Holt double-exponential smoothing (Kinect SDK)


@dataclass(frozen=True)
class HoltParameters:
    """Knobs of the Kinect SDK joint filter (``NUI_TRANSFORM_SMOOTH_PARAMETERS``).

    Attributes
    ----------
    smoothing:
        In [0, 1). Weight of the trend prediction against the (jitter-filtered) raw position;
        higher is smoother and lags more, 0 returns the raw data. (The SDK also accepts 1,
        which ignores the data entirely once running; it is refused here.)
    correction:
        In [0, 1]. How fast the trend follows the change of the filtered position; lower is
        smoother, higher catches up with the raw data sooner (too high looks springy).
    prediction:
        >= 0, in frames. How far along the trend the output is extrapolated to hide latency;
        above 0.5 it overshoots on fast motion unless ``max_deviation_radius`` is small.
    jitter_radius:
        >= 0, metres. A raw position closer than this to the previous filtered one is taken as
        jitter and pulled towards it in proportion to its distance; farther ones pass as they
        are. Values under 0.1 mm are raised to 0.1 mm, as the SDK does. Because the pull
        towards the data fades with the distance, the last millimetres after a jump are
        closed slowly: a remaining error ``e`` shrinks by about ``(1 - smoothing) e² / r``
        per frame once the trend has died out.
    max_deviation_radius:
        >= 0, metres. The output never strays farther than this from the raw position.

    For a joint the SDK reports as *inferred* (state 1) both radii are doubled, as the
    Kinect v2 sample ``KinectJointFilter`` does.
    """

    smoothing: float = 0.5
    correction: float = 0.5
    prediction: float = 0.5
    jitter_radius: float = 0.05
    max_deviation_radius: float = 0.04

    def __post_init__(self) -> None:
        for name in ("smoothing", "correction", "prediction", "jitter_radius",
                     "max_deviation_radius"):
            _check_finite(name, getattr(self, name))
        if not 0.0 <= self.smoothing < 1.0:
            raise ValueError(f"smoothing must be in [0, 1), got {self.smoothing!r}")
        if not 0.0 <= self.correction <= 1.0:
            raise ValueError(f"correction must be in [0, 1], got {self.correction!r}")
        if self.prediction < 0.0:
            raise ValueError(f"prediction must be >= 0 frames, got {self.prediction!r}")
        if self.jitter_radius < 0.0:
            raise ValueError(f"jitter_radius must be >= 0 m, got {self.jitter_radius!r}")
        if self.max_deviation_radius < 0.0:
            raise ValueError(
                f"max_deviation_radius must be >= 0 m, got {self.max_deviation_radius!r}"
            )


#: The three parameter sets the Kinect for Windows SDK documentation recommends (Kinect 1.x
#: ``NUI_TRANSFORM_SMOOTH_PARAMETERS`` reference page, learn.microsoft.com
#: previous-versions/windows/kinect-1.8/hh855623, "example smoothing combinations"; the same
#: values appear in the SDK samples as ``DefaultParams``, ``SomewhatLatentParams`` and
#: ``VerySmoothParams``):
#:
#: - ``"default"``: some smoothing with little latency, filters only small jitters; for
#:   gesture recognition.
#: - ``"some"``: smoothed with some latency, filters medium jitters; for a menu system.
#: - ``"more"``: very smooth with a lot of latency, filters large jitters; where smooth data
#:   is required and latency does not matter.
HOLT_PRESETS: dict[str, HoltParameters] = {
    "default": HoltParameters(0.5, 0.5, 0.5, 0.05, 0.04),
    "some": HoltParameters(0.5, 0.1, 0.5, 0.1, 0.1),
    "more": HoltParameters(0.7, 0.3, 1.0, 1.0, 1.0),
}


class HoltState(NamedTuple):
    """History of every joint, shapes ``(..., 3)`` metres and ``(...)`` for ``frames``.

    ``raw`` and ``filtered`` are the previous raw and filtered (not predicted) positions,
    ``trend`` the previous trend in metres per frame, ``frames`` how many valid frames the
    joint has had since its last restart, capped at 2 (0 = no history).
    """

    raw: np.ndarray
    filtered: np.ndarray
    trend: np.ndarray
    frames: np.ndarray


def holt_initial_state(shape: tuple[int, ...]) -> HoltState:
    """The state of joints with no history, for positions of shape ``(*shape, 3)``."""
    empty = np.full((*shape, 3), np.nan)
    return HoltState(empty, empty.copy(), empty.copy(), np.zeros(shape, dtype=np.int8))


def holt_step(
    state: HoltState,
    positions: np.ndarray,
    params: HoltParameters,
    states: np.ndarray | None = None,
) -> tuple[HoltState, np.ndarray]:
    """One frame of the Kinect SDK's Holt double-exponential joint filter.

    Follows ``FilterDoubleExponential::Update`` of the Kinect v2 sample ``KinectJointFilter``
    (Microsoft, the SDK's own algorithm behind ``NuiTransformSmooth``), per joint, with
    ``s`` smoothing, ``c`` correction, ``k`` prediction, ``r_j`` jitter radius, ``r_d`` max
    deviation radius, ``x`` raw, ``f`` filtered, ``b`` trend (``'`` = previous frame):

    - first frame: ``f = x``, ``b = 0``;
    - second frame: ``f = (x + x') / 2``, ``b = (f - f') c + b' (1 - c)``;
    - later: with ``d = |x - f'|``, ``x~ = x d/r_j + f' (1 - d/r_j)`` if ``d <= r_j`` else
      ``x``; ``f = x~ (1 - s) + (f' + b') s``; ``b = (f - f') c + b' (1 - c)``;
    - output ``p = f + k b``, and if ``e = |p - x| > r_d``, ``p = x + (p - x) r_d / e``.

    The SDK marks a lost joint with the position (0, 0, 0); here it is NaN or state 0, gives
    NaN, and the joint's next valid frame is a first frame again. (The SDK instead runs its
    first-frame branch on the zero position, so the next real frame is averaged with the
    origin; that quirk is not reproduced.)

    Parameters
    ----------
    state:
        History from :func:`holt_initial_state` or the previous call.
    positions:
        ``(..., 3)`` float64 raw positions, metres; NaN where missing.
    params:
        The filter's knobs.
    states:
        Optional ``(...)`` uint8 tracking states; 0 counts as lost, 1 (inferred) doubles
        both radii.

    Returns
    -------
    state, filtered:
        The next state and ``(..., 3)`` float64 filtered positions, metres; NaN where lost.
    """
    raw = np.asarray(positions, dtype=np.float64)
    valid = _valid(raw, states)
    frames = np.where(valid, state.frames, 0)
    s, c = params.smoothing, params.correction
    jitter = max(params.jitter_radius, _MIN_JITTER_RADIUS_M)
    deviation = params.max_deviation_radius
    if states is not None:
        widen = np.where(states == STATE_INFERRED, 2.0, 1.0)
        jitter, deviation = jitter * widen, deviation * widen

    prev_filtered, prev_trend = state.filtered, state.trend
    distance = np.linalg.norm(raw - prev_filtered, axis=-1)
    # share of the raw position kept: d / r_j inside the jitter radius, all of it outside
    keep = np.where(distance <= jitter, distance / jitter, 1.0)[..., None]
    dejittered = raw * keep + prev_filtered * (1.0 - keep)
    running = dejittered * (1.0 - s) + (prev_filtered + prev_trend) * s
    second = 0.5 * (raw + state.raw)

    n = frames[..., None]
    filtered = np.where(n == 0, raw, np.where(n == 1, second, running))
    trend = np.where(n == 0, 0.0, (filtered - prev_filtered) * c + prev_trend * (1.0 - c))

    predicted = filtered + trend * params.prediction
    excess = np.linalg.norm(predicted - raw, axis=-1)
    too_far = excess > deviation
    scale = np.where(too_far, deviation / np.where(too_far, excess, 1.0), 1.0)[..., None]
    output = raw + (predicted - raw) * scale

    lost = ~valid[..., None]
    new_state = HoltState(
        raw=np.where(lost, np.nan, raw),
        filtered=np.where(lost, np.nan, filtered),
        trend=np.where(lost, np.nan, trend),
        frames=np.where(valid, np.minimum(frames + 1, 2), 0).astype(np.int8),
    )
    return new_state, np.where(lost, np.nan, output)


# --------------------------------------------------------------------------------------
# One Euro filter (Casiez, Roussel, Vogel, CHI 2012)


@dataclass(frozen=True)
class OneEuroParameters:
    """Knobs of the One Euro filter, applied per joint.

    Attributes
    ----------
    min_cutoff:
        > 0, Hz. Cutoff of the position low-pass when the joint is still: lower removes more
        jitter at rest and lags more. 1 Hz (the authors' suggested starting point) gives
        alpha 0.17 per frame at 30 Hz, which brings 1 cm white noise per axis on a still joint
        down to about 3 mm (4.5 mm with the default beta, as speed noise lifts the cutoff).
    beta:
        >= 0, Hz per (m/s). How much the cutoff rises with the joint's filtered speed ``v``,
        so that fast motion lags less. The lag of the low-pass at speed ``v`` is
        ``v / (2 pi (min_cutoff + beta v))``, which tends to ``1 / (2 pi beta)`` for fast
        motion; 10 bounds it at 16 mm, the mean size of 1 cm-per-axis Kinect jitter, while
        the speed estimate's own noise at rest (about 0.09 m/s for that jitter at 30 Hz)
        lifts the cutoff by under 1 Hz. Beta is scale-dependent: values quoted for pixels
        (0.007) or the 0.5 sometimes tried for metres leave tens of centimetres of lag on
        a moving limb.
    d_cutoff:
        > 0, Hz. Cutoff of the low-pass on the velocity that drives the adaptive cutoff;
        1 Hz is the authors' recommended value.
    """

    min_cutoff: float = 1.0
    beta: float = 10.0
    d_cutoff: float = 1.0

    def __post_init__(self) -> None:
        for name in ("min_cutoff", "beta", "d_cutoff"):
            _check_finite(name, getattr(self, name))
        if self.min_cutoff <= 0.0:
            raise ValueError(f"min_cutoff must be > 0 Hz, got {self.min_cutoff!r}")
        if self.beta < 0.0:
            raise ValueError(f"beta must be >= 0, got {self.beta!r}")
        if self.d_cutoff <= 0.0:
            raise ValueError(f"d_cutoff must be > 0 Hz, got {self.d_cutoff!r}")


class OneEuroState(NamedTuple):
    """History of every joint: shapes ``(..., 3)`` and ``(...)``, and the last time.

    ``raw`` is the previous raw position (m), ``filtered`` the previous output (m),
    ``velocity`` the previous filtered velocity (m/s), ``seen`` whether the joint has
    history, ``time`` the previous frame's time in seconds (NaN before the first frame).
    """

    raw: np.ndarray
    filtered: np.ndarray
    velocity: np.ndarray
    seen: np.ndarray
    time: float


def one_euro_initial_state(shape: tuple[int, ...]) -> OneEuroState:
    """The state of joints with no history, for positions of shape ``(*shape, 3)``."""
    empty = np.full((*shape, 3), np.nan)
    return OneEuroState(empty, empty.copy(), empty.copy(), np.zeros(shape, dtype=bool), np.nan)


def one_euro_alpha(cutoff: np.ndarray | float, dt: float) -> np.ndarray | float:
    """Smoothing factor of a first-order low-pass: ``1 / (1 + tau / dt)``, ``tau = 1/(2 pi fc)``.

    ``cutoff`` in Hz (> 0), ``dt`` in seconds (> 0); written as ``r / (1 + r)`` with
    ``r = 2 pi fc dt``, the same value without dividing by the cutoff.
    """
    ratio = 2.0 * math.pi * np.asarray(cutoff) * dt
    return ratio / (1.0 + ratio)


def one_euro_step(
    state: OneEuroState,
    positions: np.ndarray,
    time: float,
    params: OneEuroParameters,
    states: np.ndarray | None = None,
) -> tuple[OneEuroState, np.ndarray]:
    """One frame of the One Euro filter, the 3D variant: one adaptive cutoff per joint.

    Casiez, Roussel, Vogel, "1€ Filter: A Simple Speed-based Low-pass Filter for Noisy Input
    in Interactive Systems", CHI 2012, and the authors' reference implementation
    (gery.casiez.net/1euro). With ``dt`` the time since the previous frame, per joint:

    - velocity ``v = (x - x') / dt`` from successive *raw* positions (as the reference code
      does), low-passed per axis: ``v^ = a_d v + (1 - a_d) v^'``, ``a_d = alpha(d_cutoff)``;
    - cutoff ``fc = min_cutoff + beta |v^|``, with ``|v^|`` the Euclidean norm of the 3D
      filtered velocity (the paper filters each coordinate with its own speed; one speed per
      joint keeps the three axes of a joint equally smooth and is rotation-invariant);
    - position ``x^ = a x + (1 - a) x^'``, ``a = alpha(fc)``, ``alpha`` as in
      :func:`one_euro_alpha`.

    A joint's first frame (or first after being lost) gives ``x^ = x`` and ``v^ = 0``.
    ``dt`` is the actual step, so irregular frame times are handled.

    Parameters
    ----------
    state:
        History from :func:`one_euro_initial_state` or the previous call.
    positions:
        ``(..., 3)`` float64 raw positions, metres; NaN where missing.
    time:
        Seconds; must exceed the previous call's time.
    params:
        The filter's knobs.
    states:
        Optional ``(...)`` uint8 tracking states; 0 counts as lost.

    Returns
    -------
    state, filtered:
        The next state and ``(..., 3)`` float64 filtered positions, metres; NaN where lost.

    Raises
    ------
    ValueError
        If ``time`` is not finite or not after the previous frame's time.
    """
    if not math.isfinite(time):
        raise ValueError(f"time must be a finite number of seconds, got {time!r}")
    dt = time - state.time
    if dt <= 0.0:
        raise ValueError(
            f"time {time!r} s is not after the previous frame's {state.time!r} s "
            f"(dt = {dt!r} s must be > 0)"
        )
    raw = np.asarray(positions, dtype=np.float64)
    valid = _valid(raw, states)
    running = (valid & state.seen)[..., None]

    if math.isfinite(dt):
        alpha_d = one_euro_alpha(params.d_cutoff, dt)
        velocity = alpha_d * (raw - state.raw) / dt + (1.0 - alpha_d) * state.velocity
        velocity = np.where(running, velocity, 0.0)
        cutoff = params.min_cutoff + params.beta * np.linalg.norm(velocity, axis=-1)
        alpha = one_euro_alpha(cutoff, dt)[..., None]
        filtered = np.where(running, alpha * raw + (1.0 - alpha) * state.filtered, raw)
    else:  # the first frame since the start or a reset: no joint has history
        velocity = np.zeros_like(raw)
        filtered = raw

    lost = ~valid[..., None]
    new_state = OneEuroState(
        raw=np.where(lost, np.nan, raw),
        filtered=np.where(lost, np.nan, filtered),
        velocity=np.where(lost, np.nan, velocity),
        seen=valid,
        time=float(time),
    )
    return new_state, np.where(lost, np.nan, filtered)


# --------------------------------------------------------------------------------------
# Stateful wrappers


class Smoother(Protocol):
    """The smoother role: one frame in, one smoothed frame out, batched over joints."""

    shape: tuple[int, ...]

    def step(
        self, positions: np.ndarray, time: float, states: np.ndarray | None = None
    ) -> np.ndarray: ...

    def reset(self) -> None: ...


def _check_frame(
    shape: tuple[int, ...], positions: np.ndarray, states: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray | None]:
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape != (*shape, 3):
        raise ValueError(f"positions: expected {(*shape, 3)}, got {positions.shape}")
    if states is not None:
        states = np.asarray(states)
        if states.shape != shape:
            raise ValueError(f"states: expected {shape}, got {states.shape}")
    return positions, states


class HoltSmoother:
    """Kinect SDK Holt smoothing of positions ``(*shape, 3)`` metres, one frame per call.

    Parameters
    ----------
    params:
        :class:`HoltParameters` (see :data:`HOLT_PRESETS`).
    shape:
        Leading shape of the positions, e.g. ``(P, J)`` for people and joints.

    The filter counts frames, not seconds (as the SDK does): ``time`` is accepted for the
    common :class:`Smoother` protocol and not used.
    """

    def __init__(self, params: HoltParameters, shape: tuple[int, ...]) -> None:
        self.params = params
        self.shape = tuple(int(n) for n in shape)
        self.reset()

    def reset(self) -> None:
        """Forget every joint's history."""
        self.state = holt_initial_state(self.shape)

    def step(
        self, positions: np.ndarray, time: float, states: np.ndarray | None = None
    ) -> np.ndarray:
        """Smooth one frame: ``(*shape, 3)`` raw metres (NaN = lost) to ``(*shape, 3)``.

        ``states`` is optional ``(*shape)`` uint8 tracking states (0 lost, 1 inferred).
        """
        positions, states = _check_frame(self.shape, positions, states)
        self.state, filtered = holt_step(self.state, positions, self.params, states)
        return filtered


class OneEuroSmoother:
    """One Euro filtering of positions ``(*shape, 3)`` metres, one frame per call.

    Parameters
    ----------
    params:
        :class:`OneEuroParameters`.
    shape:
        Leading shape of the positions, e.g. ``(P, J)`` for people and joints.
    """

    def __init__(self, params: OneEuroParameters, shape: tuple[int, ...]) -> None:
        self.params = params
        self.shape = tuple(int(n) for n in shape)
        self.reset()

    def reset(self) -> None:
        """Forget every joint's history and the last frame time."""
        self.state = one_euro_initial_state(self.shape)

    def step(
        self, positions: np.ndarray, time: float, states: np.ndarray | None = None
    ) -> np.ndarray:
        """Smooth one frame at ``time`` seconds (strictly after the previous one).

        ``positions`` ``(*shape, 3)`` raw metres (NaN = lost); ``states`` optional
        ``(*shape)`` uint8 (0 lost). Returns ``(*shape, 3)`` metres.
        """
        positions, states = _check_frame(self.shape, positions, states)
        self.state, filtered = one_euro_step(
            self.state, positions, float(time), self.params, states
        )
        return filtered


SmootherFactory = Callable[[tuple[int, ...]], Smoother]


def smooth_sequence(
    smoother_factory: SmootherFactory,
    timestamps: np.ndarray,
    positions: np.ndarray,
    states: np.ndarray | None = None,
) -> np.ndarray:
    """Run a fresh smoother over a whole sequence; the same numbers as stepping it online.

    Parameters
    ----------
    smoother_factory:
        Called once with the leading shape ``positions.shape[1:-1]`` to make the smoother,
        e.g. ``functools.partial(HoltSmoother, HOLT_PRESETS["default"])``.
    timestamps:
        ``(T,)`` seconds.
    positions:
        ``(T, ..., 3)`` float64 metres; NaN where missing.
    states:
        Optional ``(T, ...)`` uint8 tracking states.

    Returns
    -------
    ``(T, ..., 3)`` float64 smoothed positions, metres.
    """
    timestamps = np.asarray(timestamps, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim < 2 or positions.shape[-1] != 3:
        raise ValueError(f"positions: expected (T, ..., 3), got {positions.shape}")
    if timestamps.shape != positions.shape[:1]:
        raise ValueError(f"timestamps: expected ({positions.shape[0]},), got {timestamps.shape}")
    if states is not None and np.shape(states) != positions.shape[:-1]:
        raise ValueError(f"states: expected {positions.shape[:-1]}, got {np.shape(states)}")
    smoother = smoother_factory(positions.shape[1:-1])
    out = np.empty_like(positions)
    for t in range(positions.shape[0]):
        out[t] = smoother.step(positions[t], float(timestamps[t]),
                               None if states is None else states[t])
    return out


#: Smoother names for :func:`smooth_pose_sequence` and their parameter classes.
SMOOTHERS: dict[str, tuple[type, type]] = {
    "holt": (HoltSmoother, HoltParameters),
    "one-euro": (OneEuroSmoother, OneEuroParameters),
}


def smooth_pose_sequence(
    sequence: PoseSequence,
    method: str = "holt",
    preset: str | None = None,
    params: HoltParameters | OneEuroParameters | None = None,
) -> PoseSequence:
    """Smooth every person's joints of ``sequence`` with one of the baseline smoothers.

    Parameters
    ----------
    sequence:
        Positions ``(T, P, J, 3)`` metres, world frame; NaN where absent.
    method:
        ``"holt"`` (Kinect SDK) or ``"one-euro"``.
    preset:
        For ``"holt"`` only: a name in :data:`HOLT_PRESETS`; ``"default"`` when neither it
        nor ``params`` is given.
    params:
        The method's parameter dataclass; defaults to its default values.

    Returns
    -------
    A new :class:`PoseSequence` with the same timestamps, person ids and skeleton.
    """
    if method not in SMOOTHERS:
        raise ValueError(f"unknown smoother {method!r}; choose one of {', '.join(SMOOTHERS)}")
    smoother_class, params_class = SMOOTHERS[method]
    if preset is not None:
        if method != "holt":
            raise ValueError(f"presets exist only for 'holt', not for {method!r}")
        if params is not None:
            raise ValueError("give either preset or params, not both")
        if preset not in HOLT_PRESETS:
            raise ValueError(
                f"unknown Holt preset {preset!r}; choose one of {', '.join(HOLT_PRESETS)}"
            )
        params = HOLT_PRESETS[preset]
    if params is None:
        params = params_class()
    if not isinstance(params, params_class):
        raise ValueError(
            f"method {method!r} takes {params_class.__name__}, got {type(params).__name__}"
        )
    positions = smooth_sequence(
        functools.partial(smoother_class, params), sequence.timestamps, sequence.positions
    )
    return PoseSequence(
        timestamps=sequence.timestamps.copy(),
        positions=positions,
        person_ids=sequence.person_ids.copy(),
        skeleton=sequence.skeleton,
    )
