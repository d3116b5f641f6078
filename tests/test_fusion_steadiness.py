"""Steadiness: a camera leaving a joint, a joint found again, and labels from the walk."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from conftest import shared
from skelfuse.evaluation.metrics import evaluate
from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.fuser import fuse_recording
from skelfuse.model.recording import Recording
from skelfuse.model.skeletons import KINECT_V2
from skelfuse.sim.sensors import get_sensor
from skelfuse.sim.simulate import simulate

HEAD = KINECT_V2.index("Head")


@pytest.fixture(scope="module")
def clean():
    """The shipped clip on the 90° two-camera layout, seen by perfect trackers."""
    errors = get_sensor("kinect2").errors.without_errors()
    return simulate("cmu_131_01", "thesis-90", "kinect2", 0, errors=errors).recording


def _copy(recording: Recording) -> Recording:
    copy = Recording.from_streams([s.renamed(s.name) for s in recording.streams()],
                                  calibration=recording.calibration, truth=recording.truth)
    for stream in copy.streams():
        stream.positions = stream.positions.copy()
        stream.states = stream.states.copy()
    return copy


def _shift(recording: Recording, name: str, joint: int, world_shift, when) -> None:
    """Move camera ``name``'s report of ``joint`` by ``world_shift`` metres (world frame)
    at the frames where ``when(world_time)`` holds."""
    stream = recording.cameras[name]
    pose = recording.calibration.camera(name)
    rotation = pose.world_from_camera[:3, :3]
    frames = when(stream.timestamps + pose.time_offset)
    stream.positions[frames, :, joint] += np.asarray(world_shift) @ rotation


def _head_error(recording: Recording, config: FusionConfig) -> tuple[np.ndarray, np.ndarray]:
    """Fused head minus the true head, ``(T, 3)`` metres, and the fused ticks' times."""
    from skelfuse.sync.match import match_frames

    fused = fuse_recording(recording, config=config)
    index = match_frames(recording.truth.timestamps, fused.timestamps)
    assert (index >= 0).all()
    truth = recording.truth.positions[index, 0, HEAD]
    return fused.positions[:, 0, HEAD] - truth, fused.timestamps


def test_a_camera_leaving_a_joint_moves_the_estimate_by_its_noise_not_its_bias(clean):
    # the two cameras disagree about the head by 6 cm (each 3 cm off, opposite ways); when
    # one stops reporting it, a plain average jumps 3 cm onto the other camera's error
    recording = _copy(clean)
    _shift(recording, "cam1", HEAD, [0.03, 0.0, 0.0], lambda t: t >= 0)
    _shift(recording, "cam2", HEAD, [-0.03, 0.0, 0.0], lambda t: t >= 0)
    stream = recording.cameras["cam1"]
    gone = stream.timestamps + recording.calibration.camera("cam1").time_offset >= 4.0
    stream.states[gone, :, HEAD] = 0
    stream.positions[gone, :, HEAD] = np.nan
    moved, before = {}, {}
    for label, seconds in (("followed", 0.3), ("off", 0.0)):
        error, times = _head_error(recording, FusionConfig().with_changes(
            observation={"offset_time": seconds}))
        before[label] = error[(times > 3.85) & (times < 3.97), 0].mean()
        # a tenth of a second after cam1 left
        soon = error[(times > 4.08) & (times < 4.12), 0].mean()
        moved[label] = abs(soon - before[label])
        # and once cam2 has been alone for a while, the estimate is cam2's
        late = error[(times > 5.5) & (times < 6.0), 0].mean()
        assert late == pytest.approx(-0.03, abs=0.005)
    # with both cameras the estimate sits between them, the same with or without offsets
    assert abs(before["followed"]) < 0.025
    assert before["followed"] == pytest.approx(before["off"], abs=0.005)
    assert moved["off"] > 0.007
    assert moved["followed"] < 0.5 * moved["off"]


