"""Baseline smoothers (Kinect SDK Holt, One Euro): what a user would check before trusting them.

Every contract runs over both filters: they beat the raw input on a noisy track, keep a still
joint still, settle after a jump, survive lost joints without poisoning the others, give the
same numbers online and offline, and match a plain per-joint transcription of the published
formulas when batched over people and joints.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skelfuse.evaluation.metrics import evaluate
from skelfuse.fusion.smoothers import (
    HOLT_PRESETS,
    HoltParameters,
    HoltSmoother,
    OneEuroParameters,
    OneEuroSmoother,
    smooth_pose_sequence,
    smooth_sequence,
)
from skelfuse.model.recording import PoseSequence
from skelfuse.model.skeletons import KINECT_V2

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

RATE = 30.0
NOISE_M = 0.01

FACTORIES = {
    "holt": functools.partial(HoltSmoother, HoltParameters()),
    "one-euro": functools.partial(OneEuroSmoother, OneEuroParameters()),
}
METHODS = sorted(FACTORIES)


def sway(times: np.ndarray, n_people: int = 1, amplitude: float = 0.1,
         frequency: float = 0.25) -> np.ndarray:
    """``(T, P, 25, 3)`` metres: every joint swaying on a sine, each with its own phase.

    The default is a person standing and swaying (peak speed 0.16 m/s), the motion where a
    smoother is meant to help; faster motion trades lag against jitter.
    """
    joint = np.arange(KINECT_V2.n_joints)[:, None]
    axis = np.arange(3)
    person = np.arange(n_people)[:, None, None]
    phase = 0.7 * joint + 1.1 * axis + 0.3 * person  # (P, J, 3)
    base = np.stack([np.zeros(25), np.linspace(0.1, 1.7, 25), np.full(25, 2.5)], axis=-1)
    wave = np.sin(2.0 * np.pi * frequency * times[:, None, None, None] + phase)
    return base + amplitude * wave


def noisy_track(seed: int = 0, n_frames: int = 600, n_people: int = 1):
    times = np.arange(n_frames) / RATE
    clean = sway(times, n_people)
    rng = np.random.default_rng(seed)
    noisy = clean + rng.normal(scale=NOISE_M, size=clean.shape)
    return times, clean, noisy


def pose(times: np.ndarray, positions: np.ndarray) -> PoseSequence:
    return PoseSequence(times, positions, np.arange(positions.shape[1]), KINECT_V2)


def make(method: str, shape: tuple[int, ...]):
    return FACTORIES[method](shape)


# --------------------------------------------------------------------------------------
# Plain per-joint transcriptions of the published formulas, to check the batched code


def holt_reference(raw: np.ndarray, params: HoltParameters, states=None) -> np.ndarray:
    """``(T, 3)`` one joint through the SDK's filter, a scalar loop over frames."""
    out = np.full_like(raw, np.nan)
    frames, prev_raw, prev_f, prev_b = 0, None, None, None
    for t, x in enumerate(raw):
        state = 2 if states is None else states[t]
        if not np.isfinite(x).all() or state == 0:
            frames = 0
            continue
        jitter = max(params.jitter_radius, 1e-4) * (2.0 if state == 1 else 1.0)
        deviation = params.max_deviation_radius * (2.0 if state == 1 else 1.0)
        s, c = params.smoothing, params.correction
        if frames == 0:
            f, b = x.copy(), np.zeros(3)
        elif frames == 1:
            f = (x + prev_raw) / 2.0
            b = (f - prev_f) * c + prev_b * (1.0 - c)
        else:
            d = math.dist(x, prev_f)
            xj = x * (d / jitter) + prev_f * (1.0 - d / jitter) if d <= jitter else x
            f = xj * (1.0 - s) + (prev_f + prev_b) * s
            b = (f - prev_f) * c + prev_b * (1.0 - c)
        p = f + b * params.prediction
        e = math.dist(p, x)
        if e > deviation:
            p = x + (p - x) * (deviation / e)
        out[t] = p
        frames, prev_raw, prev_f, prev_b = min(frames + 1, 2), x, f, b
    return out