def test_a_joint_tracked_again_moves_over_two_frames_not_in_one_jump(clean):
    # for half a second every camera only infers the head, 20 cm off; then tracks it again
    recording = _copy(clean)
    for name, stream in recording.cameras.items():
        times = stream.timestamps + recording.calibration.camera(name).time_offset
        guessing = (times >= 4.0) & (times < 4.5)
        stream.states[guessing, :, HEAD] = 1
        _shift(recording, name, HEAD, [0.2, 0.0, 0.0], lambda t: (t >= 4.0) & (t < 4.5))
    steps, errors = {}, {}
    for frames in (1, 2):
        error, times = _head_error(recording, FusionConfig().with_changes(
            outliers={"reacquire_frames": frames}, filter={"fixed_lag": 0}))
        after = (times >= 4.45) & (times < 4.75)  # from the last guess on
        assert abs(error[(times > 4.4) & (times < 4.5), 0]).max() > 0.03  # it had drifted
        steps[frames] = np.linalg.norm(np.diff(error[after], axis=0), axis=-1).max()
        errors[frames] = np.linalg.norm(error[(times > 4.7) & (times < 4.8)], axis=-1).max()
    assert steps[2] < 0.7 * steps[1]
    # and it still gets there: within 1 cm of the truth a quarter of a second later
    assert errors[2] < 0.01 and errors[1] < 0.01


def test_walking_away_from_the_only_camera_is_not_left_mirrored():
    # a person walks towards one camera and away from the other, which sees them first,
    # alone, from behind and at a distance where its legs are mostly inferred: the walk
    # tells which way they face before the legs are estimated
    clip = shared("bvh", "bandai", "dataset-1_walk_normal_001.bvh")
    recording = simulate(str(clip), "thesis-facing", "kinect2", 0).recording
    fused = fuse_recording(recording)
    result = evaluate(fused, recording.truth)
    assert result.left_right_error_rate < 0.05


def test_a_lag_of_three_frames_steadies_a_tracker_that_does_not_smooth():
    """The Azure Kinect sensor model (frame-to-frame noise the tracker does not smooth) on
    a random rig of three: reporting each tick three frames late, smoothed backwards over
    them, cuts the jitter by a fifth or more, with the accuracy within 1.5 mm (over the
    held-out clips it is as good or better: README) and no more behind the truth."""
    from skelfuse.evaluation.metrics import evaluate
    from skelfuse.fusion.config import FusionConfig
    from skelfuse.fusion.fuser import fuse_recording
    from skelfuse.sim.simulate import simulate

    recording = simulate("cmu_131_01", "random:1", "azure", 0).recording
    running = FusionConfig().with_changes(constraints={"lengths": "running"})
    one, three = (evaluate(fuse_recording(recording, config=running.with_changes(
        filter={"fixed_lag": lag})), recording.truth) for lag in (1, 3))
    assert three.jitter_m_s2 < 0.8 * one.jitter_m_s2
    assert three.mpjpe_mm < one.mpjpe_mm + 1.5
    assert abs(three.lag_ms) <= abs(one.lag_ms) + 5.0


def test_a_lag_of_several_frames_needs_a_filter_to_smooth():
    from skelfuse.errors import InputError
    from skelfuse.fusion.config import FusionConfig

    with pytest.raises(InputError, match="fixed_lag above 1"):
        FusionConfig().with_changes(filter={"kind": "holt", "fixed_lag": 3})
    with pytest.raises(InputError, match="fixed_lag"):
        FusionConfig().with_changes(filter={"fixed_lag": 11})