def one_euro_reference(times: np.ndarray, raw: np.ndarray, params: OneEuroParameters,
                       states=None) -> np.ndarray:
    """``(T, 3)`` one joint through the One Euro filter (one cutoff from the 3D speed)."""

    def alpha(cutoff: float, dt: float) -> float:
        tau = 1.0 / (2.0 * math.pi * cutoff)
        return 1.0 / (1.0 + tau / dt)

    out = np.full_like(raw, np.nan)
    seen, prev_t = False, None
    for t, x in enumerate(raw):
        lost = not np.isfinite(x).all() or (states is not None and states[t] == 0)
        if lost:
            seen = False
        elif not seen:
            x_hat, dx_hat, x_prev, seen = x.copy(), np.zeros(3), x.copy(), True
        else:
            dt = times[t] - prev_t
            dx = (x - x_prev) / dt
            a_d = alpha(params.d_cutoff, dt)
            dx_hat = a_d * dx + (1.0 - a_d) * dx_hat
            a = alpha(params.min_cutoff + params.beta * np.linalg.norm(dx_hat), dt)
            x_hat = a * x + (1.0 - a) * x_hat
            x_prev = x.copy()
        if not lost:
            out[t] = x_hat
        prev_t = times[t]
    return out


# --------------------------------------------------------------------------------------
# Presets and parameters


def test_holt_presets_are_the_published_ones():
    # Kinect for Windows SDK 1.x NUI_TRANSFORM_SMOOTH_PARAMETERS reference, example
    # combinations: default, "smoothed with some latency", "very smooth, a lot of latency"
    published = {
        "default": (0.5, 0.5, 0.5, 0.05, 0.04),
        "some": (0.5, 0.1, 0.5, 0.1, 0.1),
        "more": (0.7, 0.3, 1.0, 1.0, 1.0),
    }
    for name, values in published.items():
        p = HOLT_PRESETS[name]
        got = (p.smoothing, p.correction, p.prediction, p.jitter_radius, p.max_deviation_radius)
        assert got == values
    assert HoltParameters() == HOLT_PRESETS["default"]


@pytest.mark.parametrize(
    ("cls", "field", "value"),
    [
        (HoltParameters, "smoothing", 1.0),
        (HoltParameters, "smoothing", -0.1),
        (HoltParameters, "correction", 1.5),
        (HoltParameters, "prediction", -2.0),
        (HoltParameters, "jitter_radius", -0.01),
        (HoltParameters, "max_deviation_radius", float("nan")),
        (OneEuroParameters, "min_cutoff", 0.0),
        (OneEuroParameters, "beta", -1.0),
        (OneEuroParameters, "d_cutoff", -3.0),
        (OneEuroParameters, "min_cutoff", float("inf")),
    ],
)
def test_parameter_errors_name_the_value(cls, field, value):
    with pytest.raises(ValueError, match=rf"{field} must .*got {value!r}"):
        cls(**{field: value})


# --------------------------------------------------------------------------------------
# Accuracy on a noisy track


#: Jitter (mean |acceleration|) of the noisy sway divided by the smoothed one's: the factors
#: each default must at least reach (measured 4.5 for Holt, 3.5 for One Euro).
JITTER_FACTOR = {"holt": 4.0, "one-euro": 3.0}


@pytest.mark.parametrize("method", METHODS)
def test_smoothing_reduces_jitter_and_error(method):
    times, clean, noisy = noisy_track()
    truth = pose(times, clean)
    raw = evaluate(pose(times, noisy), truth)
    smoothed = evaluate(smooth_pose_sequence(pose(times, noisy), method), truth)
    assert raw.jitter_m_s2 / smoothed.jitter_m_s2 >= JITTER_FACTOR[method]
    assert smoothed.mpjpe_mm < raw.mpjpe_mm
    assert smoothed.coverage == 1.0


@pytest.mark.parametrize("preset", sorted(HOLT_PRESETS))
def test_every_holt_preset_reduces_jitter(preset):
    times, clean, noisy = noisy_track()
    smoothed = smooth_pose_sequence(pose(times, noisy), "holt", preset=preset)
    raw = evaluate(pose(times, noisy), pose(times, clean))
    assert evaluate(smoothed, pose(times, clean)).jitter_m_s2 < raw.jitter_m_s2 / 4.0


@pytest.mark.parametrize("method", METHODS)
def test_constant_input_stays_constant(method):
    times = np.arange(50) / RATE
    still = np.broadcast_to([0.3, 1.2, 2.0], (50, 2, 4, 3))
    out = smooth_sequence(FACTORIES[method], times, still)
    np.testing.assert_allclose(out, still, rtol=0, atol=1e-12)


def step_input(height: float, n_frames: int = 100, at: int = 5):
    positions = np.zeros((n_frames, 1, 3))
    positions[at:, 0, 0] = height
    return np.arange(n_frames) / RATE, positions


def frames_to_settle(output: np.ndarray, target: np.ndarray, at: int, tol: float) -> int:
    """Frames after the jump until the output stays within ``tol`` of the target for good."""
    error = np.linalg.norm(output[at:] - target[at:], axis=-1).max(axis=-1)
    late = np.flatnonzero(error > tol)
    return int(late[-1] + 1) if late.size else 0


def test_holt_settles_after_a_step():
    # A 10 cm jump settles within 1 mm in 17 frames with the default preset; not within 10:
    # the prediction overshoots, and inside the jitter radius the pull towards the data
    # fades with the distance (the SDK's own formula), so the last millimetres come slowly.
    times, positions = step_input(0.10)
    out = smooth_sequence(FACTORIES["holt"], times, positions)
    assert frames_to_settle(out, positions, 5, 1e-3) <= 20


@pytest.mark.parametrize("height", [0.005, 0.02, 0.1, 0.3, 1.0])
def test_holt_step_stays_near_raw_and_settles(height):
    times, positions = step_input(height)
    params = HOLT_PRESETS["default"]
    out = smooth_sequence(functools.partial(HoltSmoother, params), times, positions)
    deviation = np.linalg.norm(out - positions, axis=-1)
    assert deviation.max() <= params.max_deviation_radius + 1e-12
    assert frames_to_settle(out, positions, 5, 1e-3) <= 60  # measured at most 52


@pytest.mark.parametrize("height", [0.005, 0.02, 0.1, 0.3, 1.0])
def test_one_euro_settles_after_a_step(height):
    times, positions = step_input(height)
    out = smooth_sequence(FACTORIES["one-euro"], times, positions)
    assert frames_to_settle(out, positions, 5, 1e-3) <= 15  # measured at most 11


# --------------------------------------------------------------------------------------
# Lost joints


@pytest.mark.parametrize("method", METHODS)
def test_lost_joint_gives_nan_and_restarts_cleanly(method):
    times, _, noisy = noisy_track(n_frames=60)
    lossy = noisy.copy()
    lossy[20:25, 0, 3] = np.nan
    lossy[30, 0, 7, 1] = np.nan  # one bad coordinate loses the whole joint
    out = smooth_sequence(FACTORIES[method], times, lossy)
    reference = smooth_sequence(FACTORIES[method], times, noisy)

    assert np.isnan(out[20:25, 0, 3]).all()
    assert np.isnan(out[30, 0, 7]).all()
    others = np.ones(25, dtype=bool)
    others[[3, 7]] = False
    np.testing.assert_array_equal(out[:, :, others], reference[:, :, others])
    np.testing.assert_array_equal(out[:20], reference[:20])
    # after the gap the joint runs as if the smoother had been started there
    fresh = smooth_sequence(FACTORIES[method], times[25:], noisy[25:, :, 3:4])
    np.testing.assert_array_equal(out[25:, :, 3:4], fresh)
    assert np.isfinite(out[31:]).all()


@pytest.mark.parametrize("method", METHODS)
def test_not_tracked_state_counts_as_lost(method):
    times, _, noisy = noisy_track(n_frames=40)
    states = np.full(noisy.shape[:-1], 2, dtype=np.uint8)
    states[10:13, 0, 5] = 0
    out = smooth_sequence(FACTORIES[method], times, noisy, states)
    gap = noisy.copy()
    gap[10:13, 0, 5] = np.nan
    np.testing.assert_array_equal(out, smooth_sequence(FACTORIES[method], times, gap))