def test_the_smoother_steps_over_a_covariance_that_is_not_one():
    """One joint over three ticks, moving 1 m/s: the smoother pulls tick 0 towards what
    follows when the covariances are sound, and leaves it at its filtered state where the
    prediction's covariance is not positive definite (its gain would amplify)."""
    from skelfuse.fusion.kernel.kalman import predict
    from skelfuse.fusion.offline import rts_pass

    dt = 1 / 30
    f = np.eye(6)
    f[:3, 3:] = dt * np.eye(3)
    xs_f = np.zeros((3, 1, 1, 6))
    xs_f[:, 0, 0, 0] = [0.0, 0.05, 0.10]  # the measurements ran ahead of the prediction
    xs_f[:, 0, 0, 3] = 1.0
    ps_f = np.broadcast_to(np.diag([1e-4] * 3 + [1e-2] * 3), (3, 1, 1, 6, 6)).copy()
    xs_p = np.einsum("ab,kb->ka", f, xs_f[:, 0, 0])[:, None, None]
    xs_p = np.roll(xs_p, 1, axis=0)  # the prediction of tick k from tick k - 1
    predicted = ps_f[0, 0, 0].copy()
    predict(np.zeros(6), predicted, dt, 1.0, False)  # the kernel's own prediction
    ps_p = np.broadcast_to(predicted, (3, 1, 1, 6, 6)).copy()
    dts = np.full((3, 1), dt)
    ids = np.zeros((3, 1), np.int64)
    ok = np.ones((3, 1, 1), bool)

    def smoothed(ps_p):
        positions, spreads = np.empty((3, 1, 1, 3)), np.empty((3, 1, 1))
        rts_pass(xs_f, ps_f, xs_p, ps_p, dts, ids, ok, False, positions, spreads)
        assert np.isfinite(positions).all() and np.isfinite(spreads).all()
        return positions[0, 0, 0, 0]

    assert smoothed(ps_p) > 0.01  # pulled forward, towards the ticks after
    broken = ps_p.copy()
    broken[1, 0, 0, 0, 1] = broken[1, 0, 0, 1, 0] = 2 * broken[1, 0, 0, 0, 0]  # |ρ| = 2
    assert np.linalg.eigvalsh(broken[1, 0, 0]).min() < 0
    assert smoothed(broken) == xs_f[0, 0, 0, 0]  # the filtered state stands


def _mirrored_frames(recording, config) -> tuple[int, float]:
    """Frames whose estimate is nearer the truth mirrored than the truth (one person), and
    the worst frame's mean error against whichever of the two it is nearer (m)."""
    from skelfuse.sync.match import match_frames, take_frames

    fused = fuse_recording(recording, config=config)
    index = match_frames(fused.timestamps, recording.truth.timestamps)
    estimate = take_frames(fused.positions, index)[:, 0]
    truth = recording.truth.positions[:, 0]
    mirror = fused.skeleton.mirror
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # frames before anyone is seen
        same = np.nanmean(np.linalg.norm(estimate - truth, axis=-1), axis=1)
        swapped = np.nanmean(np.linalg.norm(estimate - truth[:, mirror], axis=-1), axis=1)
    seen = np.isfinite(same)
    return int((swapped[seen] < same[seen]).sum()), float(np.fmin(same, swapped)[seen].max())


def test_a_person_first_seen_from_behind_is_reported_in_one_labelling():
    """Kinect v1 on thesis-facing, walking right: the only camera that sees the person at
    first sees their back, so the estimate starts mirrored until the walk shows which way
    they face, and is then swapped as a whole (on its third tick: the walk is read at its
    full speed from the first ticks). Online, the ticks already reported stay mirrored, and
    those still held for the lag are swapped with it, so a longer lag reports fewer, and a
    lag of three none; offline, a swap while the person is settling reaches back to their
    start, and no tick is mirrored. No tick is a blend of the two labellings (the one-frame
    lag smoothed the mirrored tick with the swapped one)."""
    clip = shared("bvh", "bandai", "dataset-1_walk-right_normal_001.bvh")
    recording = simulate(str(clip), "thesis-facing", "kinect1", 0).recording
    running = FusionConfig().with_changes(constraints={"lengths": "running"})
    online = {lag: _mirrored_frames(recording, running.with_changes(
        filter={"fixed_lag": lag})) for lag in (0, 1, 3)}
    assert online[0][0] >= 2  # the take does start mirrored
    assert online[3][0] == 0 < online[1][0] < online[0][0]
    offline = _mirrored_frames(recording, FusionConfig())
    smoothed = _mirrored_frames(recording, FusionConfig().with_changes(filter={"smooth": True}))
    assert offline[0] == 0 and smoothed[0] == 0
    for count, worst in (*online.values(), offline, smoothed):
        assert worst < 0.15, (count, worst)