@pytest.mark.parametrize("method", METHODS)
def test_reset_forgets_history(method):
    times, _, noisy = noisy_track(n_frames=20)
    smoother = make(method, noisy.shape[1:-1])
    for t in range(10):
        smoother.step(noisy[t], times[t])
    smoother.reset()
    after = [smoother.step(noisy[t], times[t]) for t in range(10, 20)]
    np.testing.assert_array_equal(
        np.array(after), smooth_sequence(FACTORIES[method], times[10:], noisy[10:])
    )


# --------------------------------------------------------------------------------------
# Online equals offline; batched equals per joint


@pytest.mark.parametrize("method", METHODS)
def test_online_equals_offline(method):
    times, _, noisy = noisy_track(n_frames=90, n_people=2)
    noisy[40:44, 1, 10] = np.nan
    smoother = make(method, noisy.shape[1:-1])
    online = np.array([smoother.step(noisy[t], times[t]) for t in range(times.size)])
    offline = smooth_sequence(FACTORIES[method], times, noisy)
    np.testing.assert_array_equal(online, offline)


def lossy_batch(seed: int = 3):
    """Irregular times, 2 people x 25 joints, with gaps and inferred joints."""
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.02, 0.05, size=80))
    clean = sway(times, n_people=2, amplitude=0.3, frequency=0.8)
    noisy = clean + rng.normal(scale=NOISE_M, size=clean.shape)
    noisy[rng.random(noisy.shape[:-1]) < 0.03] = np.nan
    states = rng.choice(np.array([0, 1, 2], dtype=np.uint8), p=[0.02, 0.2, 0.78],
                        size=noisy.shape[:-1])
    return times, noisy, states


@pytest.mark.parametrize("preset", sorted(HOLT_PRESETS))
def test_holt_batched_equals_per_joint_formula(preset):
    times, noisy, states = lossy_batch()
    params = HOLT_PRESETS[preset]
    out = smooth_sequence(functools.partial(HoltSmoother, params), times, noisy, states)
    for p in range(2):
        for j in range(25):
            expected = holt_reference(noisy[:, p, j], params, states[:, p, j])
            np.testing.assert_allclose(out[:, p, j], expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "params", [OneEuroParameters(), OneEuroParameters(0.5, 0.0, 2.0), OneEuroParameters(2, 40)]
)
def test_one_euro_batched_equals_per_joint_formula(params):
    times, noisy, states = lossy_batch()
    out = smooth_sequence(functools.partial(OneEuroSmoother, params), times, noisy, states)
    for p in range(2):
        for j in range(25):
            expected = one_euro_reference(times, noisy[:, p, j], params, states[:, p, j])
            np.testing.assert_allclose(out[:, p, j], expected, rtol=0, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    preset=st.sampled_from(sorted(HOLT_PRESETS)),
    scale=st.floats(0.001, 2.0),
)
def test_holt_never_strays_beyond_max_deviation(seed, preset, scale):
    rng = np.random.default_rng(seed)
    raw = np.cumsum(rng.normal(scale=scale, size=(30, 4, 3)), axis=0)
    params = HOLT_PRESETS[preset]
    out = smooth_sequence(functools.partial(HoltSmoother, params), np.arange(30.0), raw)
    assert (np.linalg.norm(out - raw, axis=-1) <= params.max_deviation_radius * (1 + 1e-9)).all()


@pytest.mark.parametrize("method", METHODS)
def test_rigid_motion_of_the_input_moves_the_output(method):
    times, _, noisy = noisy_track(n_frames=60)
    angle = 0.8
    rotation = np.array([[math.cos(angle), 0.0, math.sin(angle)], [0.0, 1.0, 0.0],
                         [-math.sin(angle), 0.0, math.cos(angle)]])
    shift = np.array([1.5, 0.0, -0.7])
    out = smooth_sequence(FACTORIES[method], times, noisy)
    moved = smooth_sequence(FACTORIES[method], times, noisy @ rotation.T + shift)
    np.testing.assert_allclose(moved, out @ rotation.T + shift, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------------------
# Time


def test_one_euro_uses_the_actual_time_steps():
    rng = np.random.default_rng(5)
    times = np.cumsum(rng.uniform(0.015, 0.06, size=600))
    clean = sway(times)
    noisy = clean + rng.normal(scale=NOISE_M, size=clean.shape)
    truth = pose(times, clean)
    smoothed = smooth_pose_sequence(pose(times, noisy), "one-euro")
    raw = evaluate(pose(times, noisy), truth)
    result = evaluate(smoothed, truth)
    assert np.isfinite(smoothed.positions).all()
    assert result.mpjpe_mm < raw.mpjpe_mm
    assert result.jitter_m_s2 < raw.jitter_m_s2 / 2.0


def test_one_euro_second_frame_by_hand():
    params = OneEuroParameters(min_cutoff=1.0, beta=2.0, d_cutoff=1.5)
    smoother = OneEuroSmoother(params, (1,))
    smoother.step(np.array([[0.0, 0.0, 0.0]]), 1.0)
    dt = 0.04
    out = smoother.step(np.array([[0.03, 0.0, 0.04]]), 1.0 + dt)
    speed = 0.05 / dt  # m/s
    a_d = 1.0 / (1.0 + 1.0 / (2 * math.pi * 1.5) / dt)
    a = 1.0 / (1.0 + 1.0 / (2 * math.pi * (1.0 + 2.0 * a_d * speed)) / dt)
    np.testing.assert_allclose(out, a * np.array([[0.03, 0.0, 0.04]]), rtol=1e-12)


@pytest.mark.parametrize("dt", [0.0, -0.5])
def test_one_euro_rejects_time_that_does_not_advance(dt):
    smoother = OneEuroSmoother(OneEuroParameters(), (2,))
    smoother.step(np.zeros((2, 3)), 5.0)
    message = rf"time {5.0 + dt!r} s is not after the previous frame's 5.0 s \(dt = {dt!r} s"
    with pytest.raises(ValueError, match=message):
        smoother.step(np.zeros((2, 3)), 5.0 + dt)
    times = np.array([0.0, 0.1, 0.1 + dt])
    with pytest.raises(ValueError, match="must be > 0"):
        smooth_sequence(FACTORIES["one-euro"], times, np.zeros((3, 2, 3)))


def test_one_euro_rejects_non_finite_time():
    with pytest.raises(ValueError, match="time must be a finite number"):
        OneEuroSmoother(OneEuroParameters(), (1,)).step(np.zeros((1, 3)), float("nan"))


# --------------------------------------------------------------------------------------
# Boundary checks


@pytest.mark.parametrize("method", METHODS)
def test_shape_errors_say_what_was_expected(method):
    smoother = make(method, (2, 25))
    with pytest.raises(ValueError, match=r"expected \(2, 25, 3\), got \(25, 3\)"):
        smoother.step(np.zeros((25, 3)), 0.0)
    with pytest.raises(ValueError, match=r"states: expected \(2, 25\), got \(25,\)"):
        smoother.step(np.zeros((2, 25, 3)), 0.0, np.zeros(25, dtype=np.uint8))
    with pytest.raises(ValueError, match=r"timestamps: expected \(4,\), got \(3,\)"):
        smooth_sequence(FACTORIES[method], np.arange(3.0), np.zeros((4, 2, 3)))


def test_smooth_pose_sequence_choices():
    times, _, noisy = noisy_track(n_frames=30)
    sequence = pose(times, noisy)
    with pytest.raises(ValueError, match="unknown smoother 'kalman'; choose one of holt, one-euro"):
        smooth_pose_sequence(sequence, "kalman")
    with pytest.raises(ValueError, match="unknown Holt preset 'max'; choose one of default"):
        smooth_pose_sequence(sequence, "holt", preset="max")
    with pytest.raises(ValueError, match="presets exist only for 'holt'"):
        smooth_pose_sequence(sequence, "one-euro", preset="default")
    with pytest.raises(ValueError, match="takes OneEuroParameters, got HoltParameters"):
        smooth_pose_sequence(sequence, "one-euro", params=HoltParameters())

    smoothed = smooth_pose_sequence(sequence, "holt", preset="some")
    expected = smooth_sequence(
        functools.partial(HoltSmoother, HOLT_PRESETS["some"]), times, noisy
    )
    np.testing.assert_array_equal(smoothed.positions, expected)
    np.testing.assert_array_equal(smoothed.timestamps, sequence.timestamps)
    np.testing.assert_array_equal(smoothed.person_ids, sequence.person_ids)
    assert smoothed.skeleton is sequence.skeleton
    assert not np.shares_memory(smoothed.positions, sequence.positions)
